"""The fast path of eq. 7 and what the Mechanism FMU builds on it.

- planar_mass_and_bias and spatial_mass_and_bias against the generic CRBA (composite_mass_matrix) and
  RNEA (rnea with q'' = 0), n = 1, 3, 10, planar and spatial chains, payload and gravity; the unrolled
  planar recursion against the loop, bit for bit;
- the Cholesky factor, its solves, diag M^-1 and T = 1/2 |L^T qd|^2 against numpy and the link velocities;
- the RK4(3) pair: its orders, its error control, its first substep after a cut one;
- the FMU: reuse of the state's terms gives the same bits as no reuse, a read of q and qd evaluates no
  dynamics, a step evaluates M four times, and its results stay within 1e-9 rad of the Dormand-Prince
  integration the FMU stepped with before.
"""
import math
import sys

import numpy as np
import pytest

from fmu_helpers import Single
from hydrocosim import integrator_checks as checks
from hydrocosim.build import build_fmu
from hydrocosim.physics import dynamics as dyn
from hydrocosim.physics import integrators, linalg, unrolled
from hydrocosim.physics import kinematics as kin
from mujoco_chain import PLANAR, SPATIAL, random_chain

RTOL = 1e-12
GRAVITY = {PLANAR: (1.5, -9.81, 2.0), SPATIAL: (0.4, -1.2, -9.81)}  # in-plane parts act on a planar chain


def loaded(rng, n, kind):
    """A random chain with a payload at a random tool point (in the plane for a planar chain)."""
    chain, _ = random_chain(rng, n, kind)
    tip = tuple(float(x) for x in rng.uniform(-0.5, 0.5, 3))
    tip = tip if kind == SPATIAL else (tip[0], tip[1], 0.0)
    return dyn.with_payload(dyn.Chain(chain.offsets, chain.masses, chain.coms, chain.inertias, chain.axes, tip),
                            float(rng.uniform(0.5, 5.0)), tip)


def yawed_planar(rng, n):
    """A chain whose joint axes are all the base Z, but nothing else planar: C_k = R_z(psi_k), offsets and
    centres of mass out of the plane, full inertia tensors (their out-of-plane parts must not act)."""
    chain, _ = random_chain(rng, n, SPATIAL)
    axes = [kin.rpy_matrix((0.0, 0.0, float(rng.uniform(-math.pi, math.pi)))) for _ in range(n)]
    return dyn.with_payload(dyn.Chain(chain.offsets, chain.masses, chain.coms, chain.inertias, axes), 1.5,
                            (0.2, -0.1, 0.3))


def relative(got, want, floor=0.0):
    """Largest difference over the largest entry of want (or floor, the natural size, if want is smaller)."""
    got, want = np.asarray(got, dtype=float), np.asarray(want, dtype=float)
    return float(np.max(np.abs(got - want)) / max(np.max(np.abs(want)), floor))


def generic(chain, q, qd, g):
    return np.array(dyn.composite_mass_matrix(chain, q)), np.array(dyn.rnea(chain, q, qd, [0.0] * chain.n, g))


CASES = [(n, kind) for n in (1, 3, 10) for kind in (PLANAR, SPATIAL)] + [(n, "yawed") for n in (1, 3, 10)]
CASE_IDS = [f"{kind}{n}" for n, kind in CASES]


def case_chains(n, kind, count=4):
    rng = np.random.default_rng(1000 * n + len(kind))
    chains = [yawed_planar(rng, n) if kind == "yawed" else loaded(rng, n, kind) for _ in range(count)]
    g = GRAVITY[SPATIAL if kind == "yawed" else kind]
    return rng, chains, g


