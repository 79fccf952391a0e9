"""Rigid-body dynamics of a serial chain of revolute joints (paper eq. 7).

M(q) q'' + h(q, q') = Q, with h including gravity. Bias forces by the recursive Newton-Euler
algorithm (Luh-Walker-Paul, paper ref. 4), M by the composite-rigid-body algorithm (Walker-Orin
method 3, paper ref. 5). Every vector of link k is in frame k; joint k turns about Z_k.

Two implementations of the same equations: the generic one (`rnea`, `composite_mass_matrix`), written
in 3-vector and 3x3 algebra, and the fast path the FMU steps with (`mass_and_bias`, `factor_and_bias`):
one pass out and one pass back along the chain giving M and h together, scalar algebra inline, the
constant data of every link prepared once per Chain (`Chain.links`). A chain whose joint axes are all
parallel to the base Z (every C_k a rotation about Z, as in the paper's arm) takes the planar form of
the same recursions (`planar_mass_and_bias`, stepped with in its unrolled form, physics.unrolled); any
other the spatial one (`spatial_mass_and_bias`). Each Chain keeps the one it takes (`Chain.recursion`).
"""
import math

from .kinematics import IDENTITY, joint_rotation
from .linalg import (
    add,
    cholesky_factor,
    cholesky_factor3,
    cholesky_substitute,
    cholesky_substitute3,
    cross,
    dot,
    inverse_diagonal,
    madd,
    matvec,
    point_mass_inertia,
    rotate_inertia,
    scale,
    sub,
    tmatvec,
)
from .unrolled import MAX_LINKS, planar_mass_and_bias_for, planar_rate_and_terms_for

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
        self.links = tuple(link_constants(*data) for data in
                           zip(self.offsets, self.masses, self.coms, self.inertias, self.axes))
        self.planar = all(turns_about_z(c) for c in self.axes)
        # planar form: C_k = R_z(psi_k) as (cos, sin), L_{k-1} and c_k in the plane, m_k, Izz_k about O_k
        self.plane = tuple((c[0][0], c[1][0], off[0], off[1], m, com[0], com[1], link[18]) for c, off, m, com, link
                           in zip(self.axes, self.offsets, self.masses, self.coms, self.links))
        # (chain, q, qd, gravity) -> (M, h): the planar recursion (unrolled up to MAX_LINKS), else the spatial one
        self.recursion = ((planar_mass_and_bias_for(self.n) if self.n <= MAX_LINKS else planar_mass_and_bias)
                          if self.planar else spatial_mass_and_bias)
        # (chain, y, tau, gravity) -> (y', L, h): the unrolled planar rate where there is one, else by the recursion
        self.rate = planar_rate_and_terms_for(self.n) if self.planar and self.n <= MAX_LINKS else rate_by_recursion


def turns_about_z(c):
    """True when C_k is exactly a rotation about Z: the joint axis stays the parent's Z (a planar chain)."""
    return c[0][2] == c[1][2] == c[2][0] == c[2][1] == 0.0 and c[2][2] == 1.0


def link_constants(offset, mass, com, inertia, axis):
    """One link's data for the fast path, flat: C_k by rows, L_{k-1}, m, m c, J_O = I_C + m (|c|^2 E - c c^T)."""
    j = madd(inertia, point_mass_inertia(mass, com))
    return (axis[0] + axis[1] + axis[2] + tuple(offset) + (mass,) + scale(mass, com)
            + (j[0][0], j[1][1], j[2][2], j[0][1], j[0][2], j[1][2]))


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
    if rots is None:
        return mass_and_bias(chain, q, qd, gravity)[1]
    return rnea(chain, q, qd, [0.0] * chain.n, gravity, rots)


def mass_matrix(chain, q, rots=None):
    """M(q) by the composite-rigid-body algorithm (eq. 7, ref. 5)."""
    if rots is None:
        return mass_and_bias(chain, q, [0.0] * chain.n)[0]
    return composite_mass_matrix(chain, q, rots)


def composite_mass_matrix(chain, q, rots=None):
    """M(q) by the composite-rigid-body algorithm in 3x3 algebra, central inertias (eq. 7, ref. 5)."""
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


