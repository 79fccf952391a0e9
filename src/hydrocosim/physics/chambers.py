"""Chamber flow balance with every effect beyond the paper switched by its parameters (eqs. 4, 5
generalized): valve edges with overlap and a laminar-turbulent transition, spool dynamics (solved
exactly, the spool does not feel the pressures), leakage,
relief valves, entrained air, hose compliance and volumes, a dead volume and a cavitation floor.

par is a mapping with the HydraulicCylinder parameter names (see models.hydraulic_cylinder.feature_variables).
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
    xd, xdd = valve.spool_derivatives(spool[0], spool[1] if n == 2 else 0.0, u, n, par["tau_valve"], par["omega_valve"],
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


def _edge_flow(area, up, down, c, par):
    """Regularized orifice flow through one edge of opening `area` from pressure up to down."""
    if area <= 0.0:
        return 0.0
    p_tr = (valve.transition_pressure(area, par["mu"], par["rho"], par["nu"], par["Re_crit"])
            if par["Re_crit"] > 0.0 else par["p_transition"])
    p_tr = max(p_tr, MIN_TRANSITION * par["p_supply"])
    return valve.regularized_orifice_flow(c * area, up, down, p_tr)


def meter_pressure(p, par):
    """(S10) The pressure downstream of a supply edge: the chamber's p, or with flow sharing (a pressure
    compensator after the edge, set by the highest load pressure p_LS_max) p_LS_max where it is the higher, so
    that every valve meters across the same p_s - p_LS_max."""
    if par["flow_sharing"] and par["p_LS_max"] > p:
        return par["p_LS_max"]
    return p


def one_way(par):
    """Whether the supply edges pass no flow back into the supply: a load-holding check valve, or the flow
    sharing compensator, which closes against a reverse drop."""
    return par["check_valve"] or par["flow_sharing"]


def edge_flow_parts(x, p1, p2, par):
    """(q_P1, q_1T, q_P2, q_2T): each edge of a 4/3 spool at opening x on its own, from its upstream to its
    downstream side (a supply edge to meter_pressure); with the load-holding check valve, no flow from a chamber
    back into the supply."""
    c = valve.edge_coefficient(par["mu"], par["rho"], par["Q_rated"], par["u_rated"], par["dp_rated"])
    a_p1, a_1t, a_p2, a_2t = valve.edge_areas(x, par["overlap"])
    ps, pt = par["p_supply"], par["p_tank"]
    q_p1 = _edge_flow(a_p1, ps, meter_pressure(p1, par), c, par)
    q_p2 = _edge_flow(a_p2, ps, meter_pressure(p2, par), c, par)
    if one_way(par):
        q_p1, q_p2 = max(q_p1, 0.0), max(q_p2, 0.0)
    return q_p1, _edge_flow(a_1t, p1, pt, c, par), q_p2, _edge_flow(a_2t, p2, pt, c, par)


def edge_flows(x, p1, p2, par):
    """(valve flow into chamber 1, into chamber 2): the supply edge's flow less the tank edge's (edge_flow_parts)."""
    q_p1, q_1t, q_p2, q_2t = edge_flow_parts(x, p1, p2, par)
    return q_p1 - q_1t, q_p2 - q_2t


def _all_flows(p1, p2, x, par):
    """(Qv1, Qv2, leak1, leak2, Q_leak, Q_relief1, Q_relief2) at pressures p1, p2 and opening x."""
    qv1, qv2 = edge_flows(x, p1, p2, par)
    l1, l2, q_int = fluid.leakage_flows(p1, p2, par["p_tank"], par["G_int"], par["G_ext1"], par["G_ext2"])
    r1 = fluid.relief_flow(p1, par["p_relief1"], par["G_relief"])
    r2 = fluid.relief_flow(p2, par["p_relief2"], par["G_relief"])
    return qv1, qv2, l1, l2, q_int, r1, r2


def net_valve_inflows(qv1, qv2, l1, l2, r1, r2):
    """(eq. 8 generalized) Each chamber's net inflow through its valve edges, leakage and relief valve, before the
    rod's displacement flow."""
    return qv1 + l1 - r1, qv2 + l2 - r2


def net_inflow_slopes(g1, g2, p1, p2, par):
    """d(net_valve_inflows)/dp of chamber 1 and 2 from the valve edges' slopes g1, g2, leakage and relief."""
    gi = par["G_int"]
    return (g1 - gi - par["G_ext1"] - fluid.relief_slope(p1, par["p_relief1"], par["G_relief"]),
            g2 - gi - par["G_ext2"] - fluid.relief_slope(p2, par["p_relief2"], par["G_relief"]))


