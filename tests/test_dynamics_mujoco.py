"""Dynamics against an independent engine: the physics core and the Mechanism FMU against MuJoCo.

For 1-, 3- and 10-link chains, planar (every C_k = identity, data in the xy plane) and spatial
(random roll-pitch-yaw per joint: axes not parallel, 3D offsets and centres of mass), with and
without gravity, on random states (q, qd, tau) with fixed seeds:
  (a) dyn.mass_matrix       vs MuJoCo's M(q)          (mj_fullM),
  (b) dyn.bias_forces       vs MuJoCo's qfrc_bias     (Coriolis + centrifugal + gravity),
  (c) dyn.forward_dynamics  vs MuJoCo's qacc          (qfrc_applied = tau),
  (d) the Mechanism FMU: qdd(Q = tau) vs qacc, M^-1 columns qdd(Q = e_i) - qdd(Q = 0) vs
      inv(M_mujoco), and -M_mujoco qdd(Q = 0) vs qfrc_bias,
each to 1e-9 relative: ||a - b|| <= 1e-9 max(||b||, floor) with the floor 1e-3 times the size of
the terms a quantity is made of (it only matters where the quantity vanishes, e.g. the bias of a
resting chain without gravity or of a single link without gravity).

The tolerance needs no conditioning allowance: M(q) of these chains has cond(M) < 1e5 (asserted),
so a Cholesky solve loses at most ~1e-11; measured errors are all below ~1e-13 (the worst ones
are written to the terminal at the end of the module).
"""
import zlib

import numpy as np
import pytest

from fmu_helpers import Single
from hydrocosim.build import build_fmu
from hydrocosim.physics import dynamics as dyn
from mujoco_chain import (
    PLANAR,
    SPATIAL,
    MujocoChain,
    floors,
    mechanism_parameters,
    model_deviation,
    random_chain,
    random_state,
    relative_error,
)

RTOL = 1e-9
FLOOR = 1e-3
MAX_COND = 1e5
GRAVITIES = {"zero": (0.0, 0.0, 0.0), "tilted": (0.3, -9.81, 1.2)}
LINKS = (1, 3, 10)
CASES = [(n, kind, g) for n in LINKS for kind in (PLANAR, SPATIAL) for g in GRAVITIES]
IDS = [f"{n}-{kind}-{g}" for n, kind, g in CASES]
CORE_STATES = 8
FMU_STATES = {1: 5, 3: 5, 10: 3}

WORST = {}


def _record(quantity, value):
    WORST[quantity] = max(WORST.get(quantity, 0.0), value)


@pytest.fixture(scope="module", autouse=True)
def report_worst(request):
    """Write the worst relative errors measured in this module to the terminal."""
    yield
    plugins = request.config.pluginmanager
    reporter, capture = plugins.getplugin("terminalreporter"), plugins.getplugin("capturemanager")
    if reporter is not None and capture is not None and WORST:
        with capture.global_and_fixture_disabled():
            reporter.write_line("")
            reporter.write_line("worst relative errors against MuJoCo: " + ", ".join(
                f"{k} {v:.1e}" for k, v in sorted(WORST.items())))


def case_seed(n, kind, gravity):
    return zlib.crc32(f"mujoco-{n}-{kind}-{gravity}".encode())


class Case:
    """A random chain, its MuJoCo model and random states; state 0 rests (qd = 0, tau = 0) and
    state 1 coasts (tau = 0)."""

    def __init__(self, n, kind, gravity_name, states):
        rng = np.random.default_rng(case_seed(n, kind, gravity_name))
        self.n, self.kind = n, kind
        self.gravity = GRAVITIES[gravity_name]
        self.chain, self.rpy = random_chain(rng, n, kind)
        self.mj = MujocoChain(self.chain, self.gravity)
        self.states = []
        for i in range(states):
            q, qd, tau = random_state(rng, n)
            if i == 0:
                qd, tau = np.zeros(n), np.zeros(n)
            elif i == 1:
                tau = np.zeros(n)
            self.states.append((q, qd, tau))

    def reference(self, q, qd, tau):
        """MuJoCo's (M, h, qacc) and the floors of h and qacc."""
        m, h, qacc = self.mj.all(q, qd, tau)
        cond = np.linalg.cond(m)
        assert cond < MAX_COND, cond
        return (m, h, qacc) + floors(self.chain, m, qd, tau, self.gravity, FLOOR)


@pytest.fixture(scope="module", params=CASES, ids=IDS)
def case(request):
    n, kind, g = request.param
    return Case(n, kind, g, CORE_STATES)