@pytest.mark.parametrize("n,kind", CASES, ids=CASE_IDS)
def test_fast_mass_matrix_and_bias_equal_the_generic_algorithms(n, kind):
    rng, chains, g = case_chains(n, kind)
    for chain in chains:
        assert chain.planar == (kind != SPATIAL)
        for _ in range(5):
            q, qd = list(rng.uniform(-math.pi, math.pi, n)), list(rng.uniform(-2.0, 2.0, n))
            m_ref, h_ref = generic(chain, q, qd, g)
            paths = [dyn.spatial_mass_and_bias] + ([dyn.planar_mass_and_bias] if chain.planar else [])
            for path in paths:
                m, h = path(chain, q, qd, g)
                assert relative(m, m_ref) <= RTOL, path.__name__
                assert relative(h, h_ref) <= RTOL, path.__name__
                assert np.array_equal(np.array(m), np.array(m).T)
            # the public functions take the fast path and keep their meaning
            assert relative(dyn.mass_matrix(chain, q), m_ref) <= RTOL
            assert relative(dyn.bias_forces(chain, q, qd, g), h_ref) <= RTOL
            tau = list(rng.uniform(-20.0, 20.0, n))
            qdd_ref = np.linalg.solve(m_ref, np.array(tau) - h_ref)
            assert relative(dyn.forward_dynamics(chain, q, qd, tau, g), qdd_ref) <= 1e-10  # times cond(M)
            qdd, minv = dyn.forward_dynamics_and_compliance(chain, q, qd, tau, g)
            assert relative(qdd, qdd_ref) <= 1e-10
            assert relative(minv, np.diag(np.linalg.inv(m_ref))) <= 1e-10


def pick(rng, size):
    """size numbers, each 0.0, -0.0 or uniform in [-3, 3]."""
    return [float(rng.choice([0.0, -0.0, rng.uniform(-3.0, 3.0)])) for _ in range(size)]


@pytest.mark.parametrize("n", [1, 2, 3, 4, 7, unrolled.MAX_LINKS])
def test_unrolled_planar_recursion_gives_the_loops_bits(n):
    """The generated straight-line recursion against the loop: the same floats, signed zeros included, on
    yawed planar chains with zeros (and negative zeros) among the angles, rates and gravity."""
    rng = np.random.default_rng(70 + n)
    fast = unrolled.planar_mass_and_bias_for(n)
    for chain in (yawed_planar(rng, n), loaded(rng, n, PLANAR)):
        assert chain.recursion is fast
        for _ in range(60):
            q, qd, g = pick(rng, n), pick(rng, n), tuple(pick(rng, 2)) + (-9.81,)
            assert repr(fast(chain, q, qd, g)) == repr(dyn.planar_mass_and_bias(chain, q, qd, g))
    longer = yawed_planar(rng, unrolled.MAX_LINKS + 1)
    assert longer.recursion is dyn.planar_mass_and_bias  # beyond MAX_LINKS the loop itself
    assert loaded(rng, n, SPATIAL).recursion is dyn.spatial_mass_and_bias


@pytest.mark.parametrize("n", [1, 2, 3, 4, 7, unrolled.MAX_LINKS])
def test_unrolled_planar_rate_gives_the_recursions_bits(n):
    """The generated rate (recursion, Cholesky factor, solve in one) against factor_and_bias and
    factored_accelerations: the same floats for y', L and h, signed zeros included, and the same refusal of a
    mass matrix that is not positive definite."""
    rng = np.random.default_rng(90 + n)
    fast = unrolled.planar_rate_and_terms_for(n)
    for chain in (yawed_planar(rng, n), loaded(rng, n, PLANAR)):
        assert chain.rate is fast
        for _ in range(60):
            y, tau, g = pick(rng, 2 * n), pick(rng, n), tuple(pick(rng, 2)) + (-9.81,)
            assert repr(fast(chain, y, tau, g)) == repr(dyn.rate_by_recursion(chain, y, tau, g))
    massless = yawed_planar(rng, n)
    massless = dyn.Chain(massless.offsets, [0.0] * n, massless.coms, [((0.0,) * 3,) * 3] * n, massless.axes)
    for rate in (fast, dyn.rate_by_recursion):
        with pytest.raises(ValueError, match="not positive definite"):
            rate(massless, [0.1] * (2 * n), [1.0] * n, (0.0, -9.81, 0.0))
    assert yawed_planar(rng, unrolled.MAX_LINKS + 1).rate is dyn.rate_by_recursion
    assert loaded(rng, n, SPATIAL).rate is dyn.rate_by_recursion


