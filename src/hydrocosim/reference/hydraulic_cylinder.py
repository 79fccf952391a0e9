"""HydraulicCylinder as a unit of the monolithic reference: p1, p2 and the spool states."""
import copy

from ..models import hydraulic_cylinder as cylinder_model
from ..physics import chambers, rod
from ..physics import hydraulics as hyd
from ..physics import kinematics as kin
from ..physics import supply as sup
from .assembly import PRESSURES, SPOOLS, Unit


class CylinderParameters:
    """The parameters of one cylinder as attributes, with its geometry (as its FMU derives them)."""

    def __init__(self, inst):
        p = inst.values()
        for name in ("d", "F1", "F2", "V1", "V2", "mu", "E", "rho", "p_supply", "p_tank", "p1_0", "p2_0"):
            setattr(self, name, p[name])
        self.a, self.L, self.b, _, self.C = cylinder_model.geometry(p)

    def with_supply(self, ps):
        """These parameters with the supply pressure ps in place of p_supply (a copy)."""
        other = copy.copy(self)
        other.p_supply = ps
        return other

    def kinematics(self, q):
        return kin.cylinder_kinematics(q, self.a, self.L, self.b, self.d, self.C)


class CylinderUnit(Unit):
    """HydraulicCylinder: p1, p2 by eqs. 4-5 (the paper's model) or the general balance of physics.chambers
    (with the spool states when it has dynamics); the rod force with its end stops and friction (physics.rod)."""

    def __init__(self, inst):
        super().__init__(inst)
        self.par, self.values = CylinderParameters(inst), inst.values()
        self.rod_effects, self.general = cylinder_model.effects(self.values)
        self.n_spool = chambers.spool_states(self.values) if self.general else 0
        self.blocks = ((PRESSURES, 2), (SPOOLS, self.n_spool))

    def placed(self):
        i = self.offset[PRESSURES]
        self.state_index = {"p1": i, "p2": i + 1}

    def initial(self, signals):
        """p1_0, p2_0; the spool at the command it starts with (as the FMU: its input u at the start)."""
        u = 0.0 if signals is None else signals.input(self, "u")
        return {PRESSURES: [self.par.p1_0, self.par.p2_0], SPOOLS: [u, 0.0][:self.n_spool]}

    def tolerances(self, rtol):
        """rtol x p_supply for the pressures; rtol x u_rated (the nominal opening) for the spool."""
        u_ref = self.values["u_rated"]
        return {PRESSURES: [rtol * self.par.p_supply] * 2,
                SPOOLS: [rtol * u_ref, rtol * u_ref * self.values["omega_valve"]][:self.n_spool]}

    def rod_forces(self, s, sd):
        """(N_stop, N_fric) on the rod."""
        v = self.values
        n_stop = rod.end_stop_force(s, sd, v["s_min"], v["s_max"], v["k_stop"], v["c_stop"]) if v["end_stops"] else 0.0
        return n_stop, rod.friction_force(sd, v["b_visc"], v["F_coulomb"], v["F_static"], v["v_stribeck"], v["v_slip"])

    def core(self, ev):
        par, i = self.par, self.offset[PRESSURES]
        qd = ev.input(self, "qd")
        s, sp = par.kinematics(ev.input(self, "q"))
        p1, p2 = ev.x[i], ev.x[i + 1]
        n = kin.rod_force(p1, p2, par.F1, par.F2)
        n_stop, n_fric = self.rod_forces(s, sp * qd) if self.rod_effects else (0.0, 0.0)
        if self.rod_effects:
            n = n + n_stop - n_fric
        return {"Q": kin.generalized_force(n, sp), "N": n, "p1": p1, "p2": p2, "s": s, "sd": sp * qd, "s_prime": sp,
                "N_stop": n_stop, "N_fric": n_fric}

    def spool(self, ev):
        i = self.offset.get(SPOOLS, 0)
        return list(ev.x[i:i + self.n_spool])

    def supplied(self, ev):
        """(CylinderParameters, parameter mapping) with the supply pressure in force: the input p_s where a supply
        is connected (> 0), else the parameter p_supply (then the instance's own, as they are)."""
        ps = ev.input(self, "p_s")
        if not ps > 0.0 or ps == self.par.p_supply:
            return self.par, self.values
        return self.par.with_supply(ps), dict(self.values, p_supply=ps)

    def rates(self, ev):
        c, u = ev.core(self), ev.input(self, "u")
        par, values = self.supplied(ev)
        if not self.general:
            return {PRESSURES: list(hyd.pressure_rates(c["p1"], c["p2"], c["s"], c["sd"], u, par))}
        spool = self.spool(ev)
        return {PRESSURES: chambers.chamber_rates([c["p1"], c["p2"]], c["s"], c["sd"], spool, u, values),
                SPOOLS: chambers.spool_rates(spool, u, values)}

    def outputs(self, ev):
        out, u = dict(ev.core(self)), ev.input(self, "u")
        par, values = self.supplied(ev)
        p1, p2 = out["p1"], out["p2"]
        if self.general:
            f = chambers.flows([p1, p2], self.spool(ev), u, values)
            out["vol1"], out["vol2"] = chambers.volumes(out["s"], values)
            out.update({name: f[key] for name, key in (("Qv1", "Qv1"), ("Qv2", "Qv2"), ("u_spool", "x"),
                        ("Q_leak", "Q_leak"), ("Q_relief1", "Q_relief1"), ("Q_relief2", "Q_relief2"))})
            edges = chambers.edge_flow_parts(f["x"], p1, p2, values)
            fed = chambers.supply_edges(f["x"], p1, p2, values)[:2]
        else:
            out["vol1"], out["vol2"] = hyd.chamber_volumes(out["s"], par.V1, par.V2, par.F1, par.F2)
            out["Qv1"], out["Qv2"] = hyd.valve_flows(u, p1, p2, par.p_supply, par.p_tank, par.mu, par.rho)
            out.update({"u_spool": u, "Q_leak": 0.0, "Q_relief1": 0.0, "Q_relief2": 0.0})  # an instantaneous valve
            edges, fed = sup.paper_edge_flows(u, out["Qv1"], out["Qv2"]), (u > 0.0, u < 0.0)
        names = ("Q_supply", "Q_tank", "P_loss_P1", "P_loss_1T", "P_loss_P2", "P_loss_2T")
        out.update(zip(names, sup.port_outputs(*edges, p1, p2, par.p_supply, par.p_tank)))
        out["p_LS"] = sup.load_pressure(*fed, p1, p2, par.p_tank)
        return out


UNIT = CylinderUnit
