"""Mechanism: n rigid links in a serial chain of revolute joints (defaults: the paper's link data), and the
chain its parameters describe.

Standard library only: bundled into every FMU; the FMU and the monolithic reference build the chain here.
"""
from ..physics import dynamics as dyn
from ..physics.kinematics import rpy_matrix
from .ports import FLOW_SIDE, ROTATIONAL, port
from .variables import NONNEGATIVE, PAPER_Q0, POSITIVE, Var, vector

PAPER_LINK = {"L": (0.8, 0.0, 0.0), "m": 6.0, "c": (0.4, 0.0, 0.0), "I": 0.32}


def variables(n):
    """Mechanism with n links (defaults: the paper's link data, L_0 = 0)."""
    par = "parameter"
    out = []
    for k in range(1, n + 1):
        lk = (0.0, 0.0, 0.0) if k == 1 else PAPER_LINK["L"]
        out += [Var(f"L[{k},{j + 1}]", par, "m", f"L_{k - 1}: origin of joint {k} in frame {k - 1}, {'xyz'[j]}", lk[j])
                for j in range(3)]
        out += [Var(f"rpy[{k},{j + 1}]", par, "rad", f"joint {k} axis rotation C_{k} (roll-pitch-yaw), {'rpy'[j]}", 0.0)
                for j in range(3)]
        out.append(Var(f"m[{k}]", par, "kg", f"mass of link {k}", PAPER_LINK["m"], check=NONNEGATIVE))
        out += [Var(f"c[{k},{j + 1}]", par, "m", f"centre of mass of link {k} in frame {k}, {'xyz'[j]}",
                    PAPER_LINK["c"][j]) for j in range(3)]
        for name in ("xx", "yy", "zz"):
            out.append(Var(f"I{name}[{k}]", par, "kg.m2", f"central inertia I{name} of link {k}, frame {k}",
                           PAPER_LINK["I"], check=NONNEGATIVE))
        for name in ("xy", "xz", "yz"):
            out.append(Var(f"I{name}[{k}]", par, "kg.m2", f"central product of inertia I{name} of link {k}", 0.0))
        q0 = PAPER_Q0[k - 1] if n == 3 else 0.0
        out.append(Var(f"q0[{k}]", par, "rad", f"initial angle of joint {k}", q0))
        out.append(Var(f"qd0[{k}]", par, "rad/s", f"initial rate of joint {k}", 0.0))
    out += vector("g", (0.0, 0.0, -9.81), par, "m/s2", "gravity in the base frame (the example's plane is horizontal)")
    out += vector("tip", PAPER_LINK["L"], par, "m", f"end-effector point in frame {n}")
    out.append(Var("m_payload", par, "kg", "payload: a point mass at the end-effector point (0: none)", 0.0,
                   check=NONNEGATIVE))
    out.append(Var("tolerance", par, "1", "relative error tolerance of the state integration", 1e-10, check=POSITIVE))
    out += [Var(f"Q[{k}]", "input", "N.m", f"generalized force on joint {k}") for k in range(1, n + 1)]
    out += [Var(f"K[{k}]", "input", "N.m/rad", f"stiffness dQ/dq of the actuator on joint {k}: within a step "
                f"Q[{k}] acts as Q + K (q - q_start) + D (qd - qd_start)", optional=True)
            for k in range(1, n + 1)]
    out += [Var(f"D[{k}]", "input", "N.m.s/rad", f"damping dQ/dqd of the actuator on joint {k}", optional=True)
            for k in range(1, n + 1)]
    out += [Var(f"dQdt[{k}]", "input", "N.m/s", f"rate of Q[{k}] at fixed q (within a step Q[{k}] acts as "
                f"Q + dQdt (t - t_start) + K (q - q_start) + D (qd - qd_start))", optional=True)
            for k in range(1, n + 1)]
    out += [Var(f"q[{k}]", "output", "rad", f"angle of joint {k}") for k in range(1, n + 1)]
    out += [Var(f"qd[{k}]", "output", "rad/s", f"rate of joint {k}") for k in range(1, n + 1)]
    out += [Var(f"qdd[{k}]", "output", "rad/s2", f"acceleration of joint {k}",
                depends=tuple(f"Q[{j}]" for j in range(1, n + 1))) for k in range(1, n + 1)]
    out += [Var(f"qdd_free[{k}]", "output", "rad/s2", f"acceleration of joint {k} without its own generalized "
                f"force: qdd - Minv Q[{k}]", depends=tuple(f"Q[{j}]" for j in range(1, n + 1) if j != k))
            for k in range(1, n + 1)]
    out += [Var(f"Minv[{k}]", "output", "rad/(N.m.s2)", f"compliance dqdd/dQ of joint {k}: diagonal entry "
                f"of the inverse mass matrix") for k in range(1, n + 1)]
    out += vector("p_tip", (0.0, 0.0, 0.0), "output", "m", "end-effector position in the base frame")
    out += [Var(f"rpy_tip[{j + 1}]", "output", "rad", f"tool orientation (frame {n} in the base frame) as "
                f"roll-pitch-yaw, {'rpy'[j]}") for j in range(3)]
    out.append(Var("E_kin", "output", "J", "kinetic energy of the links"))
    return out


