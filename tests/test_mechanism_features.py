"""The Mechanism beyond the paper's example: a payload at the tool, the tool pose, spatial chains."""
import math

import numpy as np
import pytest

from fmu_helpers import Single
from hydrocosim.build import build_fmu
from hydrocosim.physics import dynamics as dyn
from hydrocosim.physics import kinematics as kin
from mujoco_chain import SPATIAL, random_chain


def spatial_chain(rng, n):
    """A random spatial chain (tests/mujoco_chain.py) with a random tool point."""
    c, _ = random_chain(rng, n, SPATIAL)
    return dyn.Chain(c.offsets, c.masses, c.coms, c.inertias, c.axes, tip=tuple(rng.uniform(-0.3, 1.0, 3)))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_payload_equals_an_extra_link_held_at_the_tool(seed):
    """A point mass at the tip folded into the last link (parallel axes) gives the same joint torques, by
    Newton-Euler, as the chain with one more link carrying the mass at the tip, its joint held still."""
    rng = np.random.default_rng(seed)
    n, mass = 4, 7.5
    chain = spatial_chain(rng, n)
    loaded = dyn.with_payload(chain, mass, chain.tip)
    extra = dyn.Chain(chain.offsets + [chain.tip], chain.masses + [mass], chain.coms + [(0.0, 0.0, 0.0)],
                      chain.inertias + [((0.0,) * 3,) * 3], chain.axes + [kin.IDENTITY])
    g = (0.0, 0.0, -9.81)
    for _ in range(5):
        q, qd, qdd = (list(rng.uniform(-2, 2, n)) for _ in range(3))
        tau = dyn.rnea(loaded, q, qd, qdd, g)
        ref = dyn.rnea(extra, q + [0.0], qd + [0.0], qdd + [0.0], g)[:n]
        assert np.allclose(tau, ref, rtol=1e-12, atol=1e-10)
        assert not np.allclose(tau, dyn.rnea(chain, q, qd, qdd, g), rtol=1e-3)  # the payload matters


def test_rpy_round_trip():
    rng = np.random.default_rng(5)
    for _ in range(50):
        rpy = (rng.uniform(-3, 3), rng.uniform(-1.5, 1.5), rng.uniform(-3, 3))
        assert np.allclose(kin.matrix_rpy(kin.rpy_matrix(rpy)), rpy, atol=1e-12)


def test_mechanism_fmu_payload_and_tool_pose(fmu_dir):
    """The paper's planar arm holding a payload: the tool yaw is q1 + q2 + q3, the tip where the links put it,
    and a payload at the tip slows the arm's response to the same torques."""
    path = build_fmu("Mechanism", 3, fmu_dir)
    q0 = (1.396, -0.524, -1.222)
    torques = {"Q[1]": 40.0, "Q[2]": -10.0, "Q[3]": 5.0}
    with Single(path, inputs=torques) as bare, Single(path, parameters={"m_payload": 20.0}, inputs=torques) as held:
        yaw = bare.get("rpy_tip[3]")
        assert yaw == pytest.approx(math.remainder(sum(q0), 2 * math.pi), abs=1e-12)
        assert bare.get("rpy_tip[1]") == pytest.approx(0.0, abs=1e-12)
        assert held.get("rpy_tip[2]") == pytest.approx(0.0, abs=1e-12)
        angles = np.cumsum(q0)
        tip = 0.8 * np.array([np.cos(angles).sum(), np.sin(angles).sum()])
        assert [bare.get("p_tip[1]"), bare.get("p_tip[2]")] == pytest.approx(list(tip), abs=1e-12)
        inertia = ((0.32, 0.0, 0.0), (0.0, 0.32, 0.0), (0.0, 0.0, 0.32))
        paper = dyn.Chain([(0.0, 0.0, 0.0), (0.8, 0.0, 0.0), (0.8, 0.0, 0.0)], [6.0] * 3, [(0.4, 0.0, 0.0)] * 3,
                          [inertia] * 3, tip=(0.8, 0.0, 0.0))
        expected = dyn.forward_dynamics(dyn.with_payload(paper, 20.0, paper.tip), list(q0), [0.0] * 3,
                                        list(torques.values()), (0.0, 0.0, -9.81))
        got = [held.get(f"qdd[{k}]") for k in (1, 2, 3)]
        assert got == pytest.approx(expected, rel=1e-12)
        assert abs(got[2]) < 0.8 * abs(bare.get("qdd[3]"))  # the payload slows the last joint (34 vs 50 rad/s2)