def spatial_mass_and_bias(chain, q, qd, gravity=ZERO):
    """(M(q), h(q, q')) of eq. 7 for any chain: RNEA out and back (ref. 4), CRBA composites on the way back (ref. 5)."""
    n, links = chain.n, chain.links
    cos, sin = math.cos, math.sin
    rots, wrenches = [None] * n, [None] * n
    wx = wy = wz = dx = dy = dz = 0.0  # angular velocity and acceleration of the parent, parent frame
    ax, ay, az = -gravity[0], -gravity[1], -gravity[2]  # acceleration of the parent's origin: -g
    for k in range(n):
        (c00, c01, c02, c10, c11, c12, c20, c21, c22, lx, ly, lz, m, hx, hy, hz,
         jxx, jyy, jzz, jxy, jxz, jyz) = links[k]
        cq, sq = cos(q[k]), sin(q[k])
        r00, r01 = c00 * cq + c01 * sq, c01 * cq - c00 * sq  # R_k = C_k R_z(q_k)
        r10, r11 = c10 * cq + c11 * sq, c11 * cq - c10 * sq
        r20, r21 = c20 * cq + c21 * sq, c21 * cq - c20 * sq
        rots[k] = (r00, r01, c02, r10, r11, c12, r20, r21, c22)
        # acceleration of O_k, parent frame: a + wd x L + w (w . L) - L |w|^2
        wl, ww = wx * lx + wy * ly + wz * lz, wx * wx + wy * wy + wz * wz
        ux = ax + dy * lz - dz * ly + wx * wl - lx * ww
        uy = ay + dz * lx - dx * lz + wy * wl - ly * ww
        uz = az + dx * ly - dy * lx + wz * wl - lz * ww
        # into frame k (R_k^T), then the joint's rate: w_k = w' + qd z, wd_k = wd' + w' x qd z
        ax, ay, az = r00 * ux + r10 * uy + r20 * uz, r01 * ux + r11 * uy + r21 * uz, c02 * ux + c12 * uy + c22 * uz
        px, py, pz = r00 * wx + r10 * wy + r20 * wz, r01 * wx + r11 * wy + r21 * wz, c02 * wx + c12 * wy + c22 * wz
        tx, ty, tz = r00 * dx + r10 * dy + r20 * dz, r01 * dx + r11 * dy + r21 * dz, c02 * dx + c12 * dy + c22 * dz
        rate = qd[k]
        wx, wy, wz = px, py, pz + rate
        dx, dy, dz = tx + py * rate, ty - px * rate, tz
        # the link's wrench about O_k: f = m a + wd x h + w (w . h) - h |w|^2, n = J wd + w x J w + h x a
        wh, ww = wx * hx + wy * hy + wz * hz, wx * wx + wy * wy + wz * wz
        jx, jy, jz = jxx * wx + jxy * wy + jxz * wz, jxy * wx + jyy * wy + jyz * wz, jxz * wx + jyz * wy + jzz * wz
        wrenches[k] = (m * ax + dy * hz - dz * hy + wx * wh - hx * ww,
                       m * ay + dz * hx - dx * hz + wy * wh - hy * ww,
                       m * az + dx * hy - dy * hx + wz * wh - hz * ww,
                       jxx * dx + jxy * dy + jxz * dz + wy * jz - wz * jy + hy * az - hz * ay,
                       jxy * dx + jyy * dy + jyz * dz + wz * jx - wx * jz + hz * ax - hx * az,
                       jxz * dx + jyz * dy + jzz * dz + wx * jy - wy * jx + hx * ay - hy * ax)
    h = [0.0] * n
    mm = [[0.0] * n for _ in range(n)]
    columns = []  # (j, f, n) of M's columns j > k: the wrench about O_{k+1}, frame k+1
    # the subtree beyond joint k+1, frame k+1: its wrench about O_{k+1} (sf, sn) and composite body (mass cm,
    # first moment b, inertia c about O_{k+1})
    sfx = sfy = sfz = snx = sny = snz = cm = bx = by = bz = cxx = cyy = czz = cxy = cxz = cyz = 0.0
    for k in reversed(range(n)):
        link = links[k]
        fx, fy, fz, nx, ny, nz = wrenches[k]
        mc, hx, hy, hz, jxx, jyy, jzz, jxy, jxz, jyz = link[12:]
        if k + 1 < n:
            r00, r01, r02, r10, r11, r12, r20, r21, r22 = rots[k + 1]
            lx, ly, lz = links[k + 1][9:12]
            # the subtree's wrench from frame k+1 into frame k, about O_k
            gx, gy, gz = r00 * sfx + r01 * sfy + r02 * sfz, r10 * sfx + r11 * sfy + r12 * sfz, r20 * sfx + r21 * sfy + r22 * sfz
            nx += r00 * snx + r01 * sny + r02 * snz + ly * gz - lz * gy
            ny += r10 * snx + r11 * sny + r12 * snz + lz * gx - lx * gz
            nz += r20 * snx + r21 * sny + r22 * snz + lx * gy - ly * gx
            fx, fy, fz = fx + gx, fy + gy, fz + gz
            # the composite body beyond joint k+1: rotated (H' = R H, J' = R J R^T), moved to O_k
            ex, ey, ez = r00 * bx + r01 * by + r02 * bz, r10 * bx + r11 * by + r12 * bz, r20 * bx + r21 * by + r22 * bz
            t00, t01, t02 = r00 * cxx + r01 * cxy + r02 * cxz, r00 * cxy + r01 * cyy + r02 * cyz, r00 * cxz + r01 * cyz + r02 * czz
            t10, t11, t12 = r10 * cxx + r11 * cxy + r12 * cxz, r10 * cxy + r11 * cyy + r12 * cyz, r10 * cxz + r11 * cyz + r12 * czz
            t20, t21, t22 = r20 * cxx + r21 * cxy + r22 * cxz, r20 * cxy + r21 * cyy + r22 * cyz, r20 * cxz + r21 * cyz + r22 * czz
            ll, le = lx * lx + ly * ly + lz * lz, 2.0 * (lx * ex + ly * ey + lz * ez)
            jxx += t00 * r00 + t01 * r01 + t02 * r02 + cm * (ll - lx * lx) + le - 2.0 * lx * ex
            jyy += t10 * r10 + t11 * r11 + t12 * r12 + cm * (ll - ly * ly) + le - 2.0 * ly * ey
            jzz += t20 * r20 + t21 * r21 + t22 * r22 + cm * (ll - lz * lz) + le - 2.0 * lz * ez
            jxy += t00 * r10 + t01 * r11 + t02 * r12 - cm * lx * ly - lx * ey - ex * ly
            jxz += t00 * r20 + t01 * r21 + t02 * r22 - cm * lx * lz - lx * ez - ex * lz
            jyz += t10 * r20 + t11 * r21 + t12 * r22 - cm * ly * lz - ly * ez - ey * lz
            hx, hy, hz = hx + ex + cm * lx, hy + ey + cm * ly, hz + ez + cm * lz
            mc += cm
            # the open columns into frame k: f' = R f, n' = R n + L x f', M[k][j] = n'_z
            row = mm[k]
            if k:
                moved = []
                for j, cfx, cfy, cfz, cnx, cny, cnz in columns:
                    gx, gy, gz = r00 * cfx + r01 * cfy + r02 * cfz, r10 * cfx + r11 * cfy + r12 * cfz, r20 * cfx + r21 * cfy + r22 * cfz
                    gz_n = r20 * cnx + r21 * cny + r22 * cnz + lx * gy - ly * gx
                    moved.append((j, gx, gy, gz, r00 * cnx + r01 * cny + r02 * cnz + ly * gz - lz * gy,
                                  r10 * cnx + r11 * cny + r12 * cnz + lz * gx - lx * gz, gz_n))
                    row[j] = mm[j][k] = gz_n
                columns = moved
            else:
                for j, cfx, cfy, cfz, cnx, cny, cnz in columns:
                    row[j] = mm[j][0] = (r20 * cnx + r21 * cny + r22 * cnz + lx * (r10 * cfx + r11 * cfy + r12 * cfz)
                                         - ly * (r00 * cfx + r01 * cfy + r02 * cfz))
        h[k] = nz
        mm[k][k] = jzz
        columns.append((k, -hy, hx, 0.0, jxz, jyz, jzz))  # z x H and J z: unit acceleration of joint k
        sfx, sfy, sfz, snx, sny, snz = fx, fy, fz, nx, ny, nz
        cm, bx, by, bz, cxx, cyy, czz, cxy, cxz, cyz = mc, hx, hy, hz, jxx, jyy, jzz, jxy, jxz, jyz
    return mm, h


