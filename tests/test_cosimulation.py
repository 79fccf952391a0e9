"""The seed scenario co-simulated by the master against the monolithic reference."""
import numpy as np
import pytest

from conftest import SEED
from hydrocosim.master import co_simulate
from hydrocosim.master.hold import hold_weights
from hydrocosim.reference import solve_reference
from hydrocosim.results import read_csv
from hydrocosim.scenario import load_scenario

JOINTS = ("arm.q[1]", "arm.q[2]", "arm.q[3]")


def max_error(a, b, names):
    return max(float(np.max(np.abs(a[n] - b[n]))) for n in names)


@pytest.fixture(scope="module")
def seed():
    return load_scenario(SEED)


@pytest.fixture(scope="module")
def reference(seed):
    return solve_reference(seed)


@pytest.fixture(scope="module")
def cosim(seed, fmu_dir):
    return co_simulate(seed, fmu_dir=fmu_dir)


def test_reference_is_converged(seed, reference):
    """The yardstick itself: tightening the tolerance 100x moves it far less than any coupling error."""
    loose = solve_reference(seed, rtol=1e-8)
    assert max_error(loose, reference, JOINTS) < 1e-7
    assert max_error(loose, reference, ("G1.p1", "G1.p2")) < 10.0


def test_seed_cosimulation_matches_reference(seed, cosim, reference):
    """Default settings (Gauss-Seidel, 1 ms, extrapolation 2): the accuracy stated in the README."""
    # the same columns but the co-simulation's interface Jacobian (dQ_*), on the same grid
    assert reference.names == [n for n in cosim.names if ".dQ_" not in n] and np.array_equal(cosim.time, reference.time)
    assert cosim.time[-1] == pytest.approx(4.0)
    dq = max_error(cosim, reference, JOINTS)
    dp = max_error(cosim, reference, ("G1.p1", "G1.p2"))
    assert dq < 5e-5, dq  # README: measured 7.6e-6 rad
    assert dp < 1e4, dp   # README: measured 1.6e3 Pa of a 1.5 MPa supply
    # the motion is real: each joint turns by tenths of a radian
    for name in JOINTS:
        assert abs(reference[name][-1] - reference[name][0]) > 0.3


def test_valves_closed_motion_stops_and_fluid_oscillates(cosim):
    """After tau the arm stays put (mean rate ~ 0) while the locked fluid keeps oscillating."""
    late = cosim.time > 2.5
    for k in (1, 2, 3):
        assert abs(np.mean(cosim[f"arm.qd[{k}]"][late])) < 1e-2
    assert np.ptp(cosim["G1.p1"][late]) > 1e5


def test_gauss_seidel_converges_with_the_step(seed, fmu_dir):
    """Halving the step at extrapolation 0 roughly halves the error (first-order coupling)."""
    errors = []
    for h in (2e-3, 1e-3):
        sc = load_scenario(SEED, stop_time=1.0, step=h, extrapolation=0)
        errors.append(max_error(co_simulate(sc, fmu_dir=fmu_dir), solve_reference(sc), JOINTS))
    assert 1.5 < errors[0] / errors[1] < 3.0, errors


def test_jacobi_short_run_agrees_at_small_step(fmu_dir):
    """Jacobi with held inputs is only usable at small steps on this stiff split: 0.1 s at 0.1 ms."""
    sc = load_scenario(SEED, stop_time=0.1, step=1e-4, algorithm="jacobi", extrapolation=0)
    res = co_simulate(sc, fmu_dir=fmu_dir)
    assert max_error(res, solve_reference(sc), JOINTS) < 1e-5


def test_results_csv_round_trip(cosim, tmp_path):
    path = cosim.write_csv(tmp_path / "results.csv")
    header = path.read_text().splitlines()[0].split(",")
    assert header[0] == "time" and "arm.q[1]" in header and "G1.p1" in header
    back = read_csv(path)
    assert back.names == cosim.names
    assert np.array_equal(back.values, cosim.values) and np.array_equal(back.time, cosim.time)


def test_run_statistics(cosim):
    s = cosim.stats
    assert s["steps"] == 4000
    assert 0 < s["fmu_time"] < s["wall_time"]
    assert s["master_time"] == pytest.approx(s["wall_time"] - s["fmu_time"])


@pytest.mark.parametrize("nodes", [(0.0,), (0.0, -1.0), (0.0, -1.0, -2.0), (1.0, 0.0), (1.0, 0.0, -1.0)])
def test_hold_weights_integrate_polynomials_exactly(nodes):
    """The held value is the step mean of the interpolating polynomial: exact for degree < len(nodes)."""
    w = hold_weights(nodes)
    for degree in range(len(nodes)):
        assert sum(wi * x ** degree for wi, x in zip(w, nodes)) == pytest.approx(1.0 / (degree + 1))
