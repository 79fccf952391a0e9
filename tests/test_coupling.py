"""Strong coupling and step control: the interface solvers, the PI controller's accept/reject logic,
and the iterative and adaptive master on the seed scenario against the monolithic reference."""
import numpy as np
import pytest

from conftest import SEED
from hydrocosim.master import co_simulate
from hydrocosim.master.coupling import IQNILS, Aitken
from hydrocosim.master.step_control import PIController
from hydrocosim.reference import solve_reference
from hydrocosim.scenario import load_scenario

JOINTS = ("arm.q[1]", "arm.q[2]", "arm.q[3]")


@pytest.mark.parametrize("solver", [Aitken, IQNILS])
def test_interface_solvers_find_a_fixed_point_plain_iteration_cannot(solver):
    """x = H(x) with H linear, eigenvalues in [-3, 0.5]: plain iteration diverges, both converge."""
    rng = np.random.default_rng(3)
    basis, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    a = basis @ np.diag([-3.0, -2.0, -1.0, 0.0, 0.3, 0.5]) @ basis.T
    b = rng.normal(size=6)
    exact = np.linalg.solve(np.eye(6) - a, b)
    s, x = solver(), np.zeros(6)
    for k in range(200):  # noqa: B007 (the iteration count, read after the loop)
        x = s.update(x, a @ x + b)
        if np.linalg.norm(a @ x + b - x) < 1e-12:
            break
    assert np.allclose(x, exact, atol=1e-9)
    if solver is IQNILS:
        assert k <= 8  # a linear map: the least-squares Jacobian is exact after n columns


def test_pi_controller_accepts_grows_and_rejects_shrinks():
    c = PIController(order=1, h_min=1e-5, h_max=1e-2)
    assert c.accept(1e-3, 0.01) > 1e-3          # a small error lets the step grow
    assert c.accept(1e-3, 0.01) <= 2e-3         # but at most by the growth limit
    assert c.accept(1e-3, 0.99) < 1e-3          # close to the tolerance: shrink a little
    assert c.reject(1e-3, 50.0) == pytest.approx(0.2e-3)  # far off: cut to the limit
    assert c.reject(1e-3, 1.5) < 0.9e-3
    assert c.accept(9e-3, 1e-6) == 1e-2 and c.reject(2e-5, 1e6) == 1e-5  # bounded by h_min, h_max


@pytest.fixture(scope="module")
def reference_1s():
    sc = load_scenario(SEED, stop_time=1.0)
    return solve_reference(sc, times=np.linspace(0.0, 1.0, 1001))


def error(res, ref):
    return max(float(np.max(np.abs(np.interp(ref.time, res.time, res[n]) - ref[n]))) for n in JOINTS)


@pytest.mark.parametrize("coupling", ["iqn-ils", "aitken"])
def test_iterative_coupling_converges_and_is_accurate(fmu_dir, reference_1s, coupling):
    sc = load_scenario(SEED, stop_time=1.0, step=1e-3, algorithm="iterative", extrapolation=1, coupling=coupling)
    res = co_simulate(sc, fmu_dir=fmu_dir)
    s = res.stats
    assert s["unconverged_steps"] == 0 and s["iterations"] >= 2 * s["steps"]
    assert error(res, reference_1s) < 2e-5  # measured 4.6e-6 (old cylinder form); Jacobi ZOH at 1 ms diverges


def test_iterative_coupling_is_stable_where_one_pass_is_not(fmu_dir, reference_1s):
    """At 2 ms one Jacobi pass with the same hold rule drives a chamber through zero; iterating does not."""
    from hydrocosim.errors import SimulationError
    kw = dict(stop_time=1.0, step=2e-3, extrapolation=1)
    it = co_simulate(load_scenario(SEED, algorithm="iterative", **kw), fmu_dir=fmu_dir)
    assert it.stats["unconverged_steps"] == 0
    assert error(it, reference_1s) < 1e-4  # measured 1.5e-5
    with pytest.raises(SimulationError, match="chamber volume"):
        co_simulate(load_scenario(SEED, algorithm="jacobi", **kw), fmu_dir=fmu_dir)