def planar_mass_and_bias(chain, q, qd, gravity=ZERO):
    """(M(q), h(q, q')) of eq. 7 for joint axes all along the base Z: the recursions in the plane (xy data, Izz)."""
    n = chain.n
    cos, sin = math.cos, math.sin
    gx, gy = gravity[0], gravity[1]
    ca, sa = 1.0, 0.0  # rotation of the parent frame in the base
    ox = oy = 0.0  # acceleration of the joint origin O_k at q'' = 0
    omega = 0.0  # angular rate of the parent link
    steps, forward = [], []  # O_{k+1} - O_k in the base frame; per link its force and data
    k = 0
    for cp, sp, lx, ly, m, cx, cy, jo in chain.plane:
        if k:  # O_k - O_{k-1} in the base frame, turning at the parent's rate
            sx, sy = ca * lx - sa * ly, sa * lx + ca * ly
            steps.append((sx, sy))
            o2 = omega * omega
            ox, oy = ox - o2 * sx, oy - o2 * sy
        qk = q[k]
        cq, sq = cos(qk), sin(qk)
        ck, sk = cp * cq - sp * sq, sp * cq + cp * sq  # C_k R_z(q_k) with C_k = R_z(psi_k)
        ca, sa = ca * ck - sa * sk, sa * ck + ca * sk
        omega += qd[k]
        k += 1
        ex, ey = ca * cx - sa * cy, sa * cx + ca * cy  # C_k - O_k in the base frame
        o2 = omega * omega
        # the link's force m (a_C - g) with a_C = a_O - omega^2 (C_k - O_k)
        forward.append((ex, ey, m * (ox - gx - o2 * ex), m * (oy - gy - o2 * ey), m, jo))
    h = [0.0] * n
    mm = [[0.0] * n for _ in range(n)]
    fx = fy = torque = mc = bx = by = jc = 0.0  # the subtree beyond joint k+1, about O_{k+1}
    columns = []  # (j, Izz of subtree j about O_j, its first moment, O_j - O_{k+1}) for j > k
    k = n - 1
    while True:
        ex, ey, lfx, lfy, m, jo = forward[k]
        row = mm[k]
        if columns:  # the subtree's force, moment, first moment and Izz moved from O_{k+1} to O_k
            sx, sy = steps[k]
            torque += sx * fy - sy * fx
            jc += 2.0 * (sx * bx + sy * by) + mc * (sx * sx + sy * sy)
            bx, by = bx + mc * sx, by + mc * sy
            moved = []
            for j, cj, cbx, cby, dx, dy in columns:  # M_kj = Izz_j + (O_j - O_k) . first moment_j
                dx, dy = dx + sx, dy + sy
                row[j] = mm[j][k] = cj + dx * cbx + dy * cby
                moved.append((j, cj, cbx, cby, dx, dy))
            columns = moved
        torque += ex * lfy - ey * lfx
        fx, fy = fx + lfx, fy + lfy
        jc, bx, by, mc = jc + jo, bx + m * ex, by + m * ey, mc + m
        h[k] = torque
        row[k] = jc
        if not k:
            return mm, h
        columns.append((k, jc, bx, by, 0.0, 0.0))
        k -= 1


