"""Rigid-body dynamics of a serial chain of revolute joints (paper eq. 7).

M(q) q'' + h(q, q') = Q, with h including gravity. Bias forces by the recursive Newton-Euler
algorithm (Luh-Walker-Paul, paper ref. 4), M by the composite-rigid-body algorithm (Walker-Orin
method 3, paper ref. 5). Every vector of link k is in frame k; joint k turns about Z_k.
"""
from .kinematics import IDENTITY, joint_rotation
from .linalg import (
    add,
    cholesky_factor,
    cholesky_solve,
    cholesky_substitute,
    cross,
    dot,
    madd,
    matvec,
    point_mass_inertia,
    rotate_inertia,
    scale,
    sub,
    tmatvec,
)

Z = (0.0, 0.0, 1.0)
ZERO = (0.0, 0.0, 0.0)


class Chain:
    """Constant data of an n-link chain.

    offsets[k]: L_{k}, origin of joint k+1 in frame k (offsets[0] is L_0, in the base frame);
    axes[k]: C_{k+1}, the constant rotation of joint k+1; masses, coms (frame k) and central
    inertia tensors (frame k, 3x3) per link; tip: the end-effector point in the last frame.
    """

    def __init__(self, offsets, masses, coms, inertias, axes=None, tip=ZERO):
        self.n = len(masses)
        self.offsets = [tuple(v) for v in offsets]
        self.masses = [float(m) for m in masses]
        self.coms = [tuple(c) for c in coms]
        self.inertias = [tuple(tuple(row) for row in i) for i in inertias]
        self.axes = [IDENTITY] * self.n if axes is None else [tuple(tuple(r) for r in c) for c in axes]
        self.tip = tuple(tip)
        if not (len(self.offsets) == len(self.coms) == len(self.inertias) == len(self.axes) == self.n):
            raise ValueError("chain data must have one entry per link")


def rotations(chain, q):
    """R_k(q_k) = C_k R_z(q_k) for every joint."""
    return [joint_rotation(q[k], chain.axes[k]) for k in range(chain.n)]


def rnea(chain, q, qd, qdd, gravity=ZERO, rots=None):
    """Joint torques tau = M(q) q'' + h(q, q') by recursive Newton-Euler (eq. 7, ref. 4)."""
    n = chain.n
    rots = rotations(chain, q) if rots is None else rots
    w, wd, a = ZERO, ZERO, scale(-1.0, gravity)  # base acceleration -g carries gravity
    forces, moments = [], []
    for k in range(n):
        r = rots[k]
        lp = chain.offsets[k]
        a = tmatvec(r, add(a, add(cross(wd, lp), cross(w, cross(w, lp)))))
        wp = tmatvec(r, w)
        w = (wp[0], wp[1], wp[2] + qd[k])
        wdp = tmatvec(r, wd)
        wd = add((wdp[0], wdp[1], wdp[2] + qdd[k]), cross(wp, (0.0, 0.0, qd[k])))
        c = chain.coms[k]
        ac = add(a, add(cross(wd, c), cross(w, cross(w, c))))
        inertia = chain.inertias[k]
        forces.append(scale(chain.masses[k], ac))
        moments.append(add(matvec(inertia, wd), cross(w, matvec(inertia, w))))
    tau = [0.0] * n
    f, m = ZERO, ZERO
    for k in reversed(range(n)):
        if k + 1 < n:
            r = rots[k + 1]
            fc = matvec(r, f)
            m = add(matvec(r, m), cross(chain.offsets[k + 1], fc))
            f = fc
        f = add(f, forces[k])
        m = add(m, add(moments[k], cross(chain.coms[k], forces[k])))
        tau[k] = m[2]
    return tau


def bias_forces(chain, q, qd, gravity=ZERO, rots=None):
    """h(q, q'): Coriolis, centrifugal and gravity torques, RNEA with q'' = 0 (eq. 7)."""
    return rnea(chain, q, qd, [0.0] * chain.n, gravity, rots)


def mass_matrix(chain, q, rots=None):
    """M(q) by the composite-rigid-body algorithm (eq. 7, ref. 5)."""
    n = chain.n
    rots = rotations(chain, q) if rots is None else rots
    mass = [0.0] * n
    com = [ZERO] * n
    inertia = [None] * n  # central inertia of the subtree of link k, frame k
    for k in reversed(range(n)):
        mk, ck, ik = chain.masses[k], chain.coms[k], chain.inertias[k]
        if k + 1 < n:
            r, lp = rots[k + 1], chain.offsets[k + 1]
            mc, cc = mass[k + 1], add(lp, matvec(r, com[k + 1]))
            ic = rotate_inertia(r, inertia[k + 1])
            total = mk + mc
            ctot = scale(1.0 / total, add(scale(mk, ck), scale(mc, cc))) if total > 0.0 else ZERO
            ik = madd(madd(ik, point_mass_inertia(mk, sub(ck, ctot))),
                      madd(ic, point_mass_inertia(mc, sub(cc, ctot))))
            mk, ck = total, ctot
        mass[k], com[k], inertia[k] = mk, ck, ik
    m = [[0.0] * n for _ in range(n)]
    for j in range(n):
        # wrench that gives the subtree of j a unit acceleration of joint j, about O_j
        f = scale(mass[j], cross(Z, com[j]))
        mo = add(matvec(inertia[j], Z), cross(com[j], f))
        m[j][j] = mo[2]
        for i in reversed(range(j)):
            r = rots[i + 1]
            f = matvec(r, f)
            mo = add(matvec(r, mo), cross(chain.offsets[i + 1], f))
            m[i][j] = m[j][i] = mo[2]
    return m