@pytest.mark.parametrize("n,kind", CASES, ids=CASE_IDS)
def test_bias_parts_coriolis_and_gravity(n, kind):
    """h splits into its velocity part (quadratic in qd) and its gravity part, each as the generic RNEA's."""
    rng, chains, g = case_chains(n, kind, count=2)
    for chain in chains:
        q, qd = list(rng.uniform(-3.0, 3.0, n)), list(rng.uniform(-2.0, 2.0, n))
        zero = [0.0] * n
        h_g = dyn.mass_and_bias(chain, q, zero, g)[1]
        h_v = dyn.mass_and_bias(chain, q, qd, dyn.ZERO)[1]
        assert relative(h_g, dyn.rnea(chain, q, zero, zero, g)) <= RTOL
        size = np.max(np.abs(dyn.composite_mass_matrix(chain, q))) * max(abs(x) for x in qd) ** 2
        assert relative(h_v, dyn.rnea(chain, q, qd, zero), size) <= RTOL  # zero for one link
        h_2v = dyn.mass_and_bias(chain, q, [2.0 * x for x in qd], dyn.ZERO)[1]
        assert relative(h_2v, [4.0 * x for x in h_v], size) <= RTOL


def test_planar_path_ignores_what_does_not_act_in_the_plane():
    """Gravity along the joint axes and out-of-plane offsets, coms and inertia products change nothing."""
    rng = np.random.default_rng(5)
    chain = yawed_planar(rng, 4)
    flat = dyn.Chain([(x, y, 0.0) for x, y, _ in chain.offsets], chain.masses,
                     [(x, y, 0.0) for x, y, _ in chain.coms],
                     [((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, i[2][2])) for i in chain.inertias], chain.axes)
    q, qd = list(rng.uniform(-3, 3, 4)), list(rng.uniform(-2, 2, 4))
    m1, h1 = dyn.planar_mass_and_bias(chain, q, qd, (0.3, -2.0, -9.81))
    m2, h2 = dyn.planar_mass_and_bias(flat, q, qd, (0.3, -2.0, 0.0))
    assert m1 == m2 and h1 == h2
    m3, h3 = generic(chain, q, qd, (0.3, -2.0, -9.81))
    assert relative(m1, m3) <= RTOL and relative(h1, h3) <= RTOL
    assert not dyn.Chain(chain.offsets, chain.masses, chain.coms, chain.inertias,
                         [kin.rpy_matrix((1e-9, 0.0, 0.0))] + chain.axes[1:]).planar


@pytest.mark.parametrize("n,kind", CASES, ids=CASE_IDS)
def test_tip_pose_equals_the_link_frames(n, kind):
    rng, chains, _ = case_chains(n, kind, count=2)
    for chain in chains:
        for _ in range(5):
            q = list(rng.uniform(-3, 3, n))
            pos, rot, _, _ = dyn.link_velocities(chain, q, [0.0] * n)[-1]
            position, rotation = dyn.tip_pose(chain, q)
            assert np.allclose(position, np.array(pos) + np.array(rot) @ np.array(chain.tip), rtol=0, atol=1e-13)
            assert np.allclose(rotation, rot, rtol=0, atol=1e-14)
            assert dyn.tip_position(chain, q) == position


