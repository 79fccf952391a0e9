"""Cylinder kinematics (paper eqs. 1, 2, 6 with the signs of docs/model.md).

Every check compares the code with an independent quantity: a central finite difference of
the rod displacement, a closed form of the planar geometry, or the virtual-work identity.
"""
import math
import random

import numpy as np
import pytest

from hydrocosim.physics import hydraulics as hy
from hydrocosim.physics import kinematics as kin

# the paper's three cylinders: (a_{k-1}, L_{k-1}, b_k, d_k)
G1 = ((0.25, 0.0, 0.0), (0.0, 0.0, 0.0), (0.25, 0.0, 0.0), 0.395)
G2 = ((0.55, 0.0, 0.0), (0.8, 0.0, 0.0), (0.25, 0.0, 0.0), 0.395)
G3 = G2
PAPER = {"G1": G1, "G2": G2, "G3": G3}
Q0 = {"G1": 1.396, "G2": -0.524, "G3": -1.222}
F1, F2, V1, V2 = 3.14e-4, 2.34e-4, 8.06e-5, 7.28e-5

FD_STEP = 1e-6
FD_REL = 1e-8


def fd_s_prime(q, a, L, b, d, c=kin.IDENTITY, h=FD_STEP):
    return (kin.rod_displacement(q + h, a, L, b, d, c)
            - kin.rod_displacement(q - h, a, L, b, d, c)) / (2.0 * h)


def lever(a, L):
    """|a - L|: the scale of s' (|s'| <= |a - L|), used for relative tolerances."""
    return math.dist(a, L)


def random_unit_rpy(rng):
    return (rng.uniform(-math.pi, math.pi), rng.uniform(-math.pi / 2, math.pi / 2),
            rng.uniform(-math.pi, math.pi))


def random_vec(rng, scale=1.0):
    return tuple(rng.uniform(-scale, scale) for _ in range(3))


def random_geometries(seed, count):
    """Random spatial cylinder geometries whose hinges stay well apart over all q."""
    rng = random.Random(seed)
    out = []
    while len(out) < count:
        a, L, b = random_vec(rng), random_vec(rng), random_vec(rng)
        c = kin.rpy_matrix(random_unit_rpy(rng))
        d = rng.uniform(0.2, 1.0)
        qs = [rng.uniform(-math.pi, math.pi) for _ in range(8)]
        if min(np.linalg.norm(kin.hinge_vector(q, a, L, b, c)) for q in np.linspace(-4, 4, 81)) < 0.05:
            continue
        out.append((a, L, b, d, c, qs))
    return out


def paper_q_range(name):
    # G1: |r| = 0.5 sin(q/2) vanishes at q = 0; G2/G3: |r| = 0.5 cos(q/2) vanishes at q = +-pi
    return np.linspace(0.1, 3.0, 30) if name == "G1" else np.linspace(-3.0, 3.0, 31)


# ---------------------------------------------------------------- s' against finite differences

@pytest.mark.parametrize("name", ["G1", "G2", "G3"])
def test_transfer_function_matches_finite_difference_paper(name):
    a, L, b, d = PAPER[name]
    for q in paper_q_range(name):
        sp = kin.transfer_function(q, a, L, b)
        s, sp2 = kin.cylinder_kinematics(q, a, L, b, d)
        fd = fd_s_prime(q, a, L, b, d)
        assert abs(sp - fd) <= FD_REL * lever(a, L), (q, sp, fd)
        assert sp2 == pytest.approx(sp, rel=1e-15, abs=1e-16)
        assert s == pytest.approx(kin.rod_displacement(q, a, L, b, d), rel=1e-15, abs=1e-16)


def test_transfer_function_matches_finite_difference_random_spatial():
    worst = 0.0
    for a, L, b, d, c, qs in random_geometries(seed=12345, count=40):
        for q in qs:
            sp = kin.transfer_function(q, a, L, b, c)
            s, sp2 = kin.cylinder_kinematics(q, a, L, b, d, c)
            fd = fd_s_prime(q, a, L, b, d, c)
            err = abs(sp - fd) / lever(a, L)
            worst = max(worst, err)
            assert err <= FD_REL, (a, L, b, c, q, sp, fd)
            assert sp2 == pytest.approx(sp, rel=1e-14, abs=1e-16)
            assert s == pytest.approx(kin.rod_displacement(q, a, L, b, d, c), rel=1e-14, abs=1e-16)
    assert worst > 0.0  # the comparison was made


