"""The variables of each FMU, declared once: name, causality, unit, default, description, bounds.

The FMU classes declare their variables from here, the build writes the units into
modelDescription.xml, the scenario loader checks names, types and ranges against it, the
monolithic reference takes its defaults from it and the README tables are printed from it.
Standard library only: it is bundled into the FMUs.
"""
import math

# FMI 2.0 base-unit exponents of every unit used
UNITS = {
    "1": {}, "m": {"m": 1}, "m2": {"m": 2}, "m3": {"m": 3}, "s": {"s": 1}, "kg": {"kg": 1},
    "rad": {"rad": 1}, "rad/s": {"rad": 1, "s": -1}, "rad/s2": {"rad": 1, "s": -2},
    "m/s": {"m": 1, "s": -1}, "m/rad": {"m": 1, "rad": -1}, "m/s2": {"m": 1, "s": -2}, "m3/s": {"m": 3, "s": -1},
    "Pa": {"kg": 1, "m": -1, "s": -2}, "N": {"kg": 1, "m": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2}, "J": {"kg": 1, "m": 2, "s": -2},
    "kg.m2": {"kg": 1, "m": 2}, "kg/m3": {"kg": 1, "m": -3},
    "N.m/rad": {"kg": 1, "m": 2, "s": -2, "rad": -1}, "N.m/s": {"kg": 1, "m": 2, "s": -3}, "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
    "rad/(N.m.s2)": {"kg": -1, "m": -2, "rad": 1},
    "N/m": {"kg": 1, "s": -2}, "N.s/m": {"kg": 1, "s": -1}, "m3/(s.Pa)": {"m": 4, "s": 1, "kg": -1},
    "m2/s": {"m": 2, "s": -1},
    "m2/rad": {"m": 2, "rad": -1}, "m2/(rad.s)": {"m": 2, "rad": -1, "s": -1}, "m2.s/rad": {"m": 2, "s": 1, "rad": -1},
    "rad.s": {"rad": 1, "s": 1},
}

POSITIVE, NONNEGATIVE, FINITE = "positive", "non-negative", "finite"
PAPER_Q0 = (1.396, -0.524, -1.222)  # the example's initial joint angles, rad


class Var:
    """One FMU variable. check is POSITIVE, NONNEGATIVE, FINITE or a (low, high, text) range."""

    def __init__(self, name, causality, unit="1", description="", start=0.0, type="Real",
                 check=FINITE, depends=(), optional=False):
        self.name, self.causality, self.unit = name, causality, unit
        self.optional = optional  # an input that may stay unconnected at its start value
        self.description, self.start, self.type = description, start, type
        self.check, self.depends = check, tuple(depends)

    def violation(self, value):
        """None if value is allowed, else a phrase saying what is allowed."""
        if self.type == "Integer":
            if isinstance(value, bool) or not isinstance(value, int):
                return "an integer"
        elif isinstance(value, bool) or not isinstance(value, (int, float)):
            return "a number"
        if not math.isfinite(value):
            return "a finite number"
        if self.check == POSITIVE and not value > 0:
            return "a positive number"
        if self.check == NONNEGATIVE and not value >= 0:
            return "a non-negative number"
        if isinstance(self.check, tuple):
            low, high, text = self.check
            if not (low(value) if callable(low) else value >= low) or not value <= high:
                return text
        return None


def _vec(prefix, values, causality, unit, description, check=FINITE):
    return [Var(f"{prefix}[{i + 1}]", causality, unit, f"{description}, component {'xyz'[i]}", v, check=check)
            for i, v in enumerate(values)]


MU_RANGE = (lambda v: v > 0, 1.0, "a number in (0, 1]")


SWITCH = (0, 1, "0 (off) or 1 (on)")
# the cylinder parameters that switch an effect beyond the paper on when not 0 (the others are coefficients)
CYLINDER_SWITCHES = ("end_stops", "V_dead", "b_visc", "F_coulomb", "F_static", "G_int", "G_ext1", "G_ext2",
                     "V_line1", "V_line2", "E_line", "air_fraction", "p_relief1", "p_relief2", "cavitation",
                     "p_transition", "Re_crit", "valve_order", "u_sat", "overlap", "Q_rated")


