"""MuJoCo as an independent rigid-body engine for hydrocosim's serial chains.

`mjcf(chain, gravity)` writes a `dyn.Chain` as an MJCF model: one nested body per link, with
body pos = L_{k-1} (the origin of joint k in frame k-1), body quat = C_k as a unit quaternion
(w x y z), one hinge about the body's local Z at its origin, and an <inertial> with the link's
mass, centre of mass and central inertia tensor (fullinertia="Ixx Iyy Izz Ixy Ixz Iyz", frame k).
Thus MuJoCo's child-to-parent rotation is C_k R_z(q_k), the convention of physics.dynamics.

Nothing else may add to the dynamics: no geoms (no inertia from geoms, no contacts), no
damping, armature, friction loss, springs or limits, bounds on mass and inertia switched off,
no inertia balancing, zero density/viscosity/wind, and contact/constraint flags disabled.
`model_deviation` reads the compiled model back and says how far it is from the chain.

`MujocoChain` returns MuJoCo's M(q) (mj_fullM of the qM of a forward pass), its bias forces
qfrc_bias (Coriolis, centrifugal and gravity: M qacc + qfrc_bias = qfrc_applied) and its forward
dynamics qacc for qfrc_applied = tau, as numpy arrays. `random_chain` makes planar and spatial
test chains.
"""
import math

import mujoco
import numpy as np

from hydrocosim.physics import dynamics as dyn
from hydrocosim.physics import kinematics as kin

PLANAR, SPATIAL = "planar", "spatial"


def _num(x):
    """A float written so that it reads back to the same double."""
    return repr(float(x))


def _nums(values):
    return " ".join(_num(v) for v in values)


