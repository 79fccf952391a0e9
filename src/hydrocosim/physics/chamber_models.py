"""A HydraulicCylinder's two chambers, one class per path: the paper's eqs. 4-5 (PaperChambers) and the general
balance with every effect beyond the paper (GeneralChambers, physics.chambers). The FMU and the monolithic
reference both take theirs from chamber_model(par), so neither forks on which one it has.

par is the mapping of the cylinder's parameters (models.hydraulic_cylinder); the supply pressure in force is
set with supply(ps) where a HydraulicSupply feeds the valve.
"""
import math

from . import chambers, joint_model, stiff, valve
from . import hydraulics as hyd
from . import supply as sup


class PaperChambers:
    """Eqs. 4-5: the chambers V1 + F1 s, V2 - F2 s at the constant modulus E, fed by the paper's critically
    centred valve (no spool states), solved exactly over a step with the rod held."""
    n_spool = 0

    def __init__(self, par):
        self.F1, self.F2, self.V1, self.V2 = par["F1"], par["F2"], par["V1"], par["V2"]
        self.E, self.mu, self.rho = par["E"], par["mu"], par["rho"]
        self.p_supply, self.p_tank = par["p_supply"], par["p_tank"]
        self.A_bypass, self.u_bypass = par["A_bypass"], par["u_bypass"]

    def bypass(self, spool, u):
        """The centre bypass opening at the command u (S11)."""
        return valve.bypass_area(u, self.A_bypass, self.u_bypass)

    def supply(self, ps, p_max=0.0):
        """p_n in force: the supply pressure ps (the paper's valve has no compensators to read p_max)."""
        self.p_supply = ps

    def volumes(self, s):
        """(V1 + F1 s, V2 - F2 s) at rod displacement s (eqs. 4-5)."""
        return hyd.chamber_volumes(s, self.V1, self.V2, self.F1, self.F2)

    def moduli(self, p1, p2):
        """(E, E): the paper's constant bulk modulus."""
        return self.E, self.E

    def spool_at(self, spool, u, t):
        return spool

    def valve(self, p1, p2, spool, u):
        """({Qv1, Qv2, u_spool, Q_leak, Q_relief1, Q_relief2}, net inflows, their conductances |dQ/dp|) (eqs. 4-5)."""
        q1, q2, g1, g2 = hyd.valve_interface(u, p1, p2, self.p_supply, self.p_tank, self.mu, self.rho)
        flows = {"Qv1": q1, "Qv2": q2, "u_spool": u, "Q_leak": 0.0, "Q_relief1": 0.0, "Q_relief2": 0.0}
        return flows, (q1, q2), (g1, g2)

    def fed(self, p1, p2, spool, u):
        """(P->1 open, P->2 open): the chambers the supply feeds."""
        return u > 0.0, u < 0.0

    def supply_edges(self, p1, p2, flows, conductances):
        """(q_P1, q_1T, q_P2, q_2T), (P->1 fed, P->2 fed), (dq_P1/dp_s, dq_P2/dp_s) of the valve."""
        u = flows["u_spool"]
        fed = self.fed(p1, p2, None, u)
        slopes = (conductances[0] if fed[0] else 0.0, conductances[1] if fed[1] else 0.0)
        return sup.paper_edge_flows(u, flows["Qv1"], flows["Qv2"]), fed, slopes

    def rates(self, p, s, sd, spool, u):
        """([dp1/dt, dp2/dt], []) from the flow balance with compressibility (eqs. 4, 5)."""
        q1, q2 = hyd.valve_flows(u, p[0], p[1], self.p_supply, self.p_tank, self.mu, self.rho)
        vol1, vol2 = self.volumes(s)
        return [self.E / vol1 * (q1 - self.F1 * sd), self.E / vol2 * (q2 + self.F2 * sd)], []

    def joint_substeps(self, h, n, q, qd, sp, p1, p2, free, minv, geometry, u):
        """The joint model's n substeps over h with these chambers and a bare rod (physics.joint_model):
        (p1, p2, q, q', vol1, vol2) at the step's end."""
        constants = (self.F1, self.F2, self.V1, self.V2, self.E, self.mu, self.rho, self.p_supply, self.p_tank)
        return joint_model.paper_substeps(h, n, q, qd, sp, p1, p2, free, minv, geometry, constants, u)

    def step(self, p1, p2, h, s, sd, spool, u, substeps, atol):
        """(p1, p2, substeps, spool) after h with s, s' held: each chamber's eq. 4-5 solved exactly."""
        vol1, vol2 = self.volumes(s)
        src1, src2 = hyd.valve_sources(u, self.p_supply, self.p_tank)
        k = self.mu * abs(u) * math.sqrt(2.0 / self.rho)
        p1 = hyd.chamber_step_exact(p1, h, self.E / vol1, k, src1, -self.F1 * sd)
        p2 = hyd.chamber_step_exact(p2, h, self.E / vol2, k, src2, self.F2 * sd)
        return p1, p2, substeps, spool