def cylinder_feature_variables():
    """Beyond the paper's ideal assumptions: each group is off at its default (the paper's model)."""
    par = "parameter"
    return [
        # stroke: end stops as stiff unilateral spring-dampers on the rod, a floor on the chamber volumes
        Var("end_stops", par, "1", "1: end stops at s_min and s_max", 0, type="Integer", check=SWITCH),
        Var("s_min", par, "m", "rod displacement at the retracted end stop", -0.1),
        Var("s_max", par, "m", "rod displacement at the extended end stop", 0.1),
        Var("k_stop", par, "N/m", "end stop stiffness", 1e7, check=POSITIVE),
        Var("c_stop", par, "N.s/m", "end stop damping (acts only while in contact)", 2e4, check=NONNEGATIVE),
        Var("V_dead", par, "m3", "dead volume: floor of each chamber volume (0: none)", 0.0, check=NONNEGATIVE),
        # friction on the rod: viscous plus Coulomb with a Stribeck peak, regularized at zero velocity
        Var("b_visc", par, "N.s/m", "viscous friction coefficient", 0.0, check=NONNEGATIVE),
        Var("F_coulomb", par, "N", "Coulomb (sliding) friction force", 0.0, check=NONNEGATIVE),
        Var("F_static", par, "N", "static (breakaway) friction force, >= F_coulomb (0: = F_coulomb)", 0.0,
            check=NONNEGATIVE),
        Var("v_stribeck", par, "m/s", "Stribeck velocity: the breakaway peak decays over it", 0.01, check=POSITIVE),
        Var("v_slip", par, "m/s", "regularization velocity of the friction sign at zero velocity", 1e-3,
            check=POSITIVE),
        # leakage, laminar
        Var("G_int", par, "m3/(s.Pa)", "internal leakage conductance, piston chamber to rod chamber", 0.0,
            check=NONNEGATIVE),
        Var("G_ext1", par, "m3/(s.Pa)", "external leakage conductance of the piston chamber to tank", 0.0,
            check=NONNEGATIVE),
        Var("G_ext2", par, "m3/(s.Pa)", "external leakage conductance of the rod chamber to tank", 0.0,
            check=NONNEGATIVE),
        # lines and the effective bulk modulus
        Var("V_line1", par, "m3", "hose volume added to the piston chamber", 0.0, check=NONNEGATIVE),
        Var("V_line2", par, "m3", "hose volume added to the rod chamber", 0.0, check=NONNEGATIVE),
        Var("E_line", par, "Pa", "hose wall compliance as a bulk modulus, in series with the fluid's (0: rigid)",
            0.0, check=NONNEGATIVE),
        Var("air_fraction", par, "1", "entrained air volume fraction at p_atm (0: none)", 0.0,
            check=(0.0, 0.5, "a number in [0, 0.5]")),
        Var("p_atm", par, "Pa", "pressure at which air_fraction is given", 1.013e5, check=POSITIVE),
        Var("kappa", par, "1", "polytropic exponent of the air (1: isothermal, 1.4: adiabatic)", 1.0,
            check=POSITIVE),
        # pressure limits
        Var("p_relief1", par, "Pa", "cracking pressure of the piston chamber's relief valve (0: none)", 0.0,
            check=NONNEGATIVE),
        Var("p_relief2", par, "Pa", "cracking pressure of the rod chamber's relief valve (0: none)", 0.0,
            check=NONNEGATIVE),
        Var("G_relief", par, "m3/(s.Pa)", "relief valve conductance above its cracking pressure", 1e-9,
            check=POSITIVE),
        Var("cavitation", par, "1", "1: a chamber's pressure does not fall below p_vapor", 0, type="Integer",
            check=SWITCH),
        Var("p_vapor", par, "Pa", "vapour (cavitation) pressure", 2e3, check=NONNEGATIVE),
        # valve
        Var("p_transition", par, "Pa", "laminar-turbulent transition pressure drop of the valve edges "
            "(0: the paper's turbulent law)", 0.0, check=NONNEGATIVE),
        Var("Re_crit", par, "1", "critical Reynolds number: > 0 sets the transition from it and nu instead", 0.0,
            check=NONNEGATIVE),
        Var("nu", par, "m2/s", "kinematic viscosity of the fluid", 4e-5, check=POSITIVE),
        Var("valve_order", par, "1", "spool dynamics: 0 instantaneous (paper), 1 first order, 2 second order",
            0, type="Integer", check=(0, 2, "0, 1 or 2")),
        Var("tau_valve", par, "s", "time constant of first-order spool dynamics", 0.01, check=POSITIVE),
        Var("omega_valve", par, "rad/s", "natural frequency of second-order spool dynamics", 150.0, check=POSITIVE),
        Var("zeta_valve", par, "1", "damping ratio of second-order spool dynamics", 0.7, check=POSITIVE),
        Var("u_sat", par, "m2", "saturation of the spool opening |u| (0: none)", 0.0, check=NONNEGATIVE),
        Var("overlap", par, "m2", "spool overlap as opening area: > 0 overlap (dead band), < 0 underlap", 0.0),
        Var("Q_rated", par, "m3/s", "rated flow of one edge at opening u_rated and drop dp_rated "
            "(0: from mu and rho)", 0.0, check=NONNEGATIVE),
        Var("u_rated", par, "m2", "opening at which Q_rated is given", 1e-6, check=POSITIVE),
        Var("dp_rated", par, "Pa", "pressure drop across one edge at which Q_rated is given", 3.5e6, check=POSITIVE),
    ]


