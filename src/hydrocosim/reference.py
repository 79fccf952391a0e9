"""The monolithic reference: the same physics core assembled into one ODE system and solved by
scipy's stiff Radau IIA method, from the same scenario file, writing the same column names for every
recorded variable it computes.

It is the yardstick of every coupling test: no communication step, no held inputs. Every built-in model is a
unit of the ODE: the Mechanism (its q, q'), the HydraulicCylinder (p1, p2 and, with spool dynamics, the spool
states; every effect beyond the paper), the JointPositionController (its integrals I[k], the conditional
integration in its continuous form), the ValveProgram and the JointTrajectory (functions of time) and the
HydraulicSupply (the fluid stored in its line, with the volumes and energies of its pump, relief valve and
consumers as quadratures). The connections are followed at every evaluation, so any number of Mechanisms,
cylinders on held joints, supplies and controllers fit. The integration stops at every kink of an input in
time (the valve programs' and trajectories' table points) and at every switch of a controller's conditional
integration (located as an event of the ODE), so that no step straddles a jump of the right-hand side.

What only a co-simulation has is left out: the interface-model inputs (Minv, qdd_free, K, D, dQdt, G) model
the other side across a step, which a monolithic model does not have; and the interface outputs (the
cylinders' dQ_dq, dQ_dqd, dQ_dt, dQs_dps, the supply's C_s and G_s) are not in its results. An external FMU
file's equations are unknown to it: such a scenario is refused.
"""
import copy
import time

import numpy as np
from scipy.integrate import solve_ivp

from .errors import InputError, SimulationError
from .models import hydraulic_cylinder as cylinder_model
from .models import mechanism as mechanism_model
from .models.valve_program import TABLE
from .physics import chambers, control, rod
from .physics import dynamics as dyn
from .physics import hydraulics as hyd
from .physics import kinematics as kin
from .physics import supply as sup
from .physics.programs import table_program, triangular_program
from .results import Results

METHODS = ("Radau", "BDF", "LSODA", "RK45", "RK23", "DOP853")  # solve_ivp's; the stiff ones first
# state blocks, in this order in x: the links, the chamber pressures, the spools, the controllers' integrals, the
# supplies' stored volumes and quadratures
LINKS, PRESSURES, SPOOLS, INTEGRALS, SUPPLIES = range(5)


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


def chain_of(inst):
    """The dyn.Chain and gravity of a Mechanism instance (as its FMU builds them)."""
    return mechanism_model.chain(inst.values(), inst.size)


def program_of(inst):
    """(u(t) per channel as functions, the times where u has a kink)."""
    p, n = inst.parameter, inst.size
    signs = [p(f"sign[{k}]") for k in range(1, n + 1)]
    if int(p("program")) == TABLE:
        times, tables = table_of(inst, "table_u")
        return [lambda t, s=s, v=v: s * table_program(t, times, v) for s, v in zip(signs, tables)], times
    amp, tau = p("U"), p("tau")
    return [lambda t, s=s: s * triangular_program(t, amp, tau) for s in signs], [0.5 * tau, tau]


def table_of(inst, values):
    """(times, per channel the values) of a time table's table_n points used (as its FMU derives them)."""
    p, m = inst.parameter, int(inst.parameter("table_n"))
    times = [p(f"table_t[{i}]") for i in range(1, m + 1)]
    return times, [[p(f"{values}[{k},{i}]") for i in range(1, m + 1)] for k in range(1, inst.size + 1)]


class Unit:
    """One instance as a part of the ODE: its blocks of states in x, its inputs through the connections, the
    values the others and its rates need (core), its outputs (as its FMU computes them) and its rates."""
    model = None
    blocks = ()  # (block, number of states) of this unit

    def __init__(self, inst):
        self.inst, self.name = inst, inst.name
        self.breaks = []  # times where an output has a kink
        self.offset = {}  # block -> index of its first state in x
        self.state_index = {}  # output variable -> index in x, for outputs that are states

    def placed(self):
        """Called once the blocks have their places in x."""

    def initial(self, signals):
        """The initial values of the unit's states, block by block ({block: [values]}); signals: an Evaluation
        at the start with the states of every unit that needs none (None when those are being found)."""
        return {}

    def tolerances(self, rtol):
        return {}

    def core(self, ev):
        return {}

    def outputs(self, ev):
        return dict(ev.core(self))

    def rates(self, ev):
        """{block: [d/dt of its states]}."""
        return {}