def mass_and_bias(chain, q, qd, gravity=ZERO):
    """(M(q), h(q, q')) of eq. 7 by the fast path: planar when every joint axis is the base Z, else spatial."""
    return chain.recursion(chain, q, qd, gravity)


def factor_and_bias(chain, q, qd, gravity=ZERO):
    """(L, h): the Cholesky factor of M(q) = L L^T and h(q, q'), all that eq. 7 needs of a state."""
    mm, h = chain.recursion(chain, q, qd, gravity)
    return (cholesky_factor3 if chain.n == 3 else cholesky_factor)(mm), h


def rate_and_terms(chain, y, tau, gravity=ZERO):
    """(y' = (q', q''), L, h) at the state y = (q, q') under the torques tau (eq. 7, M = L L^T): the state's rate
    and its terms, by the chain's fastest path (Chain.rate)."""
    return chain.rate(chain, y, tau, gravity)


def rate_by_recursion(chain, y, tau, gravity=ZERO):
    """rate_and_terms by factor_and_bias and factored_accelerations (the unrolled planar rate's bits)."""
    n = chain.n
    low, h = factor_and_bias(chain, y[:n], y[n:], gravity)
    return y[n:] + factored_accelerations(low, h, tau), low, h


def factored_accelerations(low, h, tau):
    """q'' = M^-1 (Q - h) from the Cholesky factor L of M (eq. 7)."""
    return (cholesky_substitute3 if len(h) == 3 else cholesky_substitute)(low, [t - b for t, b in zip(tau, h)])