def cylinder_problems(p):
    """(name, allowed) problems of a HydraulicCylinder's parameters taken together."""
    out = []
    if p["end_stops"] and not p["s_min"] < p["s_max"]:
        out.append(("s_max", f"greater than s_min = {p['s_min']:g} m"))
    for name in ("p_relief1", "p_relief2"):
        if p[name] != 0 and not p[name] > p["p_tank"]:
            out.append((name, f"0 (no relief valve) or above p_tank = {p['p_tank']:g} Pa"))
    if p["F_static"] != 0 and p["F_static"] < p["F_coulomb"]:
        out.append(("F_static", f"0 or at least F_coulomb = {p['F_coulomb']:g} N"))
    if p["Q_rated"] != 0 and p["overlap"] >= p["u_rated"]:
        out.append(("overlap", f"below u_rated = {p['u_rated']:g} m2"))
    return out


def cylinder_variables():
    """HydraulicCylinder: one valve-controlled cylinder G_k (defaults: the paper's example, G1)."""
    par = "parameter"
    return (
        _vec("a", (0.25, 0.0, 0.0), par, "m", "a_{k-1}: cylinder hinge on link k-1, frame k-1")
        + _vec("L", (0.0, 0.0, 0.0), par, "m", "L_{k-1}: origin of joint k, frame k-1")
        + _vec("b", (0.25, 0.0, 0.0), par, "m", "b_k: rod hinge on link k, frame k")
        + _vec("rpy", (0.0, 0.0, 0.0), par, "rad", "joint-axis rotation C_k as roll-pitch-yaw")
        + [
            Var("d", par, "m", "d_k: hinge-to-hinge distance at mid-stroke", 0.395, check=POSITIVE),
            Var("F1", par, "m2", "piston-side area", 3.14e-4, check=POSITIVE),
            Var("F2", par, "m2", "rod-side annulus area", 2.34e-4, check=POSITIVE),
            Var("V1", par, "m3", "piston chamber volume with its line at mid-stroke", 8.06e-5, check=POSITIVE),
            Var("V2", par, "m3", "rod chamber volume with its line at mid-stroke", 7.28e-5, check=POSITIVE),
            Var("mu", par, "1", "valve window discharge coefficient", 0.7, check=MU_RANGE),
            Var("E", par, "Pa", "bulk modulus of the fluid", 1.3e9, check=POSITIVE),
            Var("rho", par, "kg/m3", "density of the fluid", 800.0, check=POSITIVE),
            Var("p_supply", par, "Pa", "supply pressure p_n", 1.5e6, check=POSITIVE),
            Var("p_tank", par, "Pa", "tank pressure p_c", 1.0e5, check=NONNEGATIVE),
            Var("p1_0", par, "Pa", "initial piston chamber pressure", 1.0e5, check=NONNEGATIVE),
            Var("p2_0", par, "Pa", "initial rod chamber pressure", 1.0e5, check=NONNEGATIVE),
            Var("tolerance", par, "1", "relative local error tolerance of the pressure integration (x p_supply)",
                1e-10, check=POSITIVE),
        ]
        + cylinder_feature_variables()
        + [
            Var("q", "input", "rad", "joint angle q_k (start: the example's q_1, where G1's default geometry holds)",
                PAPER_Q0[0]),
            Var("qd", "input", "rad/s", "joint rate dq_k/dt"),
            Var("u", "input", "m2", "signed valve opening: > 0 supply to piston chamber, < 0 to rod chamber"),
            Var("qdd_free", "input", "rad/s2", "joint acceleration without this actuator's force, for the joint "
                "model across a step", optional=True),
            Var("Minv", "input", "rad/(N.m.s2)", "joint compliance dqdd/dQ; > 0: within a step the joint moves "
                "as qdd_free + Minv Q from the q, qd given at the step start, 0: q and qd are held",
                check=NONNEGATIVE, optional=True),
            Var("Q", "output", "N.m", "generalized driving force Q_k = N_k s'_k", depends=("q", "qd")),
            Var("N", "output", "N", "rod force N_k = p1 F1 - p2 F2 (+ N_stop - N_fric)", depends=("q", "qd")),
            Var("p1", "output", "Pa", "piston chamber pressure"),
            Var("p2", "output", "Pa", "rod chamber pressure"),
            Var("dQ_dq", "output", "N.m/rad", "interface stiffness dQ/dq: the locked fluid, -E (F1^2/V1 + "
                "F2^2/V2) s'^2 + N s'', less what the valve relaxes within a step", depends=("q", "u")),
            Var("dQ_dqd", "output", "N.m.s/rad", "interface damping dQ/dqd: the valve's throttling, "
                "-(F1^2/G1 + F2^2/G2) s'^2, as far as it acts within a step", depends=("q", "u")),
            Var("dQ_dt", "output", "N.m/s", "rate of Q at fixed q: the valve flows, s' E (F1 Qv1/V1 - F2 Qv2/V2)",
                depends=("q", "u")),
            Var("s", "output", "m", "rod displacement s_k, positive = extension", depends=("q",)),
            Var("sd", "output", "m/s", "rod velocity s'_k(q) dq/dt", depends=("q", "qd")),
            Var("s_prime", "output", "m/rad", "transfer function s'_k(q) = ds_k/dq_k", depends=("q",)),
            Var("Qv1", "output", "m3/s", "valve flow into the piston chamber", depends=("u",)),
            Var("Qv2", "output", "m3/s", "valve flow into the rod chamber", depends=("u",)),
            Var("vol1", "output", "m3", "piston chamber volume V1 + F1 s", depends=("q",)),
            Var("vol2", "output", "m3", "rod chamber volume V2 - F2 s", depends=("q",)),
            Var("N_stop", "output", "N", "end stop force on the rod", depends=("q", "qd")),
            Var("N_fric", "output", "N", "friction force on the rod, opposing sd", depends=("q", "qd")),
            Var("u_spool", "output", "m2", "spool opening acting on the valve edges (= u without spool dynamics)",
                depends=("u",)),
            Var("Q_leak", "output", "m3/s", "internal leakage flow, piston to rod chamber"),
            Var("Q_relief1", "output", "m3/s", "relief flow out of the piston chamber"),
            Var("Q_relief2", "output", "m3/s", "relief flow out of the rod chamber"),
        ]
    )


