"""HydraulicMotor: a valve-controlled hydraulic motor turning a joint through a gear (physics.hydraulic_motor): its
variables (defaults: an excavator's swing drive), ports, the checks its parameters must pass, the Motor its
physics takes, and the terms it adds to an energy balance.

Standard library only: bundled into every FMU; the FMU, the monolithic reference and the scenario loader use it.
"""
from ..physics.hydraulic_motor import Motor
from .ports import EFFORT_SIDE, FLOW_SIDE, HYDRAULIC, ROTATIONAL, port, signal
from .variables import NONNEGATIVE, POSITIVE, Var

MU_RANGE = (lambda v: v > 0, 1.0, "a number in (0, 1]")


def _parameters():
    par = "parameter"
    return [
        Var("D", par, "m3/rad", "motor displacement per radian (100 cm3/rev: 1.59e-5)", 1.59e-5, check=POSITIVE),
        Var("i_gear", par, "1", "gear ratio: motor radians per joint radian", 110.0, check=POSITIVE),
        Var("V1", par, "m3", "volume of line A with its half of the motor", 5e-4, check=POSITIVE),
        Var("V2", par, "m3", "volume of line B with its half of the motor", 5e-4, check=POSITIVE),
        Var("E", par, "Pa", "effective bulk modulus of the fluid in the lines", 1.3e9, check=POSITIVE),
        Var("mu", par, "1", "valve window discharge coefficient", 0.7, check=MU_RANGE),
        Var("rho", par, "kg/m3", "density of the fluid", 850.0, check=POSITIVE),
        Var("p_transition", par, "Pa", "laminar-turbulent transition pressure drop of the valve edges (0: the "
            "paper's turbulent law)", 1e5, check=NONNEGATIVE),
        Var("p_supply", par, "Pa", "supply pressure (where no supply is connected)", 2.5e7, check=POSITIVE),
        Var("p_tank", par, "Pa", "tank pressure", 5e5, check=NONNEGATIVE),
        Var("p1_0", par, "Pa", "initial pressure of line A", 5e5, check=NONNEGATIVE),
        Var("p2_0", par, "Pa", "initial pressure of line B", 5e5, check=NONNEGATIVE),
        Var("G_int", par, "m3/(s.Pa)", "cross-port leakage conductance, A to B", 2e-12, check=NONNEGATIVE),
        Var("G_ext", par, "m3/(s.Pa)", "external (case drain) leakage conductance of each line", 5e-13,
            check=NONNEGATIVE),
        Var("b_visc", par, "N.m.s/rad", "viscous friction on the motor shaft", 0.05, check=NONNEGATIVE),
        Var("T_coulomb", par, "N.m", "Coulomb friction torque on the motor shaft", 20.0, check=NONNEGATIVE),
        Var("T_static", par, "N.m", "breakaway friction torque, >= T_coulomb (0: = T_coulomb)", 30.0,
            check=NONNEGATIVE),
        Var("w_stribeck", par, "rad/s", "Stribeck speed of the shaft friction", 2.0, check=POSITIVE),
        Var("w_slip", par, "rad/s", "regularization speed of the friction's sign at rest", 0.5, check=POSITIVE),
        Var("tolerance", par, "1", "relative local error tolerance of the line integration (x p_supply)", 1e-10,
            check=POSITIVE),
    ]


