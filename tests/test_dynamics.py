"""The dynamics against an independent formulation (paper eq. 7).

The package computes M(q) by the composite-rigid-body algorithm and h(q, qd) by recursive
Newton-Euler. Here they are checked against
- a geometric-Jacobian formulation written with numpy in this file (forward kinematics from the
  chain data, M = sum m Jv^T Jv + Jw^T I_world Jw, V = -sum m g . r_C),
- the Lagrange equations with dM/dq and dV/dq by central finite differences,
- the textbook closed form of the planar two-link arm, and energy conservation.
"""
import math
import random
import zlib

import numpy as np
import pytest

from hydrocosim import integrator_checks as checks
from hydrocosim.physics import dynamics as dyn
from hydrocosim.physics import kinematics as kin

FD = 1e-6


# ---------------------------------------------------------------- chains

def paper_arm(tip=(0.8, 0.0, 0.0)):
    inertia = ((0.32, 0.0, 0.0), (0.0, 0.32, 0.0), (0.0, 0.0, 0.32))
    return dyn.Chain(offsets=[(0, 0, 0), (0.8, 0, 0), (0.8, 0, 0)], masses=[6.0] * 3,
                     coms=[(0.4, 0, 0)] * 3, inertias=[inertia] * 3,
                     axes=[kin.IDENTITY] * 3, tip=tip)


def random_rotation(rng):
    return np.array(kin.rpy_matrix((rng.uniform(-math.pi, math.pi), rng.uniform(-1.5, 1.5),
                                    rng.uniform(-math.pi, math.pi))))


def random_inertia(rng):
    """Symmetric positive definite central inertia: rotated principal moments that satisfy the
    triangle inequality (those of a real body)."""
    x, y, z = (rng.uniform(0.05, 1.0) for _ in range(3))  # second moments of the mass
    principal = np.diag([y + z, x + z, x + y])
    r = random_rotation(rng)
    i = r @ principal @ r.T
    i = 0.5 * (i + i.T)
    return tuple(tuple(float(v) for v in row) for row in i)


def random_chain(rng, n):
    vec = lambda s: tuple(rng.uniform(-s, s) for _ in range(3))
    axes = [tuple(tuple(float(v) for v in row) for row in random_rotation(rng)) for _ in range(n)]
    return dyn.Chain(offsets=[vec(1.0) for _ in range(n)],
                     masses=[rng.uniform(0.5, 10.0) for _ in range(n)],
                     coms=[vec(0.5) for _ in range(n)],
                     inertias=[random_inertia(rng) for _ in range(n)],
                     axes=axes, tip=vec(0.5))


def chains():
    rng = random.Random(20240601)
    return [("paper", paper_arm())] + [(f"random{n}_{i}", random_chain(rng, n))
                                       for n in (1, 3, 6) for i in range(2)]


CHAINS = chains()
IDS = [name for name, _ in CHAINS]


def random_state(rng, n):
    return ([rng.uniform(-math.pi, math.pi) for _ in range(n)],
            [rng.uniform(-2.0, 2.0) for _ in range(n)])


# ---------------------------------------------------------------- independent formulation (numpy)

def rz(q):
    c, s = math.cos(q), math.sin(q)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def forward_kinematics(chain, q):
    """Per link k: origin O_k and rotation R_0k in the base frame, from the Chain docstring:
    O_k = O_{k-1} + R_0,k-1 L_{k-1}; R_0k = R_0,k-1 C_k R_z(q_k)."""
    pos, rot = np.zeros(3), np.eye(3)
    out = []
    for k in range(chain.n):
        pos = pos + rot @ np.array(chain.offsets[k])
        rot = rot @ np.array(chain.axes[k]) @ rz(q[k])
        out.append((pos, rot))
    return out


def jacobian_mass_matrix(chain, q):
    fk = forward_kinematics(chain, q)
    n = chain.n
    m = np.zeros((n, n))
    axes = [rot[:, 2] for _, rot in fk]          # joint axis Z_j in the base frame
    origins = [pos for pos, _ in fk]
    for k in range(n):
        pos, rot = fk[k]
        com = pos + rot @ np.array(chain.coms[k])
        jv, jw = np.zeros((3, n)), np.zeros((3, n))
        for j in range(k + 1):
            jw[:, j] = axes[j]
            jv[:, j] = np.cross(axes[j], com - origins[j])
        inertia = rot @ np.array(chain.inertias[k]) @ rot.T
        m += chain.masses[k] * jv.T @ jv + jw.T @ inertia @ jw
    return m