def test_mjcf_model_holds_the_chain_data(case):
    """The compiled MuJoCo model is the chain: nothing rounded, bounded, balanced or added."""
    assert model_deviation(case.mj.model, case.chain, case.gravity) < 1e-13


def test_random_chains_are_planar_or_spatial(case):
    """Planar: every joint axis is the base Z and all data lies in z = 0; spatial: no two
    consecutive joint axes are parallel (checked in the base frame at q = 0 and at a random q)."""
    chain = case.chain
    for q in (np.zeros(case.n), case.states[-1][0]):
        rot, axes = np.eye(3), []
        for r in dyn.rotations(chain, q):
            rot = rot @ np.asarray(r)
            axes.append(rot[:, 2])
        if case.kind == PLANAR:
            assert all(np.allclose(a, [0.0, 0.0, 1.0], atol=1e-15) for a in axes)
            assert all(v[2] == 0.0 for v in chain.offsets + chain.coms)
        else:
            assert all(np.linalg.norm(np.cross(a, b)) > 0.05 for a, b in zip(axes, axes[1:]))


def test_mass_matrix_matches_mujoco(case):
    worst = 0.0
    for q, qd, tau in case.states:
        m_ref = case.reference(q, qd, tau)[0]
        m = np.array(dyn.mass_matrix(case.chain, list(q)))
        assert np.array_equal(m, m.T)
        err = relative_error(m, m_ref)
        worst = max(worst, err)
        assert err <= RTOL, (q, err)
    _record("core M", worst)


def test_bias_forces_match_mujoco(case):
    worst = 0.0
    for q, qd, tau in case.states:
        _, h_ref, _, floor, _ = case.reference(q, qd, tau)
        h = dyn.bias_forces(case.chain, list(q), list(qd), case.gravity)
        err = relative_error(h, h_ref, floor)
        worst = max(worst, err)
        assert err <= RTOL, (q, qd, err)
    _record("core bias", worst)


def test_forward_dynamics_matches_mujoco(case):
    worst = 0.0
    for q, qd, tau in case.states:
        m_ref, h_ref, qacc_ref, h_floor, floor = case.reference(q, qd, tau)
        # MuJoCo's own books balance: M qacc + qfrc_bias = qfrc_applied
        assert relative_error(m_ref @ qacc_ref + h_ref, tau, np.linalg.norm(h_ref) + h_floor / FLOOR) < 1e-12
        qacc = dyn.forward_dynamics(case.chain, list(q), list(qd), list(tau), case.gravity)
        err = relative_error(qacc, qacc_ref, floor)
        worst = max(worst, err)
        assert err <= RTOL, (q, qd, tau, err)
    _record("core qacc", worst)


@pytest.mark.parametrize("n,kind,g", CASES, ids=IDS)
def test_mechanism_fmu_matches_mujoco(fmu_dir, n, kind, g):
    """The Mechanism FMU's lazily computed qdd[k] for several inputs Q at its initial state."""
    case = Case(n, kind, g, FMU_STATES[n])
    path = build_fmu("Mechanism", n, fmu_dir)
    names = [f"qdd[{k}]" for k in range(1, n + 1)]
    worst = {"FMU qacc": 0.0, "FMU M^-1": 0.0, "FMU bias": 0.0}
    for q, qd, tau in case.states:
        m_ref, h_ref, qacc_ref, h_floor, a_floor = case.reference(q, qd, tau)
        with Single(path, parameters=mechanism_parameters(case.chain, case.rpy, case.gravity, q, qd)) as fmu:
            def qdd(torques):
                fmu.set({f"Q[{k + 1}]": torques[k] for k in range(n)})
                return np.array(fmu.get(*names), dtype=float).reshape(n)

            assert np.array_equal(np.array(fmu.get(*[f"q[{k}]" for k in range(1, n + 1)])).reshape(n), q)
            qacc = qdd(tau)
            free = qdd(np.zeros(n))
            minv = np.column_stack([qdd(e) - free for e in np.eye(n)])
            again = qdd(tau)  # nothing stepped: the same input gives the same output
        assert np.array_equal(again, qacc)
        minv_ref = np.linalg.inv(m_ref)
        errors = {
            "FMU qacc": relative_error(qacc, qacc_ref, a_floor),
            "FMU M^-1": relative_error(minv, minv_ref),
            "FMU bias": relative_error(-m_ref @ free, h_ref, h_floor),
        }
        for key, err in errors.items():
            worst[key] = max(worst[key], err)
            assert err <= RTOL, (key, q, qd, tau, err)
    for key, value in worst.items():
        _record(key, value)