@pytest.mark.parametrize("n", [1, 2, 3, 4, 10])
def test_factor_solves_compliance_and_kinetic_energy(n):
    rng = np.random.default_rng(n)
    chain = loaded(rng, n, SPATIAL)
    for _ in range(5):
        q, qd, tau = (list(rng.uniform(-2, 2, n)) for _ in range(3))
        low, h = dyn.factor_and_bias(chain, q, qd, GRAVITY[SPATIAL])
        m_ref, h_ref = generic(chain, q, qd, GRAVITY[SPATIAL])
        lo = np.array(low)
        assert np.array_equal(lo, np.tril(lo)) and np.all(np.diag(lo) > 0.0)
        assert relative(lo @ lo.T, m_ref) <= RTOL
        assert relative(h, h_ref) <= RTOL
        assert relative(dyn.factored_accelerations(low, h, tau), np.linalg.solve(m_ref, np.array(tau) - h_ref)) <= 1e-10
        assert relative(dyn.compliance_of(low), np.diag(np.linalg.inv(m_ref))) <= 1e-10
        assert dyn.factored_kinetic_energy(low, qd) == pytest.approx(dyn.kinetic_energy(chain, q, qd), rel=1e-12)


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_cholesky_refuses_a_matrix_that_is_not_positive_definite(n):
    for bad in range(n):  # the pivot that fails may be any
        a = np.eye(n) * 2.0
        a[bad, bad] = -1.0 if bad == 0 else 0.0
        with pytest.raises(ValueError):
            linalg.cholesky_factor(a.tolist())
    spd = np.array([[4.0, 1.0, 0.5, 0.2], [1.0, 3.0, 0.3, 0.1], [0.5, 0.3, 2.0, 0.4], [0.2, 0.1, 0.4, 1.5]])[:n, :n]
    low = np.array(linalg.cholesky_factor(spd.tolist()))
    assert np.allclose(low, np.linalg.cholesky(spd), rtol=1e-14, atol=1e-15)
    b = [1.0, -2.0, 0.5, 3.0][:n]
    assert np.allclose(linalg.cholesky_substitute(low.tolist(), b), np.linalg.solve(spd, b), rtol=1e-13, atol=0)
    assert np.allclose(linalg.inverse_diagonal(low.tolist()), np.diag(np.linalg.inv(spd)), rtol=1e-13, atol=0)


# ---------------------------------------------------------------- the RK4(3) pair

def paper_arm():
    inertia = ((0.32, 0.0, 0.0), (0.0, 0.32, 0.0), (0.0, 0.0, 0.32))
    return dyn.Chain([(0, 0, 0), (0.8, 0, 0), (0.8, 0, 0)], [6.0] * 3, [(0.4, 0, 0)] * 3, [inertia] * 3)


def arm_rate(chain, tau, counter=None):
    n = chain.n

    def f(t, y):
        if counter is not None:
            counter.append(t)
        return list(y[n:]) + dyn.forward_dynamics(chain, y[:n], y[n:], tau)
    return f


def test_rk43_orders():
    """Fixed steps on the free arm: the RK4 solution converges at order 4, the error estimate (the local
    error of the embedded third-order solution) shrinks as h^4."""
    f = arm_rate(paper_arm(), [0.0, 0.0, 0.0])
    y0 = [1.396, -0.524, -1.222, 1.5, -2.0, 1.0]
    exact, _, _ = checks.integrate_dopri(f, 0.0, y0, 0.5, rtol=1e-13, atol=1e-13)
    errors, estimates = [], []
    for steps in (25, 50, 100):
        h, y, k1 = 0.5 / steps, list(y0), f(0.0, y0)
        first = None
        for i in range(steps):
            y, k1, err = integrators.rk43_step(f, i * h, y, h, k1)
            first = first or max(abs(e) for e in err)
        errors.append(max(abs(a - b) for a, b in zip(y, exact)))
        estimates.append(first)
    for e in (errors, estimates):
        orders = [math.log2(a / b) for a, b in zip(e[:-1], e[1:])]
        assert all(3.8 < p < 4.3 for p in orders), (e, orders)