class ValveProgramUnit(Unit):
    """ValveProgram: u[k](t), the triangular program or a table."""
    model = "ValveProgram"

    def __init__(self, inst):
        super().__init__(inst)
        self.funcs, self.breaks = program_of(inst)

    def core(self, ev):
        return {f"u[{k + 1}]": f(ev.t) for k, f in enumerate(self.funcs)}


class TrajectoryUnit(Unit):
    """JointTrajectory: q_ref[k](t) and qd_ref[k](t) through its table (control.trajectory)."""
    model = "JointTrajectory"

    def __init__(self, inst):
        super().__init__(inst)
        self.times, self.tables = table_of(inst, "table_q")
        self.interpolation = inst.parameter("interpolation")
        self.breaks = list(self.times)

    def core(self, ev):
        out = {}
        for k, values in enumerate(self.tables, start=1):
            out[f"q_ref[{k}]"], out[f"qd_ref[{k}]"] = control.trajectory(ev.t, self.times, values, self.interpolation)
        return out


INTEGRATE, HOLD, SLIDE = "integrate", "hold", "slide"  # what a controller channel's integral does in a region


class ControllerUnit(Unit):
    """JointPositionController: u[k] = clamp(sign (Kp e + Ki I + Kd ed + Kff qd_ref), u_max) of the inputs as
    they are at t, dI[k]/dt = control.integral_rate (the FMU's integrate_error in its continuous form).

    integral_rate jumps between e and 0 where v meets +-u_max or e changes sign. So that no integration step
    straddles a jump, each channel has a region, fixed between switches that are located as events of the ODE:
    (side, what I does) with side 0 within the limits, +1 at or above u_max, -1 at or below -u_max; I integrates,
    holds (where integral_rate is 0) or slides: where holding would take v back inside and integrating push it
    out again, the limit holds v (Filippov: I' = alpha e, 0 <= alpha <= 1, keeps v' = 0). Holding and
    integrating are apart by a hysteresis of HYSTERESIS u_max in v and E_HYSTERESIS in e. A channel whose switches
    still pile up takes integral_rate as it is, unlocated, until the next break point."""
    model = "JointPositionController"
    HYSTERESIS, E_HYSTERESIS = 1e-9, 1e-10
    PILE_UP = (8, 1e-6)  # so many switches of a channel within so many seconds
    DRIFT_STEP = 1e-5  # s: the central difference of v along the flow (while sliding and to decide a region)
    SLIDE_RELAXATION = 1e-3  # s: the time constant that keeps a sliding v on its limit

    def __init__(self, inst):
        super().__init__(inst)
        p, n = inst.parameter, inst.size
        self.blocks = ((INTEGRALS, n),)
        self.gains = [tuple(p(f"{g}[{k}]") for g in ("Kp", "Ki", "Kd", "Kff", "sign")) for k in range(1, n + 1)]
        self.u_max = [p(f"u_max[{k}]") for k in range(1, n + 1)]
        self.regions = [None] * n  # (side, INTEGRATE | HOLD | SLIDE) per channel; None: integral_rate unlocated
        self.recent = [[] for _ in range(n)]  # the times of each channel's latest switches

    def placed(self):
        i = self.offset[INTEGRALS]
        self.state_index = {f"I[{k + 1}]": i + k for k in range(self.inst.size)}

    def initial(self, signals):
        return {INTEGRALS: [self.inst.parameter(f"I0[{k}]") for k in range(1, self.inst.size + 1)]}

    def tolerances(self, rtol):
        return {INTEGRALS: [rtol] * self.inst.size}  # rad.s, as the joint angles

    def core(self, ev):
        out, errors, demands = {}, [], []
        i = self.offset[INTEGRALS]
        for k, (kp, ki, kd, kff, sign) in enumerate(self.gains, start=1):
            qd_ref = ev.input(self, f"qd_ref[{k}]")
            e = ev.input(self, f"q_ref[{k}]") - ev.input(self, f"q[{k}]")
            v = control.pid_demand(e, ev.x[i + k - 1], qd_ref - ev.input(self, f"qd[{k}]"), qd_ref, kp, ki, kd, kff,
                                   sign)
            out[f"u[{k}]"] = control.clamp(v, self.u_max[k - 1])
            errors.append(e)
            demands.append(v)
        out["_e"], out["_v"] = errors, demands
        return out

    def outputs(self, ev):
        c = ev.core(self)
        out = {f"u[{k}]": c[f"u[{k}]"] for k in range(1, self.inst.size + 1)}
        out.update({var: ev.x[i] for var, i in self.state_index.items()})
        return out

    def rates(self, ev):
        """I' per channel; a sliding channel's is filled in by slide_rates, once every other rate is known."""
        c, rates = ev.core(self), []
        for e, v, u_max, g, region in zip(c["_e"], c["_v"], self.u_max, self.gains, self.regions):
            if region is None:
                rates.append(control.integral_rate(e, v, u_max, g[4]))
            else:
                rates.append(e if region[1] == INTEGRATE else 0.0)
        return {INTEGRALS: rates}

    # -- the switches of the conditional integration -----------------------------------------------------------
    def sliding(self):
        return any(r is not None and r[1] == SLIDE for r in self.regions)

    def limits(self, model, t, x, f, k, side):
        """(A, B): side times v' of channel k with I held and with I integrating (f: x' with I' = 0 for k)."""
        step = self.DRIFT_STEP
        c0 = Evaluation(model, t, x).core(self)
        ahead, behind = Evaluation(model, t + step, x + step * f), Evaluation(model, t - step, x - step * f)
        a = (ahead.core(self)["_v"][k] - behind.core(self)["_v"][k]) / (2.0 * step)
        ki, sign = self.gains[k][1], self.gains[k][4]
        return side * a, side * (a + sign * ki * c0["_e"][k]), c0

    def flow(self, model, t, x, k):
        f = model.rhs(t, x)
        f[self.offset[INTEGRALS] + k] = 0.0
        return f

    def slide_rates(self, model, t, x, f):
        """I' of the sliding channels into f: alpha e that keeps v' = 0, and a pull back onto the limit."""
        for k, region in enumerate(self.regions):
            if region is None or region[1] != SLIDE:
                continue
            side, (_, ki, _, _, sign) = region[0], self.gains[k]
            hold, integrate, c = self.limits(model, t, x, f, k, side)
            alpha = min(1.0, max(0.0, hold / (hold - integrate))) if integrate != hold else 0.0
            v = c["_v"][k]
            f[self.offset[INTEGRALS] + k] = alpha * c["_e"][k] + (side * self.u_max[k] - v) / (
                sign * ki * self.SLIDE_RELAXATION)

    def decide(self, model, t, x, k, side, leaving=False):
        """The region of channel k with v at its limit `side` (leaving: from holding, just within it): holding
        where integral_rate is 0 and v stays out with I held; sliding where held v would go back in and
        integrating push it out; else integrating."""
        e, (u_max, sign) = Evaluation(model, t, x).core(self)["_e"][k], (self.u_max[k], self.gains[k][4])
        if not (e != 0.0 and control.integral_rate(e, side * u_max, u_max, sign) == 0.0):
            return (0, INTEGRATE) if leaving else (side, INTEGRATE)
        hold, integrate, _ = self.limits(model, t, x, self.flow(model, t, x, k), k, side)
        if hold >= 0.0 and not leaving:
            return side, HOLD
        return (side, SLIDE) if hold < 0.0 < integrate else (0, INTEGRATE)

    def start(self, model, t, x, unlocated_only=False):
        """Each channel's region from the state (at the start, and at a break point for the unlocated ones)."""
        c = Evaluation(model, t, x).core(self)
        for k, (v, u_max) in enumerate(zip(c["_v"], self.u_max)):
            if not unlocated_only or self.regions[k] is None:
                side = 1 if v >= u_max else -1 if v <= -u_max else 0
                self.regions[k] = self.decide(model, t, x, k, side) if side else (0, INTEGRATE)
                self.recent[k] = []

    def switches(self):
        """The armed switches: (channel, what, level, direction, what follows) of each located channel; what is
        "v" (v - level), "e" (sign e - level), "hold" or "integrate" (side x v' so; level 0); what follows is a
        region, or ("enter" | "leave", side): decided there."""
        out = []
        for k, region in enumerate(self.regions):
            if region is None:
                continue
            (side, does), u, h = region, self.u_max[k], self.HYSTERESIS * self.u_max[k]
            if side == 0:
                out += [(k, "v", u, 1, ("enter", 1)), (k, "v", -u, -1, ("enter", -1))]
            elif does == HOLD:
                out += [(k, "v", side * (u - h), -side, ("leave", side)),
                        (k, "e", -side * self.E_HYSTERESIS, -side, (side, INTEGRATE))]
            elif does == INTEGRATE:
                out += [(k, "v", side * u, -side, (0, INTEGRATE)), (k, "e", 0.0, side, ("enter", side))]
            else:
                out += [(k, "hold", 0.0, 1, (side, HOLD)), (k, "integrate", 0.0, -1, (0, INTEGRATE))]
        return out

    def switch_value(self, model, t, y, k, what, level):
        if what in ("hold", "integrate"):
            hold, integrate, _ = self.limits(model, t, y, self.flow(model, t, y, k), k, self.regions[k][0])
            return hold if what == "hold" else integrate
        c = Evaluation(model, t, y).core(self)
        return (c["_v"][k] if what == "v" else self.gains[k][4] * c["_e"][k]) - level

    def switched(self, model, t, x, k, follows):
        """The switch of channel k at t took place: its new region (unlocated if switches pile up)."""
        if follows[0] in ("enter", "leave"):
            follows = self.decide(model, t, x, k, follows[1], leaving=follows[0] == "leave")
        self.regions[k] = follows
        count, window = self.PILE_UP
        self.recent[k] = (self.recent[k] + [t])[-count:]
        if len(self.recent[k]) == count and t - self.recent[k][0] < window:
            self.regions[k] = None