def chain(p, n):
    """(dyn.Chain with the payload at the tool point, gravity) of an n-link Mechanism with parameters p."""
    def vec(name):  # "g" -> g[1..3], "L[2," -> L[2,1..3]
        form = "{}{}]" if name.endswith(",") else "{}[{}]"
        return tuple(float(p[form.format(name, j)]) for j in (1, 2, 3))

    inertias = []
    for k in range(1, n + 1):
        xx, yy, zz = p[f"Ixx[{k}]"], p[f"Iyy[{k}]"], p[f"Izz[{k}]"]
        xy, xz, yz = p[f"Ixy[{k}]"], p[f"Ixz[{k}]"], p[f"Iyz[{k}]"]
        inertias.append(((xx, xy, xz), (xy, yy, yz), (xz, yz, zz)))
    links = dyn.Chain(
        offsets=[vec(f"L[{k},") for k in range(1, n + 1)],
        masses=[p[f"m[{k}]"] for k in range(1, n + 1)],
        coms=[vec(f"c[{k},") for k in range(1, n + 1)],
        inertias=inertias,
        axes=[rpy_matrix(vec(f"rpy[{k},")) for k in range(1, n + 1)],
        tip=vec("tip"),
    )
    return dyn.with_payload(links, p["m_payload"], vec("tip")), vec("g")


def ports(n):
    """Each joint k: its angle and rate out, the torque on it in, the interface models across a step both ways,
    its initial angle and its frame."""
    return [port(f"joint[{k}]", ROTATIONAL, FLOW_SIDE, torque=f"Q[{k}]", rate=f"qd[{k}]", angle=f"q[{k}]",
                 stiffness=f"K[{k}]", damping=f"D[{k}]", torque_rate=f"dQdt[{k}]", compliance=f"Minv[{k}]",
                 free_acceleration=f"qdd_free[{k}]", initial_angle=f"q0[{k}]",
                 origin=tuple(f"L[{k},{j}]" for j in (1, 2, 3)), orientation=tuple(f"rpy[{k},{j}]" for j in (1, 2, 3)))
            for k in range(1, n + 1)]


def energy_columns(n):
    return ["E_kin"] + [f"q[{k}]" for k in range(1, n + 1)]


def energy_terms(p, run):
    """The work done on the chain over a run: the change of its kinetic and gravity potential energy, in J."""
    links, gravity = chain(p, run.size)
    qs = [run(f"q[{k}]") for k in range(1, run.size + 1)]
    ends = [dyn.potential_energy(links, [q[j] for q in qs], gravity) for j in (0, -1)]
    e_kin = run("E_kin")
    return {"stored": {"work on the mechanism": float(e_kin[-1] - e_kin[0]) + ends[1] - ends[0]}}


def stored_change(p, run):
    """(kinetic energy, change of kinetic plus potential energy since the first sample), per sample."""
    links, gravity = chain(p, run.size)
    e_kin = run("E_kin")
    qs = run.np.column_stack([run(f"q[{k}]") for k in range(1, run.size + 1)])
    potential = run.np.array([dyn.potential_energy(links, list(q), gravity) for q in qs])
    return e_kin, (e_kin - e_kin[0]) + (potential - potential[0])