def _ports():
    return [
        Var("q", "input", "rad", "joint angle"),
        Var("qd", "input", "rad/s", "joint rate"),
        Var("u", "input", "m2", "signed valve opening: > 0 supply to line A, turning the joint forward"),
        Var("p_s", "input", "Pa", "supply pressure from a HydraulicSupply (0, unconnected: the parameter p_supply)",
            check=NONNEGATIVE, optional=True),
        Var("Minv", "input", "rad/(N.m.s2)", "joint compliance; > 0: within a step the joint moves as qdd_free + "
            "Minv Q from the q, qd given at the step start", check=NONNEGATIVE, optional=True),
        Var("qdd_free", "input", "rad/s2", "joint acceleration without this drive's torque", optional=True),
        Var("Q", "output", "N.m", "torque on the joint, i (D (p1 - p2) - T_fric)", depends=("qd",)),
        Var("p1", "output", "Pa", "pressure of line A"),
        Var("p2", "output", "Pa", "pressure of line B"),
        Var("omega_m", "output", "rad/s", "motor speed, i qd", depends=("qd",)),
        Var("T_fric", "output", "N.m", "friction torque on the motor shaft", depends=("qd",)),
        Var("Qv1", "output", "m3/s", "valve flow into line A", depends=("u",)),
        Var("Qv2", "output", "m3/s", "valve flow into line B", depends=("u",)),
        Var("Q_leak", "output", "m3/s", "cross-port leakage flow, A to B"),
        Var("dQ_dq", "output", "N.m/rad", "interface stiffness dQ/dq of the locked lines, -i^2 D^2 E (1/V1 + 1/V2), "
            "less what the valve relaxes within a step", depends=("u",)),
        Var("dQ_dqd", "output", "N.m.s/rad", "interface damping dQ/dqd: the valve's throttling and the shaft friction",
            depends=("qd", "u")),
        Var("dQ_dt", "output", "N.m/s", "rate of Q at fixed q from the valve flows", depends=("u",)),
        Var("Q_supply", "output", "m3/s", "flow drawn from the supply port", depends=("u", "p_s")),
        Var("Q_tank", "output", "m3/s", "flow returned through the tank port", depends=("u", "p_s")),
        Var("p_LS", "output", "Pa", "load-sensing pressure: the line the valve feeds from supply", depends=("u",)),
        Var("dQs_dps", "output", "m3/(s.Pa)", "interface conductance dQ_supply/dp_s", depends=("u", "p_s")),
    ] + [Var(f"P_loss_{e}", "output", "W", f"throttling loss of the valve edge {e}", depends=("u", "p_s"))
         for e in EDGES]


EDGES = ("P1", "1T", "P2", "2T")


def variables(size=None):
    """HydraulicMotor: a valve-controlled motor on a joint through a gear (defaults: an excavator's swing)."""
    return _parameters() + _ports()


def ports(size=None):
    """The shaft on its joint through the gear (torque out, angle and rate in, the interface models across a step
    both ways), the supply port and the valve's opening."""
    return [
        port("shaft", ROTATIONAL, EFFORT_SIDE, torque="Q", rate="qd", angle="q", stiffness="dQ_dq", damping="dQ_dqd",
             torque_rate="dQ_dt", compliance="Minv", free_acceleration="qdd_free"),
        port("supply", HYDRAULIC, FLOW_SIDE, pressure="p_s", flow="Q_supply", conductance="dQs_dps",
             load_pressure="p_LS"),
        signal("valve", opening="u"),
    ]


def problems(p):
    """(name, allowed) problems of a HydraulicMotor's parameters taken together."""
    out = []
    if not p["p_tank"] < p["p_supply"]:
        out.append(("p_tank", f"below p_supply = {p['p_supply']:g} Pa"))
    if p["T_static"] != 0 and p["T_static"] < p["T_coulomb"]:
        out.append(("T_static", f"0 or at least T_coulomb = {p['T_coulomb']:g} N.m"))
    return out


def motor(p):
    """The Motor of physics.hydraulic_motor from the parameter values (T_static 0: T_coulomb)."""
    return Motor(p["D"], p["i_gear"], p["V1"], p["V2"], p["E"], p["mu"], p["rho"], p["p_tank"], p["G_int"],
                 p["G_ext"], p["b_visc"], p["T_coulomb"], p["T_static"] or p["T_coulomb"], p["w_stribeck"],
                 p["w_slip"], p["p_transition"])


ENERGY_COLUMNS = ("p1", "p2", "omega_m", "T_fric", "Q_leak") + tuple(f"P_loss_{e}" for e in EDGES)


def energy_terms(p, run):
    """Where the energy the motor drew at its supply port went (gauge, relative to its tank pressure), in J: its
    valve's throttling, its leakage and its shaft's friction dissipated, its lines' compression stored; the rest
    is its work on the joint. run: energy.RunView."""
    np, pt, e = run.np, p["p_tank"], p["E"]
    p1, p2 = run("p1"), run("p2")
    valve = run.integral(sum(run(f"P_loss_{e}") for e in EDGES))
    leak = run.integral(run("Q_leak") * (p1 - p2) + p["G_ext"] * ((p1 - pt) ** 2 + (p2 - pt) ** 2))
    friction = run.integral(run("T_fric") * run("omega_m"))
    stored = 0.0
    for pc, vol in ((p1, p["V1"]), (p2, p["V2"])):
        stored += float(np.sum((0.5 * (pc[1:] + pc[:-1]) - pt) * vol / e * np.diff(pc)))
    return {"dissipated": {"valve": valve, "leakage": leak, "friction": friction},
            "stored": {"stored in the lines": stored}}


def supply_demand(p, q, qd):
    """The supply flow a joint motion at rate qd asks of the valve: D i |qd|."""
    return p["D"] * p["i_gear"] * abs(float(qd))