class MechanismUnit(Unit):
    """Mechanism: q, q' of its chain under the generalized forces Q[k] (eq. 7)."""
    model = "Mechanism"

    def __init__(self, inst):
        super().__init__(inst)
        self.chain, self.gravity = chain_of(inst)
        self.n = self.chain.n
        self.blocks = ((LINKS, 2 * self.n),)

    def placed(self):
        i, n = self.offset[LINKS], self.n
        self.state_index = {f"q[{k + 1}]": i + k for k in range(n)} | {f"qd[{k + 1}]": i + n + k for k in range(n)}

    def initial(self, signals):
        p, n = self.inst.parameter, self.n
        return {LINKS: [p(f"q0[{k}]") for k in range(1, n + 1)] + [p(f"qd0[{k}]") for k in range(1, n + 1)]}

    def tolerances(self, rtol):
        return {LINKS: [rtol] * (2 * self.n)}  # rad and rad/s

    def core(self, ev):
        i, n = self.offset[LINKS], self.n
        return {"q": list(ev.x[i:i + n]), "qd": list(ev.x[i + n:i + 2 * n]),
                "tau": [ev.input(self, f"Q[{k}]") for k in range(1, n + 1)]}

    def outputs(self, ev):
        """The Mechanism's outputs at (q, qd) under the torques tau, as its FMU computes them."""
        c, n, out = ev.core(self), self.n, {}
        q, qd, tau = c["q"], c["qd"], c["tau"]
        qdd, compliance = dyn.forward_dynamics_and_compliance(self.chain, q, qd, tau, self.gravity)
        for k in range(n):
            out[f"q[{k + 1}]"], out[f"qd[{k + 1}]"], out[f"qdd[{k + 1}]"] = q[k], qd[k], qdd[k]
            out[f"Minv[{k + 1}]"] = compliance[k]
            out[f"qdd_free[{k + 1}]"] = qdd[k] - compliance[k] * tau[k]
        position, rotation = dyn.tip_pose(self.chain, q)
        for j, (v, angle) in enumerate(zip(position, kin.matrix_rpy(rotation))):
            out[f"p_tip[{j + 1}]"], out[f"rpy_tip[{j + 1}]"] = v, angle
        out["E_kin"] = dyn.kinetic_energy(self.chain, q, qd)
        return out

    def rates(self, ev):
        c = ev.core(self)
        return {LINKS: c["qd"] + dyn.forward_dynamics(self.chain, c["q"], c["qd"], c["tau"], self.gravity)}