PAPER_LINK = {"L": (0.8, 0.0, 0.0), "m": 6.0, "c": (0.4, 0.0, 0.0), "I": 0.32}


def mechanism_variables(n):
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
    out += _vec("g", (0.0, 0.0, -9.81), par, "m/s2", "gravity in the base frame (the example's plane is horizontal)")
    out += _vec("tip", PAPER_LINK["L"], par, "m", f"end-effector point in frame {n}")
    out.append(Var("m_payload", par, "kg", "payload: a point mass at the end-effector point (0: none)", 0.0,
                   check=NONNEGATIVE))
    out.append(Var("tolerance", par, "1", "relative error tolerance of the state integration", 1e-10, check=POSITIVE))
    out += [Var(f"Q[{k}]", "input", "N.m", f"generalized force on joint {k}") for k in range(1, n + 1)]
    out += [Var(f"K[{k}]", "input", "N.m/rad", f"stiffness dQ/dq of the actuator on joint {k}: within a step "
                f"Q[{k}] acts as Q + K (q - q_start) + D (qd - qd_start)", optional=True) for k in range(1, n + 1)]
    out += [Var(f"D[{k}]", "input", "N.m.s/rad", f"damping dQ/dqd of the actuator on joint {k}", optional=True)
            for k in range(1, n + 1)]
    out += [Var(f"dQdt[{k}]", "input", "N.m/s", f"rate of Q[{k}] at fixed q (within a step Q[{k}] acts as "
                f"Q + dQdt (t - t_start) + K (q - q_start) + D (qd - qd_start))", optional=True) for k in range(1, n + 1)]
    out += [Var(f"q[{k}]", "output", "rad", f"angle of joint {k}") for k in range(1, n + 1)]
    out += [Var(f"qd[{k}]", "output", "rad/s", f"rate of joint {k}") for k in range(1, n + 1)]
    out += [Var(f"qdd[{k}]", "output", "rad/s2", f"acceleration of joint {k}",
                depends=tuple(f"Q[{j}]" for j in range(1, n + 1))) for k in range(1, n + 1)]
    out += [Var(f"qdd_free[{k}]", "output", "rad/s2", f"acceleration of joint {k} without its own generalized "
                f"force: qdd - Minv Q[{k}]", depends=tuple(f"Q[{j}]" for j in range(1, n + 1) if j != k))
            for k in range(1, n + 1)]
    out += [Var(f"Minv[{k}]", "output", "rad/(N.m.s2)", f"compliance dqdd/dQ of joint {k}: diagonal entry "
                f"of the inverse mass matrix") for k in range(1, n + 1)]
    out += _vec("p_tip", (0.0, 0.0, 0.0), "output", "m", "end-effector position in the base frame")
    out += [Var(f"rpy_tip[{j + 1}]", "output", "rad", f"tool orientation (frame {n} in the base frame) as "
                f"roll-pitch-yaw, {'rpy'[j]}") for j in range(3)]
    out.append(Var("E_kin", "output", "J", "kinetic energy of the links"))
    return out