def flows(p, spool, u, par):
    """Every flow of the balance at pressures p = (p1, p2): dict of valve, leakage, relief flows (m3/s)."""
    x = spool_opening(spool, u, par)
    qv1, qv2, l1, l2, q_int, r1, r2 = _all_flows(p[0], p[1], x, par)
    return {"Qv1": qv1, "Qv2": qv2, "leak1": l1, "leak2": l2, "Q_leak": q_int, "Q_relief1": r1, "Q_relief2": r2,
            "x": x}


def bulk_modulus(p, par):
    """A chamber's effective bulk modulus at pressure p: the oil's with its air and the hose's compliance."""
    return fluid.effective_bulk_modulus(p, par["E"], par["air_fraction"], par["p_atm"], par["kappa"], par["E_line"])


def bulk_modulus_slope(p, par):
    """d(bulk_modulus)/dp."""
    return fluid.effective_bulk_modulus_slope(p, par["E"], par["air_fraction"], par["p_atm"], par["kappa"],
                                              par["E_line"])


def chamber_rates(p, s, sd, spool, u, par):
    """(dp1/dt, dp2/dt) at rod position s and velocity sd, spool states `spool`, command u."""
    p1, p2 = p[0], p[1]
    qv1, qv2, l1, l2, _, r1, r2 = _all_flows(p1, p2, spool_opening(spool, u, par), par)
    n1, n2 = net_valve_inflows(qv1, qv2, l1, l2, r1, r2)
    vol1, vol2 = volumes(s, par)
    dp1 = bulk_modulus(p1, par) / vol1 * (n1 - par["F1"] * sd)
    dp2 = bulk_modulus(p2, par) / vol2 * (n2 + par["F2"] * sd)
    if par["cavitation"]:
        dp1 = fluid.cavitation_rate(p1, dp1, par["p_vapor"])
        dp2 = fluid.cavitation_rate(p2, dp2, par["p_vapor"])
    return [dp1, dp2]


def project(p, par):
    """The pressures on their admissible set: at or above the vapour pressure with cavitation on."""
    if par["cavitation"]:
        return [max(p[0], par["p_vapor"]), max(p[1], par["p_vapor"])]
    return p


class HeldBalance:
    """The balance over a step with the rod's s, s' and the command u held and the spool moving from `spool`
    (spool_at): the rates, the linearization and the projection the W-method takes (stiff.integrate_stiff_fsal)."""

    def __init__(self, s, sd, spool, u, par):
        self.s, self.sd, self.u, self.spool, self.par = s, sd, u, spool, par

    def rates(self, t, p):
        """chamber_rates at time t into the step."""
        return chamber_rates(p, self.s, self.sd, spool_at(self.spool, self.u, t, self.par), self.u, self.par)

    def linearization(self, t, p, f):
        """chamber_linearization at time t into the step (f, the rates there, unused)."""
        return chamber_linearization(p, self.s, self.sd, spool_at(self.spool, self.u, t, self.par), self.u,
                                     self.par)

    def project(self, p):
        """project(p, par)."""
        return project(p, self.par)


# ---------------------------------------------------------------- analytic linearization of the balance

def _edge_slopes(area, up, down, c, par):
    """(dq/d(up), dq/d(area)) of one edge's regularized orifice flow q(area; up -> down)."""
    if area <= 0.0:
        return 0.0, 0.0
    ps = par["p_supply"]
    floor = MIN_TRANSITION * ps
    if par["Re_crit"] > 0.0:
        p_tr = valve.transition_pressure(area, par["mu"], par["rho"], par["nu"], par["Re_crit"])
        dtr = -p_tr / area if p_tr > floor else 0.0  # p_tr ~ 1 / D_h^2 ~ 1 / area
    else:
        p_tr, dtr = par["p_transition"], 0.0
    if p_tr <= floor:
        p_tr, dtr = floor, 0.0
    d_up = valve.regularized_orifice_slope(c * area, up, down, p_tr)
    d_area = valve.regularized_orifice_flow(c, up, down, p_tr) + \
        valve.regularized_orifice_transition_slope(c * area, up, down, p_tr) * dtr
    return d_up, d_area


def edge_slope_parts(x, p1, p2, par):
    """((dq/d(up), dq/d(area)) of the edges P1, 1T, P2, 2T, (P->1 open, P->2 open)) at opening x: each edge's
    regularized orifice flow (edge_flow_parts) differentiated, a supply edge closed by its check valve flat."""
    c = valve.edge_coefficient(par["mu"], par["rho"], par["Q_rated"], par["u_rated"], par["dp_rated"])
    a_p1, a_1t, a_p2, a_2t = valve.edge_areas(x, par["overlap"])
    ps, pt = par["p_supply"], par["p_tank"]
    m1, m2 = meter_pressure(p1, par), meter_pressure(p2, par)
    s_p1, s_1t = _edge_slopes(a_p1, ps, m1, c, par), _edge_slopes(a_1t, p1, pt, c, par)
    s_p2, s_2t = _edge_slopes(a_p2, ps, m2, c, par), _edge_slopes(a_2t, p2, pt, c, par)
    if one_way(par):  # a supply edge closed by its check valve or compensator: no flow, whatever p and x
        s_p1, s_p2 = ((0.0, 0.0) if m1 > ps else s_p1), ((0.0, 0.0) if m2 > ps else s_p2)
    return (s_p1, s_1t, s_p2, s_2t), (a_p1 > 0.0, a_p2 > 0.0)