class CylinderUnit(Unit):
    """HydraulicCylinder: p1, p2 by eqs. 4-5 (the paper's model) or the general balance of physics.chambers
    (with the spool states when it has dynamics); the rod force with its end stops and friction (physics.rod)."""
    model = "HydraulicCylinder"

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


class SupplyUnit(Unit):
    """HydraulicSupply: the fluid stored in its line S (physics.supply, eq. S9), its pressure p_s(S), and the
    volumes and gauge energies of its pump, relief valve and consumers as quadratures of the same flows."""
    model = "HydraulicSupply"

    def __init__(self, inst):
        super().__init__(inst)
        self.par = inst.values()
        self.blocks = ((SUPPLIES, len(sup.STATE)),)

    def placed(self):
        i = self.offset[SUPPLIES]
        self.state_index = {("V_stored" if name == "S" else name): i + j for j, name in enumerate(sup.STATE)}

    def initial(self, signals):
        return {SUPPLIES: [0.0] * len(sup.STATE)}

    def tolerances(self, rtol):
        """rtol x p_relief in pressure: the volumes at the line's compliance, the energies at p_relief."""
        scale = rtol * self.par["p_relief"] * self.par["V_line"] / self.par["E"]
        return {SUPPLIES: [scale] * 4 + [scale * self.par["p_relief"]] * 3}

    def core(self, ev):
        return {"p_s": sup.pressure_of_volume(ev.x[self.offset[SUPPLIES]], self.par)}

    def load(self, ev):
        return max([self.par["p_tank"]] + [ev.input(self, f"p_LS[{k}]") for k in range(1, self.inst.size + 1)])

    def flows(self, ev):
        """(p_s, eps, Q_pump, Q_relief, Q_consumers) at the state and the consumers' flows."""
        p = ev.core(self)["p_s"]
        eps, qp, qr = sup.flows(p, self.par, self.load(ev))
        return p, eps, qp, qr, sum(ev.input(self, f"Q[{k}]") for k in range(1, self.inst.size + 1))

    def rates(self, ev):
        p, _, qp, qr, qc = self.flows(ev)
        dp = p - self.par["p_tank"]
        return {SUPPLIES: [qp - qr - qc, qp, qr, qc, dp * qp, dp * qr, dp * qc]}

    def outputs(self, ev):
        p, eps, qp, qr, qc = self.flows(ev)
        out = {"p_s": p, "eps": eps, "Q_pump": qp, "Q_relief": qr, "Q_consumers": qc,
               "P_pump": (p - self.par["p_tank"]) * qp, "E_stored": sup.stored_energy(p, self.par)}
        out.update({var: ev.x[i] for var, i in self.state_index.items()})
        return out