TRIANGULAR, TABLE = 1, 2


def valve_program_variables(n, table_size):
    """ValveProgram with n channels: the paper's triangular program or a piecewise-linear table."""
    par = "parameter"
    out = [
        Var("program", par, "1", "1: triangular u = U tri(t/tau) (paper), 2: piecewise-linear table",
            TRIANGULAR, type="Integer", check=(1, 2, "1 (triangular) or 2 (table)")),
        Var("U", par, "m2", "peak opening U of the triangular program", 1e-6),
        Var("tau", par, "s", "duration tau of the triangular program", 2.0, check=POSITIVE),
        Var("table_n", par, "1", f"number of table points used (1..{table_size})", 1, type="Integer",
            check=(1, table_size, f"an integer from 1 to {table_size}")),
    ]
    signs = (1.0, -1.0, -1.0) if n == 3 else (1.0,) * n
    out += [Var(f"sign[{k}]", par, "1", f"factor on channel {k}", signs[k - 1]) for k in range(1, n + 1)]
    out += [Var(f"table_t[{i}]", par, "s", f"time of table point {i}", float(i - 1)) for i in range(1, table_size + 1)]
    out += [Var(f"table_u[{k},{i}]", par, "m2", f"opening of channel {k} at table point {i}", 0.0)
            for k in range(1, n + 1) for i in range(1, table_size + 1)]
    out += [Var(f"u[{k}]", "output", "m2", f"signed valve opening of channel {k}") for k in range(1, n + 1)]
    return out