def edge_flow_slopes(x, p1, p2, par):
    """(dQv1/dp1, dQv2/dp2, dQv1/dx, dQv2/dx) of edge_flows at opening x (eqs. 4, 5 regularized)."""
    (s_p1, s_1t, s_p2, s_2t), _ = edge_slope_parts(x, p1, p2, par)
    # dq/dp of q(A; up -> down) is -dq/d(up) for p = down and dq/d(up) for p = up; dA/dx = +-1 on an open edge; a
    # supply edge metering to p_LS_max does not see its chamber's pressure
    k1 = k2 = 1.0
    if par["flow_sharing"]:
        k1, k2 = float(p1 >= par["p_LS_max"]), float(p2 >= par["p_LS_max"])
    return (-k1 * s_p1[0] - s_1t[0], -k2 * s_p2[0] - s_2t[0],
            s_p1[1] + s_1t[1], -s_p2[1] - s_2t[1])


def chamber_linearization(p, s, sd, spool, u, par):
    """(J, dfdt): J[i][j] = d(dp_i/dt)/dp_j of chamber_rates and dfdt[i] its rate of change through the
    spool's motion at held p, analytic (eqs. 4, 5 generalized)."""
    p1, p2 = p[0], p[1]
    x = spool_opening(spool, u, par)
    qv1, qv2, l1, l2, _, r1, r2 = _all_flows(p1, p2, x, par)
    vol1, vol2 = volumes(s, par)
    g1, g2, dx1, dx2 = edge_flow_slopes(x, p1, p2, par)
    gi = par["G_int"]
    n1, n2 = net_valve_inflows(qv1, qv2, l1, l2, r1, r2)
    n1, n2 = n1 - par["F1"] * sd, n2 + par["F2"] * sd
    dn11, dn22 = net_inflow_slopes(g1, g2, p1, p2, par)
    e1, e2 = bulk_modulus(p1, par), bulk_modulus(p2, par)
    de1, de2 = bulk_modulus_slope(p1, par), bulk_modulus_slope(p2, par)
    xd = spool_rates(spool, u, par)[0] * valve.saturation_slope(spool[0], par["u_sat"]) if spool_states(par) else 0.0
    rows = [[(de1 * n1 + e1 * dn11) / vol1, e1 * gi / vol1], [e2 * gi / vol2, (de2 * n2 + e2 * dn22) / vol2]]
    dfdt = [e1 / vol1 * dx1 * xd, e2 / vol2 * dx2 * xd]
    if par["cavitation"]:  # a chamber held at the vapour pressure has dp/dt = 0 whatever p and t
        pv = par["p_vapor"]
        for i, (pi, rate) in enumerate(((p1, e1 * n1 / vol1), (p2, e2 * n2 / vol2))):
            if pi <= pv and rate < 0.0:
                rows[i], dfdt[i] = [0.0, 0.0], 0.0
    return rows, dfdt


def chamber_jacobian(p, s, sd, spool, u, par):
    """d(dp_i/dt)/dp_j of chamber_rates, analytic (eqs. 4, 5 generalized)."""
    return chamber_linearization(p, s, sd, spool, u, par)[0]


def net_inflow_conductances(p, spool, u, par):
    """(|d(net inflow of chamber 1)/dp1|, |d(net inflow of chamber 2)/dp2|): valve edges, leakage and relief."""
    x = spool_opening(spool, u, par)
    g1, g2, _, _ = edge_flow_slopes(x, p[0], p[1], par)
    dn11, dn22 = net_inflow_slopes(g1, g2, p[0], p[1], par)
    return abs(dn11), abs(dn22)


# ---------------------------------------------------------------- the valve's supply and tank ports

def supply_edges(x, p1, p2, par):
    """(P->1 open, P->2 open, dq_P1/dp_supply, dq_P2/dp_supply): the supply edges at opening x and how their
    flows follow the supply pressure (eqs. 4, 5 regularized)."""
    (s_p1, _, s_p2, _), (open1, open2) = edge_slope_parts(x, p1, p2, par)
    return open1, open2, s_p1[0], s_p2[0]
