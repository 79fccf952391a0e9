"""Chamber flow balance with every effect beyond the paper switched by its parameters (eqs. 4, 5
generalized): valve edges with overlap and a laminar-turbulent transition, spool dynamics (solved
exactly, the spool does not feel the pressures), leakage,
relief valves, entrained air, hose compliance and volumes, a dead volume and a cavitation floor.

par is a mapping with the HydraulicCylinder parameter names (see models.cylinder.feature_variables).
"""
from . import fluid, valve

# the general balance keeps a laminar region of at least this x p_supply at every edge, so that its
# Jacobian stays finite where a chamber sits at supply or tank pressure (the paper's law has an infinite
# slope there); it changes a flow only where |dp| is below about a pascal
MIN_TRANSITION = 1e-6


def spool_states(par):
    """How many states the spool adds: 0 (instantaneous), 1 or 2."""
    return int(par["valve_order"])


def spool_at(spool, u, t, par):
    """The spool states [x, x'] a time t after `spool` under the held command u (exact)."""
    n = spool_states(par)
    if n == 0:
        return []
    x, xd = valve.spool_response(spool[0], spool[1] if n == 2 else 0.0, u, t, n, par["tau_valve"],
                                 par["omega_valve"], par["zeta_valve"])
    return [x] if n == 1 else [x, xd]


def spool_rates(spool, u, par):
    """d/dt of the spool states under the command u (the differential form of spool_at): [] without dynamics."""
    n = spool_states(par)
    if n == 0:
        return []
    xd, xdd = valve.spool_rate(spool[0], spool[1] if n == 2 else 0.0, u, n, par["tau_valve"], par["omega_valve"],
                               par["zeta_valve"])
    return [xd] if n == 1 else [xd, xdd]


def spool_opening(spool, u, par):
    """The opening acting on the edges: the command, or the spool state, saturated at u_sat."""
    x = u if spool_states(par) == 0 else spool[0]
    return valve.saturate(x, par["u_sat"])


def volumes(s, par):
    """(V1 + F1 s + V_line1, V2 - F2 s + V_line2), each floored at the dead volume V_dead when one is set."""
    v1 = par["V1"] + par["F1"] * s + par["V_line1"]
    v2 = par["V2"] - par["F2"] * s + par["V_line2"]
    if par["V_dead"] > 0.0:
        v1, v2 = max(v1, par["V_dead"]), max(v2, par["V_dead"])
    return v1, v2


def edge_flows(x, p1, p2, par):
    """(valve flow into chamber 1, into chamber 2): supply and tank edges of a 4/3 spool at opening x."""
    c = valve.edge_coefficient(par["mu"], par["rho"], par["Q_rated"], par["u_rated"], par["dp_rated"])
    a_p1, a_1t, a_p2, a_2t = valve.edge_areas(x, par["overlap"])
    ps, pt = par["p_supply"], par["p_tank"]

    def q(area, up, down):
        if area <= 0.0:
            return 0.0
        p_tr = (valve.transition_pressure(area, par["mu"], par["rho"], par["nu"], par["Re_crit"])
                if par["Re_crit"] > 0.0 else par["p_transition"])
        p_tr = max(p_tr, MIN_TRANSITION * ps)
        return valve.regularized_orifice_flow(c * area, up, down, p_tr)
    return q(a_p1, ps, p1) - q(a_1t, p1, pt), q(a_p2, ps, p2) - q(a_2t, p2, pt)


def flows(p, spool, u, par):
    """Every flow of the balance at pressures p = (p1, p2): dict of valve, leakage, relief flows (m3/s)."""
    p1, p2 = p[0], p[1]
    x = spool_opening(spool, u, par)
    qv1, qv2 = edge_flows(x, p1, p2, par)
    l1, l2, q_int = fluid.leakage_flows(p1, p2, par["p_tank"], par["G_int"], par["G_ext1"], par["G_ext2"])
    r1 = fluid.relief_flow(p1, par["p_relief1"], par["G_relief"])
    r2 = fluid.relief_flow(p2, par["p_relief2"], par["G_relief"])
    return {"Qv1": qv1, "Qv2": qv2, "leak1": l1, "leak2": l2, "Q_leak": q_int, "Q_relief1": r1, "Q_relief2": r2,
            "x": x}


def chamber_rates(p, s, sd, spool, u, par):
    """(dp1/dt, dp2/dt) at rod position s and velocity sd, spool states `spool`, command u."""
    p1, p2 = p[0], p[1]
    f = flows(p, spool, u, par)
    vol1, vol2 = volumes(s, par)
    e1 = fluid.effective_bulk_modulus(p1, par["E"], par["air_fraction"], par["p_atm"], par["kappa"], par["E_line"])
    e2 = fluid.effective_bulk_modulus(p2, par["E"], par["air_fraction"], par["p_atm"], par["kappa"], par["E_line"])
    dp1 = e1 / vol1 * (f["Qv1"] + f["leak1"] - f["Q_relief1"] - par["F1"] * sd)
    dp2 = e2 / vol2 * (f["Qv2"] + f["leak2"] - f["Q_relief2"] + par["F2"] * sd)
    if par["cavitation"]:
        dp1 = fluid.cavitation_rate(p1, dp1, par["p_vapor"])
        dp2 = fluid.cavitation_rate(p2, dp2, par["p_vapor"])
    return [dp1, dp2]


def project(p, par):
    """The pressures on their admissible set: at or above the vapour pressure with cavitation on."""
    if par["cavitation"]:
        return [max(p[0], par["p_vapor"]), max(p[1], par["p_vapor"])]
    return p