def test_rk43_meets_its_tolerance_and_fewer_evaluations_than_dopri():
    """Adaptive over 1 s of the free arm: the error stays within a small multiple of the tolerance, and
    costs fewer evaluations than Dormand-Prince at the same tolerance over 1 ms steps (the FMU's case)."""
    chain = paper_arm()
    y0 = [1.396, -0.524, -1.222, 1.5, -2.0, 1.0]
    exact, _, _ = checks.integrate_dopri(arm_rate(chain, [0.0] * 3), 0.0, y0, 1.0, rtol=1e-13, atol=1e-13)
    for tol in (1e-6, 1e-8, 1e-10):
        y, _, count = integrators.integrate_rk43(arm_rate(chain, [0.0] * 3), 0.0, y0, 1.0, tol, tol)
        assert count > 5 and max(abs(a - b) for a, b in zip(y, exact)) < 100 * tol
    # the FMU's case: 1 ms communication steps at tolerance 1e-10, each integrated on its own
    calls = {"rk43": [], "dopri": []}
    y_rk, y_dp, s_rk, s_dp = list(y0), list(y0), None, None
    for i in range(200):
        t = i * 1e-3
        y_rk, s_rk, _ = integrators.integrate_rk43(arm_rate(chain, [0.0] * 3, calls["rk43"]), t, y_rk, 1e-3,
                                                   1e-10, 1e-10, s_rk)
        y_dp, s_dp, _ = checks.integrate_dopri(arm_rate(chain, [0.0] * 3, calls["dopri"]), t, y_dp, 1e-3,
                                                    1e-10, 1e-10, s_dp)
    assert len(calls["rk43"]) == 5 * 200 and len(calls["dopri"]) == 7 * 200  # one substep each, none refused
    assert max(abs(a - b) for a, b in zip(y_rk, y_dp)) < 1e-11


def test_rk43_starts_the_next_interval_with_the_substep_before_the_cut():
    """An interval that ends with a sliver of a substep hands on the substep the error allows, not 5 x the
    sliver: y' = y from a substep of 0.01 over 0.0101 (a substep of 0.01, then one of 1e-4)."""
    f = lambda t, y: [y[0]]  # noqa: E731
    y, sub, count = integrators.integrate_rk43(f, 0.0, [1.0], 0.0101, 1e-8, 1e-12, substep=0.01)
    assert count == 2 and y[0] == pytest.approx(math.exp(0.0101), rel=1e-10)
    _, after_first, _ = integrators.integrate_rk43(f, 0.0, [1.0], 0.01, 1e-8, 1e-12, substep=0.01)
    assert 0.015 < after_first < 0.05  # what the first substep's error allows (error about 0.04 of the tolerance)
    assert sub == pytest.approx(after_first, rel=0.02)  # not 5e-4
    # and the next interval takes that substep without a refusal
    calls = []
    integrators.integrate_rk43(lambda t, y: calls.append(t) or [y[0]], 0.0101, y, 0.02, 1e-8, 1e-12, substep=sub)
    assert len(calls) == 1 + 4 * 1


# ---------------------------------------------------------------- the FMU

def fmu_globals():
    """The module globals the running Mechanism FMU's methods use (the FMU runs in this process)."""
    return sys.modules["hydrocosim_fmu_mechanism"].Mechanism.advance.__globals__


def counting(monkeypatch, module, names):
    """Count the calls of module.<name> for each name."""
    counts = dict.fromkeys(names, 0)
    for name in names:
        original = getattr(module, name)

        def wrapper(*args, _name=name, _original=original, **kwargs):
            counts[_name] += 1
            return _original(*args, **kwargs)
        monkeypatch.setattr(module, name, wrapper)
    return counts


SEED_Q0 = {"q0[1]": 1.396, "q0[2]": -0.524, "q0[3]": -1.222}
OUTPUTS = ([f"{v}[{k}]" for v in ("q", "qd", "qdd", "qdd_free", "Minv") for k in (1, 2, 3)]
           + [f"{v}[{j}]" for v in ("p_tip", "rpy_tip") for j in (1, 2, 3)] + ["E_kin"])
STATE = [f"q[{k}]" for k in (1, 2, 3)] + [f"qd[{k}]" for k in (1, 2, 3)]


def seed_torques(t):
    s = math.sin(math.pi * t)
    return {"Q[1]": 10.0 * s, "Q[2]": -6.0 * s, "Q[3]": -3.0 * s}