def quaternion(matrix):
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method), w >= 0."""
    r = np.asarray(matrix, dtype=float)
    t = np.trace(r)
    if t > max(r[0, 0], r[1, 1], r[2, 2]):
        s = 2.0 * math.sqrt(1.0 + t)
        q = np.array([0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s])
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(0.0, 1.0 + r[i, i] - r[j, j] - r[k, k]))
        q = np.empty(4)
        q[0] = (r[k, j] - r[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (r[j, i] + r[i, j]) / s
        q[1 + k] = (r[k, i] + r[i, k]) / s
    if q[0] < 0.0:
        q = -q
    return q / np.linalg.norm(q)


def mjcf(chain, gravity=(0.0, 0.0, 0.0)):
    """The chain as an MJCF model string (see the module docstring)."""
    lines = [
        '<mujoco model="hydrocosim_chain">',
        '  <compiler angle="radian" inertiafromgeom="false" balanceinertia="false" boundmass="0"'
        ' boundinertia="0" settotalmass="-1" autolimits="false"/>',
        f'  <option gravity="{_nums(gravity)}" density="0" viscosity="0" wind="0 0 0">',
        '    <flag gravity="enable" contact="disable" constraint="disable" equality="disable"'
        ' frictionloss="disable" limit="disable" spring="disable" damper="disable"'
        ' actuation="disable"/>',
        '  </option>',
        '  <worldbody>',
    ]
    indent = "    "
    for k in range(chain.n):
        i = chain.inertias[k]
        full = (i[0][0], i[1][1], i[2][2], i[0][1], i[0][2], i[1][2])
        lines += [
            f'{indent}<body name="link{k + 1}" pos="{_nums(chain.offsets[k])}"'
            f' quat="{_nums(quaternion(chain.axes[k]))}">',
            f'{indent}  <joint name="q{k + 1}" type="hinge" pos="0 0 0" axis="0 0 1" damping="0"'
            f' armature="0" frictionloss="0" stiffness="0" limited="false"/>',
            f'{indent}  <inertial pos="{_nums(chain.coms[k])}" mass="{_num(chain.masses[k])}"'
            f' fullinertia="{_nums(full)}"/>',
        ]
        indent += "  "
    for _ in range(chain.n):
        indent = indent[:-2]
        lines.append(f"{indent}</body>")
    lines += ["  </worldbody>", "</mujoco>"]
    return "\n".join(lines) + "\n"


def model_deviation(model, chain, gravity=(0.0, 0.0, 0.0)):
    """Largest absolute difference between the compiled model and the chain's data.

    Compares body pos, rotation (from body quat), mass, com, the central inertia rebuilt from
    MuJoCo's principal moments and axes, the gravity, and checks that no damping, armature,
    friction loss, stiffness, geom, constraint or passive term exists.
    """
    assert model.nbody == chain.n + 1 and model.njnt == chain.n and model.nv == chain.n
    assert model.ngeom == 0 and model.neq == 0 and model.nu == 0
    assert np.all(model.jnt_type == mujoco.mjtJoint.mjJNT_HINGE)
    assert np.all(model.body_parentid[1:] == np.arange(chain.n))
    for name in ("dof_damping", "dof_armature", "dof_frictionloss", "jnt_stiffness", "body_gravcomp"):
        assert not np.any(getattr(model, name)), name
    assert not np.any(model.jnt_limited)
    assert model.opt.density == 0.0 and model.opt.viscosity == 0.0 and not np.any(model.opt.wind)
    assert not model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_GRAVITY
    assert model.opt.enableflags == 0
    dev = float(np.max(np.abs(model.opt.gravity - np.asarray(gravity, dtype=float))))
    dev = max(dev, float(np.max(np.abs(model.jnt_axis - [0.0, 0.0, 1.0]))), float(np.max(np.abs(model.jnt_pos))))
    for k in range(chain.n):
        b = k + 1
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, model.body_quat[b])
        iaxes = np.empty(9)
        mujoco.mju_quat2Mat(iaxes, model.body_iquat[b])
        iaxes = iaxes.reshape(3, 3)
        inertia = iaxes @ np.diag(model.body_inertia[b]) @ iaxes.T
        dev = max(dev,
                  float(np.max(np.abs(model.body_pos[b] - chain.offsets[k]))),
                  float(np.max(np.abs(rot.reshape(3, 3) - np.asarray(chain.axes[k])))),
                  abs(float(model.body_mass[b]) - chain.masses[k]),
                  float(np.max(np.abs(model.body_ipos[b] - chain.coms[k]))),
                  float(np.max(np.abs(inertia - np.asarray(chain.inertias[k])))))
    return dev


class MujocoChain:
    """A compiled MuJoCo model of a chain, with its M(q), bias forces and forward dynamics."""

    def __init__(self, chain, gravity=(0.0, 0.0, 0.0)):
        self.chain = chain
        self.gravity = tuple(float(g) for g in gravity)
        self.xml = mjcf(chain, self.gravity)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        self.n = self.model.nv

    def _forward(self, q, qd, tau=None):
        d = self.data
        d.qpos[:] = q
        d.qvel[:] = qd
        d.qfrc_applied[:] = 0.0 if tau is None else tau
        d.ctrl[:] = 0.0
        d.xfrc_applied[:] = 0.0
        mujoco.mj_forward(self.model, d)
        assert not np.any(d.qfrc_passive) and not np.any(d.qfrc_constraint) and self.data.nefc == 0

    def mass_matrix(self, q):
        """M(q) as a dense n x n array (mj_fullM of the qM of the forward pass)."""
        self._forward(q, np.zeros(self.n))
        out = np.zeros((self.n, self.n))
        mujoco.mj_fullM(self.model, self.data, out)
        return out

    def bias(self, q, qd):
        """qfrc_bias: Coriolis, centrifugal and gravity forces h(q, qd)."""
        self._forward(q, qd)
        return self.data.qfrc_bias.copy()

    def forward_dynamics(self, q, qd, tau):
        """qacc for qfrc_applied = tau."""
        self._forward(q, qd, tau)
        return self.data.qacc.copy()

    def all(self, q, qd, tau):
        """(M, bias, qacc) from one forward pass."""
        self._forward(q, qd, tau)
        m = np.zeros((self.n, self.n))
        mujoco.mj_fullM(self.model, self.data, m)
        return m, self.data.qfrc_bias.copy(), self.data.qacc.copy()


# ---------------------------------------------------------------- comparisons

def relative_error(a, b, floor=0.0):
    """||a - b|| / max(||b||, floor) (0 when a and b are equal, also if both vanish)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    diff = np.linalg.norm(a - b)
    return 0.0 if diff == 0.0 else diff / max(np.linalg.norm(b), floor)


def bias_scale(chain, m, qd, gravity):
    """Size of the terms h(q, qd) is made of: ||M||_2 ||qd||^2 + ||g|| sum_k m_k r_k, with r_k
    the length of the path from the base to the centre of mass of link k."""
    reach, total = 0.0, 0.0
    for k in range(chain.n):
        reach += float(np.linalg.norm(chain.offsets[k]))
        total += chain.masses[k] * (reach + float(np.linalg.norm(chain.coms[k])))
    return float(np.linalg.norm(m, 2)) * float(np.dot(qd, qd)) + float(np.linalg.norm(gravity)) * total