def test_cylinder_kinematics_is_the_matrix_form_bit_for_bit():
    """The scalar (s, s') that the joint models step with is rod_displacement and transfer_function (the matrices
    of eq. 6) to the last bit, the sign of a zero included, on random axes, signed zeros and flipped frames."""
    rng = random.Random(2026)
    flipped = ((1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, -1.0))
    compared = 0
    for i in range(3000):
        def vec():
            return tuple(rng.choice([0.0, -0.0, 1.0, rng.uniform(-1.0, 1.0)]) for _ in range(3))
        a, L, b = vec(), vec(), vec()
        c = (kin.IDENTITY, flipped, kin.rpy_matrix(random_unit_rpy(rng)))[i % 3]
        q, d = rng.choice([0.0, -0.0, math.pi, rng.uniform(-7.0, 7.0)]), rng.uniform(0.0, 1.0)
        try:
            s, sp = kin.cylinder_kinematics(q, a, L, b, d, c)
        except ValueError:
            with pytest.raises(ValueError, match="hinges coincide"):
                kin.transfer_function(q, a, L, b, c)
            continue
        expected = (kin.rod_displacement(q, a, L, b, d, c), kin.transfer_function(q, a, L, b, c))
        assert [x.hex() for x in (s, sp)] == [x.hex() for x in expected], (a, L, b, c, q)
        compared += 1
    assert compared > 2500


def test_transfer_function_is_derivative_not_its_negative():
    """Guard against the sign of the printed eq. 6: s' and the FD slope share their sign."""
    for a, L, b, d, c, qs in random_geometries(seed=7, count=20):
        for q in qs:
            fd = fd_s_prime(q, a, L, b, d, c)
            if abs(fd) > 1e-3 * lever(a, L):
                assert math.copysign(1.0, kin.transfer_function(q, a, L, b, c)) == math.copysign(1.0, fd)


# ---------------------------------------------------------------- closed forms of the planar example

def test_g1_closed_form():
    a, L, b, d = G1
    for q in paper_q_range("G1"):
        s, sp = kin.cylinder_kinematics(q, a, L, b, d)
        assert s == pytest.approx(0.5 * math.sin(q / 2) - d, rel=0, abs=1e-12)
        assert sp == pytest.approx(0.25 * math.cos(q / 2), rel=0, abs=1e-12)


@pytest.mark.parametrize("name", ["G2", "G3"])
def test_g2_g3_closed_form(name):
    a, L, b, d = PAPER[name]
    for q in paper_q_range(name):
        s, sp = kin.cylinder_kinematics(q, a, L, b, d)
        assert s == pytest.approx(0.5 * math.cos(q / 2) - d, rel=0, abs=1e-12)
        assert sp == pytest.approx(-0.25 * math.sin(q / 2), rel=0, abs=1e-12)


def test_sign_at_paper_initial_state():
    """G1 at q = 1.396: extension increases q1 (s' > 0); G2 at q = -0.524 and G3 at -1.222:
    |r| = 0.5 cos(q/2) so s' = -0.25 sin(q/2) > 0 for q < 0."""
    a, L, b, _ = G1
    sp1 = kin.transfer_function(Q0["G1"], a, L, b)
    assert sp1 > 0.0
    assert sp1 == pytest.approx(0.25 * math.cos(Q0["G1"] / 2), rel=1e-12)
    for name in ("G2", "G3"):
        a, L, b, _ = PAPER[name]
        sp = kin.transfer_function(Q0[name], a, L, b)
        assert sp > 0.0
        assert sp == pytest.approx(-0.25 * math.sin(Q0[name] / 2), rel=1e-12)


def test_initial_state_chamber_volumes_positive():
    for name in ("G1", "G2", "G3"):
        a, L, b, d = PAPER[name]
        s = kin.rod_displacement(Q0[name], a, L, b, d)
        vol1, vol2 = hy.chamber_volumes(s, V1, V2, F1, F2)
        assert vol1 == pytest.approx(V1 + F1 * s, rel=1e-15)
        assert vol2 == pytest.approx(V2 - F2 * s, rel=1e-15)
        assert vol1 > 0.0 and vol2 > 0.0, (name, s, vol1, vol2)
        # independent: the stroke lies within the limits -V1/F1 < s < V2/F2
        assert -V1 / F1 < s < V2 / F2


# ---------------------------------------------------------------- generalized force