def drive(arm, steps, impedance_from=None):
    """The seed's calls per step: set Q, step, get q and qd, get every output; the outputs of every step."""
    out = []
    for i in range(steps):
        torques = seed_torques(arm.time)
        if impedance_from is not None and i >= impedance_from:
            torques |= {"K[2]": -50.0, "D[1]": -3.0, "dQdt[3]": 20.0}
        arm.set(torques)
        arm.step(1e-3)
        out.append(arm.get(*STATE) + arm.get(*OUTPUTS))
    return out


def test_reuse_of_the_state_terms_gives_the_same_bits(fmu_dir, monkeypatch):
    path = build_fmu("Mechanism", 3, fmu_dir)
    runs, calls = [], []
    for memo in (True, False):
        with Single(path, parameters=SEED_Q0 | {"m_payload": 4.0, "qd0[2]": 0.3}) as arm:
            g = fmu_globals()
            if not memo:
                monkeypatch.setitem(g, "MEMO_SIZE", 0)
            counts = counting(monkeypatch, g["dyn"], ["factor_and_bias", "rate_and_terms"])
            runs.append(drive(arm, 60, impedance_from=30))
            calls.append(counts["factor_and_bias"] + counts["rate_and_terms"])
            monkeypatch.undo()
    assert runs[0] == runs[1]  # exact
    assert calls[0] == 4 * 60 + 1 and calls[1] == (5 + 2) * 60  # 4 a step; without reuse 5 + 2 for the outputs


def test_a_step_taken_again_from_a_restored_state_recalls_its_first_stage(fmu_dir, monkeypatch):
    """The iterative scheme's pattern: save the state, step, restore, step again with other torques. The
    restored state is a copy, so the end state's terms come back by value: again 4 evaluations, not 5, and
    the same bits as a fresh instance taking that step."""
    path = build_fmu("Mechanism", 3, fmu_dir)
    with Single(path, parameters=SEED_Q0) as arm, Single(path, parameters=SEED_Q0, name="fresh") as fresh:
        for unit in (arm, fresh):
            drive(unit, 3)
        counts = counting(monkeypatch, fmu_globals()["dyn"], ["factor_and_bias", "rate_and_terms"])
        saved = arm.slave.get_state()
        arm.set(seed_torques(arm.time))
        arm.step(1e-3)
        arm.slave.set_state(saved)
        arm.time -= 1e-3
        counts.update(factor_and_bias=0, rate_and_terms=0)
        other = {"Q[1]": 7.0, "Q[2]": 2.0, "Q[3]": -1.0}
        arm.set(other)
        arm.step(1e-3)
        assert counts["rate_and_terms"] == 4 and counts["factor_and_bias"] == 0
        fresh.set(other)
        fresh.step(1e-3)
        assert arm.get(*OUTPUTS) == fresh.get(*OUTPUTS)  # exact
        arm.slave.free_state(saved)