def numpy_potential(chain, q, g):
    total = 0.0
    for k, (pos, rot) in enumerate(forward_kinematics(chain, q)):
        total -= chain.masses[k] * np.dot(g, pos + rot @ np.array(chain.coms[k]))
    return total


def mm(chain, q):
    return np.array(dyn.mass_matrix(chain, q))


def dm_dq(chain, q, i, h=FD):
    qp, qm = list(q), list(q)
    qp[i] += h
    qm[i] -= h
    return (mm(chain, qp) - mm(chain, qm)) / (2 * h)


def grad_potential(chain, q, g, h=FD):
    out = np.zeros(chain.n)
    for i in range(chain.n):
        qp, qm = list(q), list(q)
        qp[i] += h
        qm[i] -= h
        out[i] = (dyn.potential_energy(chain, qp, g) - dyn.potential_energy(chain, qm, g)) / (2 * h)
    return out


def lagrange_bias(chain, q, qd, g):
    """h_i = sum_j dM_ij/dt qd_j - 1/2 qd^T dM/dq_i qd + dV/dq_i."""
    qd = np.array(qd)
    dms = [dm_dq(chain, q, i) for i in range(chain.n)]
    mdot = sum(dms[k] * qd[k] for k in range(chain.n))
    return mdot @ qd - 0.5 * np.array([qd @ d @ qd for d in dms]) + grad_potential(chain, q, g)


# ---------------------------------------------------------------- mass matrix and kinetic energy

@pytest.mark.parametrize("name,chain", CHAINS, ids=IDS)
def test_mass_matrix_against_jacobian_formulation(name, chain):
    rng = random.Random(zlib.crc32(name.encode()) % 1000)
    for _ in range(5):
        q, _ = random_state(rng, chain.n)
        m = mm(chain, q)
        ref = jacobian_mass_matrix(chain, q)
        assert np.allclose(m, ref, rtol=0, atol=1e-12 * np.abs(ref).max())


@pytest.mark.parametrize("name,chain", CHAINS, ids=IDS)
def test_kinetic_energy_quadratic_form_and_polarization(name, chain):
    rng = random.Random(1 + zlib.crc32(name.encode()) % 1000)
    n = chain.n
    for _ in range(5):
        q, qd = random_state(rng, n)
        m = mm(chain, q)
        # symmetric positive definite
        assert np.array_equal(m, m.T)
        assert np.linalg.eigvalsh(m).min() > 0.0
        # T = 1/2 qd^T M qd, and T from the independent Jacobian M
        t = dyn.kinetic_energy(chain, q, qd)
        assert t == pytest.approx(0.5 * np.array(qd) @ m @ np.array(qd), rel=1e-12)
        assert t == pytest.approx(0.5 * np.array(qd) @ jacobian_mass_matrix(chain, q) @ np.array(qd),
                                  rel=1e-12)
        # Hessian of T in qd by polarization: M_ij = T(e_i + e_j) - T(e_i) - T(e_j)
        e = np.eye(n)
        te = [dyn.kinetic_energy(chain, q, list(e[i])) for i in range(n)]
        hess = np.zeros((n, n))
        for i in range(n):
            for j in range(n):
                tij = dyn.kinetic_energy(chain, q, list(e[i] + e[j]))
                hess[i, j] = tij - te[i] - te[j] if i != j else 2.0 * te[i]
        assert np.allclose(m, hess, rtol=0, atol=1e-12 * np.abs(m).max())


# ---------------------------------------------------------------- bias forces