UNIT_CLASSES = {cls.model: cls for cls in (MechanismUnit, CylinderUnit, ValveProgramUnit, TrajectoryUnit,
                                           ControllerUnit, SupplyUnit)}


class Evaluation:
    """The scenario's signals at one (t, x): each unit's core computed once, when first asked for, through the
    connections (an output that is a state is read from x directly)."""

    def __init__(self, model, t, x):
        self.model, self.t, self.x = model, t, x
        self.cores, self.full = {}, {}

    def core(self, unit):
        c = self.cores.get(unit.name)
        if c is None:
            if unit.name in self.cores:
                raise InputError(f"{self.model.path}: reference: an algebraic loop through {unit.name}")
            self.cores[unit.name] = None
            c = self.cores[unit.name] = unit.core(self)
        return c

    def output(self, unit, var):
        i = unit.state_index.get(var)
        if i is not None:
            return self.x[i]
        c = self.core(unit)
        if var in c:
            return c[var]
        if unit.name not in self.full:
            self.full[unit.name] = unit.outputs(self)
        return self.full[unit.name][var]

    def input(self, unit, var):
        """The value of an input: its connection's source, or its fixed value."""
        src = self.model.feeds[unit.name].get(var)
        return self.model.fixed[unit.name][var] if src is None else self.output(src[0], src[1])