LINEAR, SMOOTHSTEP = 1, 2


def joint_trajectory_variables(n, table_size):
    """JointTrajectory with n channels: a time table of joint targets q_ref and their rates qd_ref."""
    par = "parameter"
    out = [
        Var("interpolation", par, "1", "1: piecewise linear, 2: piecewise cubic with zero slope at every table "
            "point (smoothstep: continuous qd_ref)", SMOOTHSTEP, type="Integer",
            check=(1, 2, "1 (piecewise linear) or 2 (smoothstep)")),
        Var("table_n", par, "1", f"number of table points used (1..{table_size})", 1, type="Integer",
            check=(1, table_size, f"an integer from 1 to {table_size}")),
    ]
    out += [Var(f"table_t[{i}]", par, "s", f"time of table point {i}", float(i - 1)) for i in range(1, table_size + 1)]
    out += [Var(f"table_q[{k},{i}]", par, "rad", f"target angle of channel {k} at table point {i}", 0.0)
            for k in range(1, n + 1) for i in range(1, table_size + 1)]
    out += [Var(f"q_ref[{k}]", "output", "rad", f"target angle of channel {k}, held outside the table")
            for k in range(1, n + 1)]
    out += [Var(f"qd_ref[{k}]", "output", "rad/s", f"target rate of channel {k}: the time derivative of q_ref[{k}], "
                "0 outside the table") for k in range(1, n + 1)]
    return out


SIGN_RANGE = (lambda v: v in (1.0, -1.0), 1.0, "1 or -1")


def joint_controller_variables(n):
    """JointPositionController with n channels: PID with velocity feed-forward, joint targets to valve openings."""
    par = "parameter"
    out = []
    for k in range(1, n + 1):
        out += [
            Var(f"Kp[{k}]", par, "m2/rad", f"proportional gain of channel {k}", 2e-5, check=NONNEGATIVE),
            Var(f"Ki[{k}]", par, "m2/(rad.s)", f"integral gain of channel {k}", 0.0, check=NONNEGATIVE),
            Var(f"Kd[{k}]", par, "m2.s/rad", f"derivative gain of channel {k}, on qd_ref - qd", 0.0,
                check=NONNEGATIVE),
            Var(f"Kff[{k}]", par, "m2.s/rad", f"velocity feed-forward gain of channel {k}, on qd_ref", 0.0,
                check=NONNEGATIVE),
            Var(f"u_max[{k}]", par, "m2", f"output saturation of channel {k}: -u_max <= u <= u_max", 1e-6, check=POSITIVE),
            Var(f"sign[{k}]", par, "1", f"valve direction that raises the angle of channel {k} (1 or -1)", 1.0,
                check=SIGN_RANGE),
            Var(f"I0[{k}]", par, "rad.s", f"initial integral of the error of channel {k}", 0.0),
        ]
    for name, unit, text in (("q_ref", "rad", "target angle"), ("qd_ref", "rad/s", "target rate"),
                             ("q", "rad", "measured angle"), ("qd", "rad/s", "measured rate")):
        out += [Var(f"{name}[{k}]", "input", unit, f"{text} of channel {k}") for k in range(1, n + 1)]
    out += [Var(f"u[{k}]", "output", "m2", f"signed valve opening of channel {k}: sign (Kp e + Ki I + Kd (qd_ref - "
                "qd) + Kff qd_ref), e = q_ref - q, limited to u_max",
                depends=(f"q_ref[{k}]", f"qd_ref[{k}]", f"q[{k}]", f"qd[{k}]")) for k in range(1, n + 1)]
    out += [Var(f"I[{k}]", "output", "rad.s", f"integral I of the error of channel {k} (the integrator state)")
            for k in range(1, n + 1)]
    return out


def table_time_problems(p):
    """(name, allowed) for every table_t[i] not above table_t[i-1] among the table_n points used."""
    n = int(p["table_n"])
    if n < 1 or f"table_t[{n}]" not in p:  # an FMU's table_n is not range-checked when it is set
        return [("table_n", "an integer from 1 to the table size")]
    return [(f"table_t[{i}]", f"greater than table_t[{i - 1}] = {p[f'table_t[{i - 1}]']!r}: table_t must be "
             f"strictly increasing over the table_n = {n} points used")
            for i in range(2, n + 1) if not p[f"table_t[{i}]"] > p[f"table_t[{i - 1}]"]]