class GeneralChambers:
    """The general balance (eqs. 4-5 generalized, physics.chambers): valve edges with overlap and transition, spool
    dynamics, leakage, relief, air, hoses, cavitation; integrated by the Rosenbrock W-method of physics.stiff."""
    joint_substeps = None  # the joint model takes the general loop (fmu_src/hydraulic_cylinder.py)

    def __init__(self, par):
        self.par = dict(par)
        self.n_spool = chambers.spool_states(self.par)

    def bypass(self, spool, u):
        """The centre bypass opening at the spool's opening (S11)."""
        par = self.par
        return valve.bypass_area(chambers.spool_opening(spool, u, par), par["A_bypass"], par["u_bypass"])

    def supply(self, ps, p_max=0.0):
        """p_n in force: the supply pressure ps; p_max: the highest load pressure of the supply's valves, what
        the compensators of flow sharing read."""
        self.par["p_supply"], self.par["p_LS_max"] = ps, p_max

    def volumes(self, s):
        """(V1 + F1 s + V_line1, V2 - F2 s + V_line2), floored at V_dead."""
        return chambers.volumes(s, self.par)

    def moduli(self, p1, p2):
        """Each chamber's effective bulk modulus: the oil's with air and hose compliance."""
        return chambers.bulk_modulus(p1, self.par), chambers.bulk_modulus(p2, self.par)

    def spool_at(self, spool, u, t):
        """The spool states a time t after `spool` under the held command u."""
        return chambers.spool_at(spool, u, t, self.par)

    def valve(self, p1, p2, spool, u):
        """({Qv1, Qv2, u_spool, Q_leak, Q_relief1, Q_relief2}, net inflows, their conductances |dQ/dp|)."""
        f = chambers.flows([p1, p2], spool, u, self.par)
        flows = {"Qv1": f["Qv1"], "Qv2": f["Qv2"], "u_spool": f["x"], "Q_leak": f["Q_leak"],
                 "Q_relief1": f["Q_relief1"], "Q_relief2": f["Q_relief2"]}
        net = chambers.net_valve_inflows(f["Qv1"], f["Qv2"], f["leak1"], f["leak2"], f["Q_relief1"], f["Q_relief2"])
        return flows, net, chambers.net_inflow_conductances([p1, p2], spool, u, self.par)

    def fed(self, p1, p2, spool, u):
        """(P->1 open, P->2 open): the supply edges open at the spool's opening."""
        a_p1, _, a_p2, _ = valve.edge_areas(chambers.spool_opening(spool, u, self.par), self.par["overlap"])
        return a_p1 > 0.0, a_p2 > 0.0

    def supply_edges(self, p1, p2, flows, conductances):
        """(q_P1, q_1T, q_P2, q_2T), (P->1 fed, P->2 fed), (dq_P1/dp_s, dq_P2/dp_s) of the spool's edges."""
        x = flows["u_spool"]
        fed1, fed2, *slopes = chambers.supply_edges(x, p1, p2, self.par)
        return chambers.edge_flow_parts(x, p1, p2, self.par), (fed1, fed2), tuple(slopes)

    def rates(self, p, s, sd, spool, u):
        """([dp1/dt, dp2/dt], the spool states' rates)."""
        return chambers.chamber_rates(p, s, sd, spool, u, self.par), chambers.spool_rates(spool, u, self.par)

    def step(self, p1, p2, h, s, sd, spool, u, substeps, atol):
        """(p1, p2, substeps, spool) after h with s, s' held: the stiff balance by the W-method."""
        held = chambers.HeldBalance(s, sd, spool, u, self.par)
        p, sub, _ = stiff.integrate_stiff_fsal(held.rates, [p1, p2], h, [atol] * 2, held.linearization, substeps[0],
                                               held.project)
        return p[0], p[1], [sub, None], self.spool_at(spool, u, h)


def chamber_model(par, general):
    """The chambers of a cylinder with parameters par: the general balance where any effect beyond the paper
    is on (models.hydraulic_cylinder.effects), else the paper's eqs. 4-5."""
    return GeneralChambers(par) if general else PaperChambers(par)