def test_reading_q_and_qd_evaluates_no_dynamics(fmu_dir, monkeypatch):
    path = build_fmu("Mechanism", 3, fmu_dir)
    with Single(path, parameters=SEED_Q0) as arm:
        arm.set(seed_torques(0.0))
        arm.get(*OUTPUTS)
        dynamics = fmu_globals()["dyn"]
        names = ["factor_and_bias", "rate_and_terms", "rate_by_recursion", "mass_and_bias", "planar_mass_and_bias",
                 "spatial_mass_and_bias", "factored_accelerations", "compliance_of", "factored_kinetic_energy",
                 "tip_pose", "forward_dynamics", "forward_dynamics_and_compliance", "kinetic_energy"]
        counts = counting(monkeypatch, dynamics, names)
        arm.set(seed_torques(1e-3))
        arm.step(1e-3)
        # one substep: its first stage from the terms kept at the start state, four evaluated in one call each
        assert counts["rate_and_terms"] == 4 and counts["factored_accelerations"] == 1
        assert counts["factor_and_bias"] == 0
        counts.update(dict.fromkeys(names, 0))
        state = arm.get(*STATE)
        arm.get(*STATE)
        assert not any(counts.values()), counts
        arm.set(seed_torques(2e-3))  # an input set: the outputs are stale, q and qd still cost nothing
        assert arm.get(*STATE) == state and not any(counts.values()), counts
        qdd = arm.get("qdd[1]", "qdd[2]", "qdd[3]", "Minv[2]", "qdd_free[3]")
        assert counts["factored_accelerations"] == 1 and counts["compliance_of"] == 1
        assert counts["factor_and_bias"] == 0  # the step's last stage was at this state
        assert counts["tip_pose"] == 0 and counts["factored_kinetic_energy"] == 0
        arm.get("p_tip[1]", "rpy_tip[3]", "p_tip[2]")
        assert counts["tip_pose"] == 1 and counts["factored_kinetic_energy"] == 0
        arm.get("E_kin")
        assert counts["factored_kinetic_energy"] == 1 and counts["factor_and_bias"] == 0
        arm.get(*OUTPUTS)  # nothing changed: nothing recomputed
        assert counts["factored_accelerations"] == 1 and counts["tip_pose"] == 1
        counts.update(dict.fromkeys(names, 0))
        arm.step(1e-3)  # the next step starts from the kept terms again
        assert counts["rate_and_terms"] == 4 and counts["factored_accelerations"] == 1
    # the values read are those of the dynamics at the state and the torques set
    chain = paper_arm()
    chain = dyn.Chain(chain.offsets, chain.masses, chain.coms, chain.inertias, tip=(0.8, 0.0, 0.0))
    q, qd = state[:3], state[3:]
    tau = list(seed_torques(2e-3).values())
    expected = dyn.forward_dynamics(chain, q, qd, tau, (0.0, 0.0, -9.81))
    assert np.allclose(qdd[:3], expected, rtol=1e-12, atol=1e-12)


def test_fmu_stays_within_1e9_rad_of_the_dormand_prince_integration(fmu_dir):
    """Seed-sized torques held over 1 ms steps for 2 s: the FMU's RK4(3) against Dormand-Prince 5(4) at the
    same tolerance over the generic CRBA and RNEA (how the FMU integrated before)."""
    chain = paper_arm()
    gravity = (0.0, 0.0, -9.81)
    y = [1.396, -0.524, -1.222, 0.0, 0.0, 0.0]
    substep, worst = None, 0.0
    with Single(build_fmu("Mechanism", 3, fmu_dir), parameters=SEED_Q0) as arm:
        for i in range(2000):
            t = i * 1e-3
            tau = list(seed_torques(t).values())
            arm.set(seed_torques(t))
            arm.step(1e-3)

            def f(_, s, tau=tau):
                m = dyn.composite_mass_matrix(chain, s[:3])
                h = dyn.rnea(chain, s[:3], s[3:], [0.0] * 3, gravity)
                return s[3:] + linalg.cholesky_solve(m, [a - b for a, b in zip(tau, h)])
            y, substep, _ = checks.integrate_dopri(f, t, y, 1e-3, 1e-10, 1e-10, substep)
            worst = max(worst, max(abs(a - b) for a, b in zip(arm.get(*STATE)[:3], y[:3])))
    assert max(abs(x) for x in y[3:]) > 0.3  # the arm moved
    assert worst < 1e-9


def test_outputs_keep_their_values_under_a_non_finite_input(fmu_dir):
    """An input set to NaN after a step: every output, also of a group not read yet, is what it would have
    been read before the NaN (the state and torques of the last finite inputs), and finite."""
    path = build_fmu("Mechanism", 3, fmu_dir)
    with Single(path, parameters=SEED_Q0) as bad, Single(path, parameters=SEED_Q0) as good:
        for arm in (bad, good):
            arm.set(seed_torques(0.1))
            arm.step(1e-3)
            arm.get(*STATE)
        bad.set({"Q[2]": float("nan")})
        got = bad.get(*OUTPUTS)
        assert got == good.get(*OUTPUTS) and all(math.isfinite(x) for x in got)