def valve_program_problems(p):
    """(name, allowed) problems of a ValveProgram's parameters: its table, when it is used."""
    return table_time_problems(p) if p["program"] == TABLE else []


TABLE_SIZE = 32

# check: optional, the parameter values in force -> [(parameter name, what is allowed)], for what
# one Var's range cannot say (the scenario loader and the FMU at initialization both use it)
MODELS = {
    "HydraulicCylinder": {"size_key": None, "variables": lambda size: cylinder_variables(), "check": cylinder_problems},
    "Mechanism": {"size_key": "links", "variables": mechanism_variables},
    "ValveProgram": {"size_key": "channels", "variables": lambda size: valve_program_variables(size, TABLE_SIZE),
                     "check": valve_program_problems},
    "JointTrajectory": {"size_key": "channels", "variables": lambda size: joint_trajectory_variables(size, TABLE_SIZE),
                        "check": table_time_problems},
    "JointPositionController": {"size_key": "channels", "variables": joint_controller_variables},
}


def model_identifier(model, size=None):
    """FMU model identifier: the model name, with the build-time size appended (Mechanism3)."""
    return model if size is None else f"{model}{size}"


def markdown_table(variables):
    """The variables as a Markdown table, arrays folded into one row (x[1..3], L[k,1..3])."""
    import re
    groups = {}
    for var in variables:
        base = var.name.split("[")[0]
        groups.setdefault((base, var.causality), []).append(var)
    rows = ["| variable | causality | unit | default | description |", "|---|---|---|---|---|"]
    for (base, causality), members in groups.items():
        first = members[0]
        indices = [tuple(int(i) for i in re.findall(r"\d+", v.name[len(base):])) for v in members]
        if not indices[0]:
            name = base
        elif len(indices[0]) == 1:
            name = f"{base}[1..{max(i[0] for i in indices)}]"
        else:
            name = f"{base}[1..{max(i[0] for i in indices)},1..{max(i[1] for i in indices)}]"
        text = re.sub(r",? (component )?[xyzrp]$", "", first.description)
        if len(members) > 1:
            text = re.sub(r"\b(joint|link|channel|point) 1\b", r"\1 k", text).replace("[1]", "[k]")
        text = text.replace("frame 1", "frame k").replace("C_1", "C_k").replace("L_0", "L_{k-1}").replace(
            "frame 0", "frame k-1") if len(members) > 1 else text
        starts = [f"{v.start:g}" for v in members]
        if causality == "output":
            default = ""
        elif len(set(starts)) == 1:
            default = starts[0]
        else:
            default = "(" + ", ".join(starts[:9]) + (", ..." if len(starts) > 9 else "") + ")"
        rows.append(f"| `{name}` | {causality} | {first.unit} | {default} | {text} |")
    return "\n".join(rows)


def update_readme(path):
    """Rewrite the FMU tables of the README at path from the declarations above."""
    heads = {"### HydraulicCylinder": cylinder_variables(),
             "### Mechanism (n links; the table shows n = 3)": mechanism_variables(3),
             "### ValveProgram (n channels; the table shows n = 3)": valve_program_variables(3, TABLE_SIZE),
             "### JointTrajectory (n channels; the table shows n = 3)": joint_trajectory_variables(3, TABLE_SIZE),
             "### JointPositionController (n channels; the table shows n = 3)": joint_controller_variables(3)}
    with open(path, encoding="utf-8") as f:
        text = f.read()
    for head, variables in heads.items():
        start = text.index("| variable |", text.index(head))
        end = start
        while end < len(text) and text[end] == "|":
            end = text.index("\n", end) + 1
        text = text[:start] + markdown_table(variables) + "\n" + text[end:]
    with open(path, "w", encoding="utf-8") as f:
        f.write(text)


if __name__ == "__main__":  # python -m hydrocosim.interfaces README.md
    import sys
    update_readme(sys.argv[1])