class MonolithicModel:
    """Every instance of the scenario as one ODE x' = f(t, x): x = (q, q' of every Mechanism; p1, p2 of every
    cylinder; the spool states; the controllers' integrals; each supply's stored volume and quadratures), each
    unit's states in the order of the scenario."""

    def __init__(self, scenario):
        self.scenario, self.path = scenario, scenario.path
        self.units = {name: self._unit(inst) for name, inst in scenario.instances.items()}
        self.feeds = {name: {} for name in self.units}
        across = {(inst.name, p.var(role)) for inst in scenario.instances.values() for p in inst.ports
                  for role in p.interface_roles()}
        for c in scenario.connections:
            if c.dst not in across:  # the interface models model a step, which this model does not have
                self.feeds[c.dst[0]][c.dst[1]] = (self.units[c.src[0]], c.src[1])
        self.fixed = {name: inst.values() for name, inst in scenario.instances.items()}
        self.breaks = {b for unit in self.units.values() for b in unit.breaks}
        self.order = self._place()
        self.controllers = [unit for unit in self.units.values() if isinstance(unit, ControllerUnit)]
        self.switch_count = 0  # the controllers' switches located so far

    def _unit(self, inst):
        if inst.model is None:
            raise InputError(f"{self.path}: instances.{inst.name}: an external FMU file ({inst.fmu_path.name}) cannot "
                             f"be part of the monolithic reference: its equations are not known to it")
        if inst.model not in UNIT_CLASSES:
            raise InputError(f"{self.path}: instances.{inst.name}: model {inst.model} has no monolithic form")
        return UNIT_CLASSES[inst.model](inst)

    def _place(self):
        """Give every unit's blocks their places in x: block by block, within a block in scenario order."""
        slots = sorted(((block, j, unit, size) for j, unit in enumerate(self.units.values())
                        for block, size in unit.blocks), key=lambda s: (s[0], s[1]))
        offset, order = 0, []
        for block, _, unit, size in slots:
            unit.offset[block] = offset
            order.append((unit, block, offset, size))
            offset += size
        self.size = offset
        for unit in self.units.values():
            unit.placed()
        return order

    def _gather(self, per_unit):
        x = np.zeros(self.size)
        for unit, block, offset, size in self.order:
            if size:
                x[offset:offset + size] = per_unit[unit.name][block]
        return x

    def initial_state(self):
        x = self._gather({name: unit.initial(None) for name, unit in self.units.items()})
        signals = Evaluation(self, self.scenario.settings.start_time, x)  # the spools start at their command
        return self._gather({name: unit.initial(signals) for name, unit in self.units.items()})

    def rhs(self, t, x):
        """x' = f(t, x): eq. 7 for the links, eqs. 4-5 or the general balance for the chambers, the spools and
        the controllers' integrals, coupled through the connections (Q = N s', q, qd, u)."""
        ev = Evaluation(self, t, x)
        f = self._gather({name: unit.rates(ev) for name, unit in self.units.items()})
        for unit in self.controllers:
            if unit.sliding():
                unit.slide_rates(self, t, x, f)
        return f

    def outputs(self, t, x):
        """Every output variable of every instance, by '<instance>.<variable>', at state x."""
        ev = Evaluation(self, t, x)
        out = {}
        for name, unit in self.units.items():
            out.update({f"{name}.{var}": value for var, value in unit.outputs(ev).items()})
        return out

    def tolerances(self, rtol):
        """Absolute tolerances: rtol in rad and rad/s for the links, rtol x p_supply for the pressures, ..."""
        return self._gather({name: unit.tolerances(rtol) for name, unit in self.units.items()})