def floors(chain, m, qd, tau, gravity, fraction=1e-3):
    """(floor of h, floor of qacc): fraction x the size of their terms, the denominators of the
    relative errors where h or qacc vanish (a resting chain without gravity, a single link)."""
    s = bias_scale(chain, m, qd, gravity)
    return fraction * s, fraction * float(np.linalg.norm(np.linalg.inv(m), 2)) * (float(np.linalg.norm(tau)) + s)


# ---------------------------------------------------------------- random chains

def random_rotation(rng):
    """A uniformly distributed rotation matrix."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    r = np.empty(9)
    mujoco.mju_quat2Mat(r, q)
    return r.reshape(3, 3)


def random_inertia(rng, mass):
    """Central inertia R diag(a, b, c) R^T of a body whose principal moments satisfy the
    triangle inequality: a = y + z, b = x + z, c = x + y from second moments x, y, z > 0."""
    x, y, z = mass * rng.uniform(0.002, 0.05, size=3)
    r = random_rotation(rng)
    i = r @ np.diag([y + z, x + z, x + y]) @ r.T
    i = 0.5 * (i + i.T)
    return tuple(tuple(float(v) for v in row) for row in i)


def random_chain(rng, n, kind):
    """(chain, rpy): a random n-link chain and the roll-pitch-yaw angles of its C_k.

    planar: every C_k = identity, offsets and centres of mass in the xy plane;
    spatial: random rpy for every joint (axes not parallel), offsets and coms in 3D.
    Masses in [0.5, 5] kg, offsets up to ~1 m, full inertia tensors.
    """
    if kind not in (PLANAR, SPATIAL):
        raise ValueError(kind)

    def vec(scale):
        v = rng.uniform(-scale, scale, size=3)
        if kind == PLANAR:
            v[2] = 0.0
        return tuple(float(x) for x in v)

    if kind == PLANAR:
        rpy = [(0.0, 0.0, 0.0)] * n
    else:
        rpy = [(float(rng.uniform(-math.pi, math.pi)), float(rng.uniform(-1.4, 1.4)),
                float(rng.uniform(-math.pi, math.pi))) for _ in range(n)]
    masses = [float(rng.uniform(0.5, 5.0)) for _ in range(n)]
    chain = dyn.Chain(offsets=[vec(0.8) for _ in range(n)],
                      masses=masses,
                      coms=[vec(0.4) for _ in range(n)],
                      inertias=[random_inertia(rng, m) for m in masses],
                      axes=[kin.rpy_matrix(a) for a in rpy])
    return chain, rpy


def random_state(rng, n, rate=2.0, torque=20.0):
    """(q, qd, tau): angles in (-pi, pi), rates in (-rate, rate), torques in (-torque, torque)."""
    return (rng.uniform(-math.pi, math.pi, size=n), rng.uniform(-rate, rate, size=n),
            rng.uniform(-torque, torque, size=n))


def mechanism_parameters(chain, rpy, gravity, q0, qd0):
    """The Mechanism FMU's parameters for this chain and initial state (all floats)."""
    par = {}
    for k in range(chain.n):
        i = chain.inertias[k]
        for j in range(3):
            par[f"L[{k + 1},{j + 1}]"] = float(chain.offsets[k][j])
            par[f"rpy[{k + 1},{j + 1}]"] = float(rpy[k][j])
            par[f"c[{k + 1},{j + 1}]"] = float(chain.coms[k][j])
        par[f"m[{k + 1}]"] = float(chain.masses[k])
        par[f"Ixx[{k + 1}]"], par[f"Iyy[{k + 1}]"], par[f"Izz[{k + 1}]"] = (float(i[0][0]), float(i[1][1]),
                                                                          float(i[2][2]))
        par[f"Ixy[{k + 1}]"], par[f"Ixz[{k + 1}]"], par[f"Iyz[{k + 1}]"] = (float(i[0][1]), float(i[0][2]),
                                                                          float(i[1][2]))
        par[f"q0[{k + 1}]"] = float(q0[k])
        par[f"qd0[{k + 1}]"] = float(qd0[k])
    for j in range(3):
        par[f"g[{j + 1}]"] = float(gravity[j])
    return par