@pytest.mark.parametrize("name,chain", CHAINS, ids=IDS)
def test_bias_forces_equal_lagrange_equations(name, chain):
    """Finite differences with step 1e-6: measured agreement ~1e-9 of the scale."""
    rng = random.Random(2 + zlib.crc32(name.encode()) % 1000)
    for _ in range(3):
        q, qd = random_state(rng, chain.n)
        g = np.array([rng.uniform(-10, 10) for _ in range(3)])
        h = np.array(dyn.bias_forces(chain, q, qd, tuple(g)))
        ref = lagrange_bias(chain, q, qd, g)
        scale = max(np.abs(ref).max(), 1.0)
        assert np.allclose(h, ref, rtol=0, atol=1e-7 * scale), (h, ref)
        # the potential itself against the numpy forward kinematics
        assert dyn.potential_energy(chain, q, tuple(g)) == pytest.approx(
            numpy_potential(chain, q, g), rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("name,chain", CHAINS, ids=IDS)
def test_rnea_is_m_qdd_plus_h(name, chain):
    rng = random.Random(3 + zlib.crc32(name.encode()) % 1000)
    for _ in range(5):
        q, qd = random_state(rng, chain.n)
        qdd = [rng.uniform(-5, 5) for _ in range(chain.n)]
        g = (rng.uniform(-10, 10), rng.uniform(-10, 10), rng.uniform(-10, 10))
        tau = np.array(dyn.rnea(chain, q, qd, qdd, g))
        ref = mm(chain, q) @ np.array(qdd) + np.array(dyn.bias_forces(chain, q, qd, g))
        assert np.allclose(tau, ref, rtol=0, atol=1e-10 * max(np.abs(ref).max(), 1.0))


@pytest.mark.parametrize("name,chain", CHAINS, ids=IDS)
def test_forward_dynamics_inverts_rnea(name, chain):
    rng = random.Random(4 + zlib.crc32(name.encode()) % 1000)
    for _ in range(5):
        q, qd = random_state(rng, chain.n)
        tau = [rng.uniform(-50, 50) for _ in range(chain.n)]
        g = (0.0, 0.0, -9.81)
        qdd = dyn.forward_dynamics(chain, q, qd, tau, g)
        back = dyn.rnea(chain, q, qd, qdd, g)
        assert np.allclose(back, tau, rtol=0, atol=1e-10 * max(np.abs(tau).max(), 1.0))
        # and against numpy's solve of the independent M
        m = jacobian_mass_matrix(chain, q)
        h = np.array(dyn.bias_forces(chain, q, qd, g))
        assert np.allclose(qdd, np.linalg.solve(m, np.array(tau) - h), rtol=1e-9, atol=1e-9)


# ---------------------------------------------------------------- planar closed forms

def test_planar_two_link_textbook_mass_matrix():
    rng = random.Random(77)
    for _ in range(10):
        l1 = rng.uniform(0.2, 2.0)
        m1, m2 = rng.uniform(0.5, 10), rng.uniform(0.5, 10)
        lc1, lc2 = rng.uniform(-1, 1), rng.uniform(-1, 1)
        i1, i2 = rng.uniform(0.01, 1), rng.uniform(0.01, 1)
        chain = dyn.Chain(offsets=[(0, 0, 0), (l1, 0, 0)], masses=[m1, m2],
                          coms=[(lc1, 0, 0), (lc2, 0, 0)],
                          inertias=[((0.7, 0, 0), (0, 0.9, 0), (0, 0, i1)),
                                    ((0.4, 0, 0), (0, 0.6, 0), (0, 0, i2))])
        for _ in range(5):
            q = [rng.uniform(-math.pi, math.pi), rng.uniform(-math.pi, math.pi)]
            c2 = math.cos(q[1])
            m11 = i1 + i2 + m1 * lc1 ** 2 + m2 * (l1 ** 2 + lc2 ** 2 + 2 * l1 * lc2 * c2)
            m12 = i2 + m2 * (lc2 ** 2 + l1 * lc2 * c2)
            m22 = i2 + m2 * lc2 ** 2
            m = dyn.mass_matrix(chain, q)
            assert m[0][0] == pytest.approx(m11, rel=1e-12)
            assert m[0][1] == pytest.approx(m12, rel=1e-12, abs=1e-12 * m11)
            assert m[1][0] == pytest.approx(m12, rel=1e-12, abs=1e-12 * m11)
            assert m[1][1] == pytest.approx(m22, rel=1e-12)


def test_planar_two_link_textbook_coriolis():
    """h1 = -m2 l1 lc2 sin q2 (2 qd1 qd2 + qd2^2), h2 = m2 l1 lc2 sin q2 qd1^2 (no gravity)."""
    l1, m1, m2, lc1, lc2 = 0.9, 3.0, 2.0, 0.4, 0.35
    inertia = ((0.1, 0, 0), (0, 0.1, 0), (0, 0, 0.05))
    chain = dyn.Chain([(0, 0, 0), (l1, 0, 0)], [m1, m2], [(lc1, 0, 0), (lc2, 0, 0)], [inertia] * 2)
    rng = random.Random(5)
    for _ in range(10):
        q = [rng.uniform(-3, 3), rng.uniform(-3, 3)]
        qd = [rng.uniform(-3, 3), rng.uniform(-3, 3)]
        hh = m2 * l1 * lc2 * math.sin(q[1])
        h = dyn.bias_forces(chain, q, qd)
        assert h[0] == pytest.approx(-hh * (2 * qd[0] * qd[1] + qd[1] ** 2), rel=1e-12, abs=1e-12)
        assert h[1] == pytest.approx(hh * qd[0] ** 2, rel=1e-12, abs=1e-12)


def test_gravity_perpendicular_to_plane_gives_no_torque():
    chain = paper_arm()
    rng = random.Random(6)
    for _ in range(10):
        q, qd = random_state(rng, 3)
        g = (0.0, 0.0, -9.81)
        assert np.allclose(dyn.bias_forces(chain, q, [0.0] * 3, g), 0.0, rtol=0, atol=1e-12)
        assert np.allclose(dyn.bias_forces(chain, q, qd, g), dyn.bias_forces(chain, q, qd),
                           rtol=0, atol=1e-12)
        assert dyn.potential_energy(chain, q, g) == pytest.approx(0.0, abs=1e-12)


def test_gravity_in_plane_equals_potential_gradient():
    chain = paper_arm()
    g = (0.0, -9.81, 0.0)
    rng = random.Random(7)
    for _ in range(10):
        q, _ = random_state(rng, 3)
        tau_g = np.array(dyn.bias_forces(chain, q, [0.0] * 3, g))
        assert np.allclose(tau_g, grad_potential(chain, q, g), rtol=0, atol=1e-7)
        # closed form: tau_i = 9.81 * sum_{k >= i} m_k (x_Ck - x_Oi), x along the base X axis
        angles = np.cumsum(q)
        x_origin = np.concatenate([[0.0], np.cumsum(0.8 * np.cos(angles[:-1]))])
        x_com = x_origin + 0.4 * np.cos(angles)
        closed = [9.81 * sum(6.0 * (x_com[k] - x_origin[i]) for k in range(i, 3)) for i in range(3)]
        assert np.allclose(tau_g, closed, rtol=0, atol=1e-12)
    # arm stretched along +X, gravity along -Y: every joint is loaded, torques positive
    tau0 = dyn.bias_forces(chain, [0.0] * 3, [0.0] * 3, g)
    assert tau0 == pytest.approx([9.81 * 6 * (0.4 + 1.2 + 2.0), 9.81 * 6 * (0.4 + 1.2), 9.81 * 6 * 0.4],
                                 rel=1e-12)


# ---------------------------------------------------------------- energy and tip

def test_energy_conserved_free_planar_arm():
    chain = paper_arm()
    n = chain.n

    def f(t, y):
        return list(y[n:]) + list(dyn.forward_dynamics(chain, y[:n], y[n:], [0.0] * n))

    y0 = [1.396, -0.524, -1.222, 1.5, -2.0, 1.0]
    t0 = dyn.kinetic_energy(chain, y0[:n], y0[n:])
    y, _, count = checks.integrate_dopri(f, 0.0, y0, 1.0, rtol=1e-11, atol=1e-12)
    t1 = dyn.kinetic_energy(chain, y[:n], y[n:])
    assert count > 10
    assert abs(t1 - t0) <= 1e-8 * t0
    assert max(abs(a - b) for a, b in zip(y, y0)) > 0.1  # the arm did move
    # the generalized momentum of the first joint (cyclic coordinate) is conserved too
    p0 = (mm(chain, y0[:n]) @ np.array(y0[n:]))[0]
    p1 = (mm(chain, y[:n]) @ np.array(y[n:]))[0]
    assert abs(p1 - p0) <= 1e-8 * max(abs(p0), 1.0)


def test_tip_position_planar_arm():
    chain = paper_arm(tip=(0.8, 0.0, 0.0))
    assert np.allclose(dyn.tip_position(chain, [0.0, 0.0, 0.0]), (2.4, 0.0, 0.0), rtol=0, atol=1e-15)
    assert np.allclose(dyn.tip_position(chain, [math.pi / 2, 0.0, 0.0]), (0.0, 2.4, 0.0),
                       rtol=0, atol=1e-15)
    rng = random.Random(8)
    for _ in range(10):
        q = [rng.uniform(-3, 3) for _ in range(3)]
        a = np.cumsum(q)
        expected = (0.8 * np.cos(a).sum(), 0.8 * np.sin(a).sum(), 0.0)
        assert np.allclose(dyn.tip_position(chain, q), expected, rtol=0, atol=1e-14)


@pytest.mark.parametrize("name,chain", CHAINS[1:], ids=IDS[1:])
def test_tip_position_random_chain(name, chain):
    rng = random.Random(9 + zlib.crc32(name.encode()) % 1000)
    q, _ = random_state(rng, chain.n)
    pos, rot = forward_kinematics(chain, q)[-1]
    assert np.allclose(dyn.tip_position(chain, q), pos + rot @ np.array(chain.tip), rtol=0, atol=1e-13)


def test_chain_rejects_inconsistent_data():
    with pytest.raises(ValueError):
        dyn.Chain(offsets=[(0, 0, 0)], masses=[1.0, 1.0], coms=[(0, 0, 0)] * 2,
                  inertias=[kin.IDENTITY] * 2)