def _switch_events(model):
    """The armed switches of every controller as solve_ivp events (terminal: the integration stops there)."""
    events, armed = [], []
    for unit in model.controllers:
        for k, what, level, direction, region in unit.switches():
            def event(t, y, unit=unit, k=k, what=what, level=level):
                return unit.switch_value(model, t, y, k, what, level)
            event.terminal, event.direction = True, direction
            events.append(event)
            armed.append((unit, k, region))
    return events, armed


def _piece(fun, a, b, x, rtol, atol, method, model):
    """Integrate from a towards b until a controller switches: (solution, its end, the state there, nfev)."""
    events, armed = _switch_events(model) if model.controllers else (None, None)
    sol = solve_ivp(fun, (a, b), x, method=method, rtol=rtol, atol=atol, dense_output=True, events=events or None)
    if not sol.success:
        raise SimulationError(f"{model.path}: reference: the solver failed on [{a:g}, {b:g}] s ({method}): "
                              f"{sol.message}")
    if sol.status == 1:  # a switch: the regions change there
        fired = next(i for i, found in enumerate(sol.t_events) if len(found))
        unit, k, region = armed[fired]
        unit.switched(model, sol.t[-1], sol.y[:, -1], k, region)
        model.switch_count += 1
    return sol, sol.t[-1], sol.y[:, -1], sol.nfev


def _solve(model, cuts, x, times, rtol, method, progress):
    """The states at `times`, integrating from cut to cut (the kinks of the inputs) and from switch to switch of
    the controllers' conditional integration; (states, nfev)."""
    atol = model.tolerances(rtol)
    states = np.empty((len(times), len(x)))
    span, start, reached = cuts[-1] - cuts[0], cuts[0], [cuts[0]]

    def told(t, y):  # the right-hand side, telling progress how far the solver has come
        if t > reached[0]:
            reached[0] = t
            progress(min(t, cuts[-1]) - start, span)
        return model.rhs(t, y)
    fun = model.rhs if progress is None else told
    nfev = 0
    for a, b in zip(cuts[:-1], cuts[1:]):
        for unit in model.controllers:
            unit.start(model, a, x, unlocated_only=a > cuts[0])
        t = a
        while t < b:
            sol, end, x, count = _piece(fun, t, b, x, rtol, atol, method, model)
            nfev += count
            mask = (times >= t) & (times <= end)
            if mask.any():
                states[mask] = sol.sol(times[mask]).T
            t = end
    return states, nfev


def solve_reference(scenario, rtol=None, method=None, times=None, progress=None):
    """Solve the scenario monolithically; results on the co-simulation's time grid unless times given.
    progress(done, total) is told how far in simulated time the solver has come."""
    model = MonolithicModel(scenario)
    st = scenario.settings
    rtol = rtol or scenario.reference.get("rtol", 1e-10)
    method = method or scenario.reference.get("method", "Radau")
    if method not in METHODS:
        raise InputError(f"{scenario.path}: reference.method: must be one of {', '.join(METHODS)} (scipy's "
                         f"solve_ivp), got {method!r}")
    if times is None:
        n_steps = max(1, int(np.ceil((st.stop_time - st.start_time) / st.step - 1e-9)))
        times = np.minimum(st.start_time + st.step * np.arange(n_steps + 1), st.stop_time)
    times = np.asarray(times, dtype=float)
    cuts = sorted({st.start_time, st.stop_time} | {b for b in model.breaks if st.start_time < b < st.stop_time})
    wall0 = time.perf_counter()
    try:
        states, nfev = _solve(model, cuts, model.initial_state(), times, rtol, method, progress)
    except (ArithmeticError, ValueError) as error:  # hinges that coincide, a singular mass matrix, ...
        raise SimulationError(f"{scenario.path}: reference: {error}") from None
    wall = time.perf_counter() - wall0
    computed = model.outputs(times[0], states[0])
    names = [f"{i}.{v}" for i, v in scenario.record if f"{i}.{v}" in computed]
    values = np.empty((len(times), len(names)))
    for r, (t, xs) in enumerate(zip(times, states)):
        out = model.outputs(t, xs)
        values[r] = [out[name] for name in names]
    return Results(times, names, values, {"wall_time": wall, "nfev": nfev, "rtol": rtol, "method": method,
                                          "switches": model.switch_count})