def test_adaptive_step_varies_rejects_and_follows_its_tolerance(fmu_dir):
    errors = []
    for tol in (1e-3, 2e-4):
        sc = load_scenario(SEED, stop_time=1.0, step=1e-3, algorithm="gauss-seidel", extrapolation=2,
                           adaptive=True, error_tolerance=tol, min_step=1e-5, max_step=0.02)
        res = co_simulate(sc, fmu_dir=fmu_dir)
        steps = np.diff(res.time)
        assert res.stats["rejected_steps"] >= 1      # the controller did reject (at the program's kinks)
        assert steps.max() > 20 * steps.min()       # and varied the step
        assert res.time[-1] == 1.0
        ref = solve_reference(sc, times=res.time)
        errors.append(max(float(np.max(np.abs(res[n] - ref[n]))) for n in JOINTS))
    assert errors[0] < 5e-5                          # measured 6.1e-6 at 1e-3
    assert errors[1] < errors[0] / 3                 # a tighter tolerance buys accuracy


def test_paper_step_is_stable_with_strong_coupling(fmu_dir):
    """The paper's own 0.05 s communication step over the whole 4 s, as typed (the default extrapolation 2):
    iterative IQN-ILS, which lowers the hold rule's order where the step does not resolve the interface (the
    zero-order hold's fixed point is implicit Euler at the interface); iterates an FMU refuses are backed off."""
    sc = load_scenario(SEED, step=0.05, algorithm="iterative")
    assert sc.settings.extrapolation == 2
    res = co_simulate(sc, fmu_dir=fmu_dir)
    assert res.time[-1] == 4.0 and len(res.time) == 81
    assert 0 < res.stats["reduced_order_steps"] < 80  # some steps resolve the quadratic hold, some do not
    ref = solve_reference(sc, rtol=1e-8, times=res.time)
    motion = max(float(np.max(np.abs(ref[n] - ref[n][0]))) for n in JOINTS)
    err = max(float(np.max(np.abs(res[n] - ref[n]))) for n in JOINTS)
    p_err = max(float(np.max(np.abs(res[f"G1.p{i}"] - ref[f"G1.p{i}"]))) for i in (1, 2))
    print(f"iterative at 0.05 s: {err:.3g} rad of a {motion:.3g} rad motion, G1 pressures {p_err / 1e6:.3g} MPa")
    assert p_err < 0.3e6  # measured 0.16 MPa: the locked oscillations after closing are damped by the scheme
    assert err < 0.01 * motion  # measured 2.0e-3 rad of a 0.85 rad motion (0.24 %)


def test_hold_weights_are_the_mean_of_the_interpolating_polynomial_bit_for_bit():
    """The plain-float hold weights (a variable step meets new nodes every step) are numpy's polynomial algebra's
    to the bit, on the fixed grid's nodes and on random ones, and reproduce polynomials up to their degree."""
    import random

    from hydrocosim.master.hold import hold_weights

    def numpy_weights(nodes):
        out = []
        for i, xi in enumerate(nodes):
            poly = np.poly1d([1.0])
            for j, xj in enumerate(nodes):
                if j != i:
                    poly *= np.poly1d([1.0, -xj]) / (xi - xj)
            integral = np.polyint(poly)
            out.append(float(integral(1.0) - integral(0.0)))
        return tuple(out)
    rng = random.Random(7)
    sets = [(0.0,), (1.0, 0.0), (0.0, -1.0), (0.0, -1.0, -2.0), (1.0, 0.0, -1.0)]
    sets += [tuple(sorted((rng.uniform(-3.0, 1.0) for _ in range(k)), reverse=True)) for k in (1, 2, 3) * 300]
    for nodes in sets:
        assert hold_weights.__wrapped__(nodes) == numpy_weights(nodes), nodes
        w = hold_weights.__wrapped__(nodes)
        for degree in range(len(nodes)):  # the mean over [0, 1] of x^degree is 1 / (degree + 1)
            assert sum(wi * x ** degree for wi, x in zip(w, nodes)) == pytest.approx(1.0 / (degree + 1), abs=1e-9)


def test_an_adaptive_run_reports_its_step_range(tmp_path, capsys, fmu_dir):
    from hydrocosim.cli import main
    assert main(["run", str(SEED), "--adaptive", "--stop", "0.02", "--out", str(tmp_path), "--no-progress",
                 "--no-plots", "--fmu-dir", str(fmu_dir)]) == 0
    out = capsys.readouterr().out
    import re
    found = re.search(r"(\d+) accepted steps of ([0-9.e-]+) to ([0-9.e-]+) s, (\d+) rejected", out)
    assert found, out
    assert int(found.group(1)) > 20 and float(found.group(2)) < float(found.group(3)) <= 1e-3