def forward_dynamics(chain, q, qd, tau, gravity=ZERO):
    """q'' = M(q)^-1 (Q - h(q, q')): the chain's accelerations under joint torques (eq. 7)."""
    rots = rotations(chain, q)
    h = bias_forces(chain, q, qd, gravity, rots)
    return cholesky_solve(mass_matrix(chain, q, rots), [tau[k] - h[k] for k in range(chain.n)])


def compliance_of(low):
    """diag M^-1 from the Cholesky factor of M: dq_k''/dQ_k, how fast joint k answers its own force."""
    n = len(low)
    return [cholesky_substitute(low, [1.0 if i == k else 0.0 for i in range(n)])[k] for k in range(n)]


def joint_compliance(chain, q):
    """diag M(q)^-1 (eq. 7)."""
    return compliance_of(cholesky_factor(mass_matrix(chain, q)))


def forward_dynamics_and_compliance(chain, q, qd, tau, gravity=ZERO):
    """(q'', diag M^-1): forward_dynamics and joint_compliance sharing one mass matrix and its factor."""
    rots = rotations(chain, q)
    h = bias_forces(chain, q, qd, gravity, rots)
    low = cholesky_factor(mass_matrix(chain, q, rots))
    return cholesky_substitute(low, [tau[k] - h[k] for k in range(chain.n)]), compliance_of(low)


def link_velocities(chain, q, qd):
    """Per link: (origin position and rotation in the base frame, omega and v of the origin in frame k)."""
    pos, rot = ZERO, IDENTITY
    w, v = ZERO, ZERO
    out = []
    for k in range(chain.n):
        lp = chain.offsets[k]
        pos = add(pos, matvec(rot, lp))
        r = joint_rotation(q[k], chain.axes[k])
        rot = tuple(tuple(sum(rot[i][m] * r[m][j] for m in range(3)) for j in range(3)) for i in range(3))
        v = tmatvec(r, add(v, cross(w, lp)))
        wp = tmatvec(r, w)
        w = (wp[0], wp[1], wp[2] + qd[k])
        out.append((pos, rot, w, v))
    return out


def kinetic_energy(chain, q, qd):
    """T = sum 1/2 m_k |v_Ck|^2 + 1/2 w_k . I_k w_k, from the link velocities."""
    total = 0.0
    for k, (_, _, w, v) in enumerate(link_velocities(chain, q, qd)):
        vc = add(v, cross(w, chain.coms[k]))
        total += 0.5 * chain.masses[k] * dot(vc, vc) + 0.5 * dot(w, matvec(chain.inertias[k], w))
    return total


def potential_energy(chain, q, gravity=ZERO):
    """V = -sum m_k g . r_Ck: the gravity potential of the links' centres of mass."""
    total = 0.0
    for k, (pos, rot, _, _) in enumerate(link_velocities(chain, q, [0.0] * chain.n)):
        total -= chain.masses[k] * dot(gravity, add(pos, matvec(rot, chain.coms[k])))
    return total


def with_payload(chain, mass, point):
    """The chain with a point mass rigidly fixed at `point` of the last link (mass and central inertia
    of the last link combined by the parallel-axis theorem)."""
    if mass <= 0.0:
        return chain
    m, c, i = chain.masses[-1], chain.coms[-1], chain.inertias[-1]
    total = m + mass
    com = scale(1.0 / total, add(scale(m, c), scale(mass, point)))
    inertia = madd(madd(i, point_mass_inertia(m, sub(c, com))), point_mass_inertia(mass, sub(point, com)))
    return Chain(chain.offsets, chain.masses[:-1] + [total], chain.coms[:-1] + [com],
                 chain.inertias[:-1] + [inertia], chain.axes, chain.tip)


def tip_pose(chain, q):
    """(position, rotation matrix) of the tool frame: the last link's frame, placed at chain.tip."""
    pos, rot, _, _ = link_velocities(chain, q, [0.0] * chain.n)[-1]
    return add(pos, matvec(rot, chain.tip)), rot


def tip_position(chain, q):
    """Position of the end-effector point (chain.tip in the last frame) in the base frame."""
    pos, rot, _, _ = link_velocities(chain, q, [0.0] * chain.n)[-1]
    return add(pos, matvec(rot, chain.tip))