def factored_kinetic_energy(low, qd):
    """T = 1/2 q'^T M q' = 1/2 |L^T q'|^2 from the Cholesky factor L of M."""
    n = len(qd)
    total = 0.0
    for j in range(n):
        s = 0.0
        for i in range(j, n):
            s += low[i][j] * qd[i]
        total += s * s
    return 0.5 * total


def forward_dynamics(chain, q, qd, tau, gravity=ZERO):
    """q'' = M(q)^-1 (Q - h(q, q')): the chain's accelerations under joint torques (eq. 7)."""
    low, h = factor_and_bias(chain, q, qd, gravity)
    return factored_accelerations(low, h, tau)


def compliance_of(low):
    """diag M^-1 from the Cholesky factor of M: dq_k''/dQ_k, how fast joint k answers its own force."""
    return inverse_diagonal(low)


def joint_compliance(chain, q):
    """diag M(q)^-1 (eq. 7)."""
    return compliance_of(cholesky_factor(mass_matrix(chain, q)))


def forward_dynamics_and_compliance(chain, q, qd, tau, gravity=ZERO):
    """(q'', diag M^-1): forward_dynamics and joint_compliance sharing one mass matrix and its factor."""
    low, h = factor_and_bias(chain, q, qd, gravity)
    return factored_accelerations(low, h, tau), compliance_of(low)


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
    cos, sin = math.cos, math.sin
    px = py = pz = 0.0
    a00, a01, a02, a10, a11, a12, a20, a21, a22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    for k, link in enumerate(chain.links):
        c00, c01, c02, c10, c11, c12, c20, c21, c22, lx, ly, lz = link[:12]
        px, py, pz = (px + a00 * lx + a01 * ly + a02 * lz, py + a10 * lx + a11 * ly + a12 * lz,
                      pz + a20 * lx + a21 * ly + a22 * lz)
        # rotation of frame k in the base: (A C_k) R_z(q_k)
        b00, b01, b02 = a00 * c00 + a01 * c10 + a02 * c20, a00 * c01 + a01 * c11 + a02 * c21, a00 * c02 + a01 * c12 + a02 * c22
        b10, b11, b12 = a10 * c00 + a11 * c10 + a12 * c20, a10 * c01 + a11 * c11 + a12 * c21, a10 * c02 + a11 * c12 + a12 * c22
        b20, b21, b22 = a20 * c00 + a21 * c10 + a22 * c20, a20 * c01 + a21 * c11 + a22 * c21, a20 * c02 + a21 * c12 + a22 * c22
        cq, sq = cos(q[k]), sin(q[k])
        a00, a01, a02 = b00 * cq + b01 * sq, b01 * cq - b00 * sq, b02
        a10, a11, a12 = b10 * cq + b11 * sq, b11 * cq - b10 * sq, b12
        a20, a21, a22 = b20 * cq + b21 * sq, b21 * cq - b20 * sq, b22
    tx, ty, tz = chain.tip
    return ((px + a00 * tx + a01 * ty + a02 * tz, py + a10 * tx + a11 * ty + a12 * tz, pz + a20 * tx + a21 * ty + a22 * tz),
            ((a00, a01, a02), (a10, a11, a12), (a20, a21, a22)))


def tip_position(chain, q):
    """Position of the end-effector point (chain.tip in the last frame) in the base frame."""
    return tip_pose(chain, q)[0]
