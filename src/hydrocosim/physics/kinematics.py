"""Joint frames and the cylinder's transfer functions (paper eqs. 1, 2, 3, 6; the signs of docs/model.md).

Convention: q_k is a right-handed rotation of link k about Z_k. R_k(q) = C_k R_z(q) maps
frame-k coordinates into frame k-1; T_k(q) = R_k(q)^T (paper's T_k) maps k-1 into k.
"""
import math

from .linalg import cross, dot, matmul, matvec, norm, sub, transpose

IDENTITY = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


# hinges closer than this (m) are taken as coinciding: no force direction (and |r|^3 would underflow)
MIN_HINGE_DISTANCE = 1e-9

def rot_z(q):
    """R_z(q): rotation by q about Z."""
    c, s = math.cos(q), math.sin(q)
    return ((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0))


def rpy_matrix(rpy):
    """Constant joint-axis rotation C_k from roll-pitch-yaw angles (URDF: R_z(y) R_y(p) R_x(r))."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return (
        (cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
        (sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
        (-sp, cp * sr, cp * cr),
    )


def matrix_rpy(r):
    """Roll-pitch-yaw angles of a rotation matrix, the inverse of rpy_matrix (pitch in [-pi/2, pi/2])."""
    pitch = math.asin(max(-1.0, min(1.0, -r[2][0])))
    return math.atan2(r[2][1], r[2][2]), pitch, math.atan2(r[1][0], r[0][0])


def joint_rotation(q, c=IDENTITY):
    """R_k(q) = C_k R_z(q): frame k to frame k-1 (the transpose of the paper's T_k)."""
    return matmul(c, rot_z(q))


def joint_transform(q, c=IDENTITY):
    """T_k(q) = R_z(q)^T C_k^T: maps coordinates from frame k-1 into frame k (docs/model.md)."""
    return transpose(joint_rotation(q, c))


def joint_transform_derivative(q, c=IDENTITY):
    """T'_k(q) = dT_k/dq = R_z'(q)^T C_k^T."""
    cq, sq = math.cos(q), math.sin(q)
    dz = ((-sq, -cq, 0.0), (cq, -sq, 0.0), (0.0, 0.0, 0.0))
    return transpose(matmul(c, dz))


def hinge_vector(q, a, L, b, c=IDENTITY):
    """r_k(q) = b_k - T_k(q) (a_{k-1} - L_{k-1}): cylinder hinge to rod hinge, in frame k (eq. 1)."""
    return sub(b, matvec(joint_transform(q, c), sub(a, L)))


def rod_displacement(q, a, L, b, d, c=IDENTITY):
    """s_k(q) = |r_k(q)| - d_k, positive for extension (eq. 6)."""
    return norm(hinge_vector(q, a, L, b, c)) - d


def transfer_function(q, a, L, b, c=IDENTITY):
    """s'_k(q) = -r_k . [T'_k(q)(a_{k-1} - L_{k-1})] / |r_k| (eq. 6 with the sign of docs/model.md)."""
    w = sub(a, L)
    r = sub(b, matvec(joint_transform(q, c), w))
    length = norm(r)
    if not length > MIN_HINGE_DISTANCE:
        raise ValueError(f"cylinder hinges coincide: |r_k| < {MIN_HINGE_DISTANCE:g} m")
    return -dot(r, matvec(joint_transform_derivative(q, c), w)) / length


def joint_transform_second_derivative(q, c=IDENTITY):
    """T''_k(q) = R_z''(q)^T C_k^T."""
    cq, sq = math.cos(q), math.sin(q)
    ddz = ((-cq, sq, 0.0), (-sq, -cq, 0.0), (0.0, 0.0, 0.0))
    return transpose(matmul(c, ddz))


def transfer_function_derivative(q, a, L, b, c=IDENTITY):
    """s''_k(q) = d s'_k / dq = (r'.r' + r.r'') / |r| - (r.r')^2 / |r|^3 with r' = -T' w, r'' = -T'' w."""
    w = sub(a, L)
    r = sub(b, matvec(joint_transform(q, c), w))
    r1 = matvec(joint_transform_derivative(q, c), w)
    r2 = matvec(joint_transform_second_derivative(q, c), w)
    length = norm(r)
    if not length > MIN_HINGE_DISTANCE:
        raise ValueError(f"cylinder hinges coincide: |r_k| < {MIN_HINGE_DISTANCE:g} m")
    rr1 = -dot(r, r1)
    return (dot(r1, r1) - dot(r, r2)) / length - rr1 * rr1 / length ** 3


def cylinder_kinematics(q, a, L, b, d, c=IDENTITY):
    """(s_k, s'_k) together, sharing one evaluation of r_k (eq. 6): rod_displacement and transfer_function
    written out in scalars, each product and sum in their order (the same bits, no matrices built)."""
    a0, a1, a2 = a
    l0, l1, l2 = L
    b0, b1, b2 = b
    (c00, c01, c02), (c10, c11, c12), (c20, c21, c22) = c
    w0, w1, w2 = a0 - l0, a1 - l1, a2 - l2
    cq, sq = math.cos(q), math.sin(q)
    ms, mc = -sq, -cq
    # row j of M = C R_z(q) and of D = C R_z'(q); T w = M^T w and T' w = D^T w (joint_transform, its derivative)
    m00, m01, m02 = c00 * cq + c01 * sq + c02 * 0.0, c00 * ms + c01 * cq + c02 * 0.0, c00 * 0.0 + c01 * 0.0 + c02 * 1.0
    m10, m11, m12 = c10 * cq + c11 * sq + c12 * 0.0, c10 * ms + c11 * cq + c12 * 0.0, c10 * 0.0 + c11 * 0.0 + c12 * 1.0
    m20, m21, m22 = c20 * cq + c21 * sq + c22 * 0.0, c20 * ms + c21 * cq + c22 * 0.0, c20 * 0.0 + c21 * 0.0 + c22 * 1.0
    d00, d01, d02 = c00 * ms + c01 * cq + c02 * 0.0, c00 * mc + c01 * ms + c02 * 0.0, c00 * 0.0 + c01 * 0.0 + c02 * 0.0
    d10, d11, d12 = c10 * ms + c11 * cq + c12 * 0.0, c10 * mc + c11 * ms + c12 * 0.0, c10 * 0.0 + c11 * 0.0 + c12 * 0.0
    d20, d21, d22 = c20 * ms + c21 * cq + c22 * 0.0, c20 * mc + c21 * ms + c22 * 0.0, c20 * 0.0 + c21 * 0.0 + c22 * 0.0
    r0 = b0 - (m00 * w0 + m10 * w1 + m20 * w2)
    r1 = b1 - (m01 * w0 + m11 * w1 + m21 * w2)
    r2 = b2 - (m02 * w0 + m12 * w1 + m22 * w2)
    length = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
    if not length > MIN_HINGE_DISTANCE:
        raise ValueError(f"cylinder hinges coincide: |r_k| < {MIN_HINGE_DISTANCE:g} m")
    t0, t1, t2 = d00 * w0 + d10 * w1 + d20 * w2, d01 * w0 + d11 * w1 + d21 * w2, d02 * w0 + d12 * w1 + d22 * w2
    return length - d, -(r0 * t0 + r1 * t1 + r2 * t2) / length


def rod_force(p1, p2, f1, f2):
    """N_k = p1 F1 - p2 F2: rod force, positive when it pushes link k away from link k-1 (eq. 3)."""
    return p1 * f1 - p2 * f2


def generalized_force(n, s_prime):
    """Q_k = N_k s'_k: the driving torque on q_k, by virtual work (eq. 2 as restated in docs/model.md)."""
    return n * s_prime


def generalized_force_moment(q, n, a, L, b, c=IDENTITY):
    """Q_k = N_k [T_k(a - L) x b_k] . k / |r_k|: the paper's eq. 2, the moment of the rod force."""
    w = matvec(joint_transform(q, c), sub(a, L))
    r = sub(b, w)
    return n * cross(w, b)[2] / norm(r)



def cylinder_kinematics_second(q, a, L, b, d, c=IDENTITY):
    """(s_k, s'_k, s''_k) of eq. 6 at once: T_k(q) w = R_z(q)^T (C_k^T w) and its q-derivatives in closed form."""
    return stroke_kinematics(q, joint_frame_arm(a, L, c), b, d)


def joint_frame_arm(a, L, c=IDENTITY):
    """C_k^T (a_k - L_k): the hinge arm in joint k's frame before its rotation by q_k (eq. 6)."""
    w = sub(a, L)
    return tuple(c[0][i] * w[0] + c[1][i] * w[1] + c[2][i] * w[2] for i in range(3))


def stroke_kinematics(q, arm, b, d):
    """(s_k, s'_k, s''_k) of eq. 6 from arm = joint_frame_arm(a_k, L_k, C_k), in closed form."""
    v0, v1, v2 = arm
    cq, sq = math.cos(q), math.sin(q)
    rx, ry, rz = b[0] - (cq * v0 + sq * v1), b[1] - (cq * v1 - sq * v0), b[2] - v2  # r
    t0, t1 = cq * v1 - sq * v0, -(cq * v0 + sq * v1)  # T' w = -dr/dq (in the plane)
    u0, u1 = -(cq * v0 + sq * v1), sq * v0 - cq * v1  # T'' w = -d2r/dq2 (in the plane)
    length = math.sqrt(rx * rx + ry * ry + rz * rz)
    if not length > MIN_HINGE_DISTANCE:
        raise ValueError(f"cylinder hinges coincide: |r_k| < {MIN_HINGE_DISTANCE:g} m")
    z = rz * 0.0  # the z term of r . T'w and r . T''w, kept: it sets the sign of a zero sum
    rr1 = -(rx * t0 + ry * t1 + z)
    return (length - d, rr1 / length,
            (t0 * t0 + t1 * t1 - (rx * u0 + ry * u1 + z)) / length - rr1 * rr1 / (length * length * length))