def test_generalized_force_equals_moment_form_planar():
    rng = random.Random(99)
    cases = [(G1, paper_q_range("G1")), (G2, paper_q_range("G2"))]
    for _ in range(30):  # random planar geometries (no Z components, C = I)
        a = (rng.uniform(-1, 1), rng.uniform(-1, 1), 0.0)
        L = (rng.uniform(-1, 1), rng.uniform(-1, 1), 0.0)
        b = (rng.uniform(-1, 1), rng.uniform(-1, 1), 0.0)
        if abs(math.hypot(*b[:2]) - math.dist(a, L)) < 0.05:
            continue  # hinges could coincide for some q
        cases.append(((a, L, b, 0.3), [rng.uniform(-math.pi, math.pi) for _ in range(10)]))
    for (a, L, b, _), qs in cases:
        for q in qs:
            n = rng.uniform(-5e5, 5e5)
            q_vw = kin.generalized_force(n, kin.transfer_function(q, a, L, b))
            q_mom = kin.generalized_force_moment(q, n, a, L, b)
            assert q_vw == pytest.approx(q_mom, rel=1e-12, abs=1e-12 * abs(n) * lever(a, L))


def test_rod_force():
    rng = random.Random(3)
    for _ in range(20):
        p1, p2 = rng.uniform(0, 2e7), rng.uniform(0, 2e7)
        assert kin.rod_force(p1, p2, F1, F2) == pytest.approx(p1 * F1 - p2 * F2, rel=1e-15, abs=1e-9)
    assert kin.rod_force(1e6, 0.0, F1, F2) > 0.0  # piston chamber pushes the rod out
    assert kin.rod_force(0.0, 1e6, F1, F2) < 0.0


def test_virtual_work_random_spatial():
    """N ds/dt (power of the rod force along the rod) equals Q qd along q(t) = q0 + qd t."""
    rng = random.Random(2024)
    for a, L, b, d, c, qs in random_geometries(seed=555, count=20):
        q0 = qs[0]
        qd = rng.uniform(-3.0, 3.0)
        n = kin.rod_force(rng.uniform(1e5, 1e7), rng.uniform(1e5, 1e7), F1, F2)
        dt = 1e-6
        s_dot = (kin.rod_displacement(q0 + qd * dt, a, L, b, d, c)
                 - kin.rod_displacement(q0 - qd * dt, a, L, b, d, c)) / (2 * dt)
        power_rod = n * s_dot
        power_joint = kin.generalized_force(n, kin.transfer_function(q0, a, L, b, c)) * qd
        assert abs(power_rod - power_joint) <= 1e-8 * abs(n * qd) * lever(a, L)


# ---------------------------------------------------------------- joint transforms

def test_rpy_matrix_is_rotation_and_urdf_order():
    rng = random.Random(11)
    for _ in range(20):
        r, p, y = random_unit_rpy(rng)
        c = np.array(kin.rpy_matrix((r, p, y)))
        rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
        ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
        rz = np.array(kin.rot_z(y))
        assert np.allclose(c, rz @ ry @ rx, rtol=0, atol=1e-14)


def test_joint_transform_orthonormal_and_transpose():
    rng = random.Random(21)
    for _ in range(40):
        c = kin.rpy_matrix(random_unit_rpy(rng))
        q = rng.uniform(-2 * math.pi, 2 * math.pi)
        t = np.array(kin.joint_transform(q, c))
        r = np.array(kin.joint_rotation(q, c))
        assert np.allclose(t @ t.T, np.eye(3), rtol=0, atol=1e-14)
        assert np.linalg.det(t) == pytest.approx(1.0, abs=1e-14)
        assert np.array_equal(t, r.T)
        # independent: R = C R_z(q) with R_z built here
        rz = np.array([[math.cos(q), -math.sin(q), 0], [math.sin(q), math.cos(q), 0], [0, 0, 1]])
        assert np.allclose(r, np.array(c) @ rz, rtol=0, atol=1e-14)
        # T maps the joint axis Z_k of frame k, seen from k-1 as C e_z, to e_z
        assert np.allclose(t @ (np.array(c) @ [0, 0, 1]), [0, 0, 1], rtol=0, atol=1e-14)


def test_joint_transform_derivative_finite_difference():
    rng = random.Random(31)
    h = 1e-6
    for _ in range(40):
        c = kin.rpy_matrix(random_unit_rpy(rng))
        q = rng.uniform(-2 * math.pi, 2 * math.pi)
        fd = (np.array(kin.joint_transform(q + h, c)) - np.array(kin.joint_transform(q - h, c))) / (2 * h)
        assert np.allclose(np.array(kin.joint_transform_derivative(q, c)), fd, rtol=0, atol=1e-9)


def test_hinge_coincidence_raises():
    # b = T(q)(a - L) at q = 0 for G1: the hinges coincide
    a, L, b, d = G1
    with pytest.raises(ValueError):
        kin.transfer_function(0.0, a, L, b)
    with pytest.raises(ValueError):
        kin.cylinder_kinematics(0.0, a, L, b, d)
