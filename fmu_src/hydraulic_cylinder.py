"""HydraulicCylinder FMU: one valve-controlled cylinder G_k turning joint k (paper eqs. 1-6).

Over a step the chamber pressures follow eqs. 4-5 with the held joint angle and rate (solved exactly:
physics.hydraulics.chamber_step_exact). Switching on any effect beyond the paper (end stops, friction,
leakage, relief, cavitation, air, hoses, valve transition, spool dynamics, overlap, rated flow) moves
the chambers to the general balance of physics.chambers, integrated by an adaptive Rosenbrock W-method
(ode23s). The outputs dQ_dq, dQ_dqd, dQ_dt describe how Q would change across a step, for a Mechanism that
models its actuators across a step (inputs K, D, dQdt).
"""
import math

from hydrocosim_fmu_common import Slave
from hydrocosim_fmu_core.models import MODELS, hydraulic_cylinder
from hydrocosim_fmu_core.physics import hydraulics as hyd
from hydrocosim_fmu_core.physics import kinematics as kin
from hydrocosim_fmu_core.physics import rod
from hydrocosim_fmu_core.physics import supply as sup

# the valve's flows and the interface Jacobian ("flow"); the supply and tank ports, read only where a supply is
# connected ("port"); the rest, what a joint needs of its cylinder, is "force"
FLOW = ("Q_leak", "Q_relief1", "Q_relief2", "Qv1", "Qv2", "u_spool", "dQ_dq", "dQ_dqd", "dQ_dt")
PORT = tuple(var.name for var in hydraulic_cylinder.supply_port_variables() if var.causality == "output")
PREREQUISITES = {"force": (), "flow": ("force",), "port": ("force", "flow")}  # what each group is computed from
OUTPUT_GROUPS = {var.name: "flow" if var.name in FLOW else "port" if var.name in PORT else "force"
                 for var in MODELS["HydraulicCylinder"].declare() if var.causality == "output"}


def substep_count(omega, h):
    """The joint model's Stormer-Verlet substeps over h for a spring of angular frequency omega: omega dt <= 0.05."""
    return max(1, math.ceil(omega * h / 0.05))


def within_reach(stops, s, travel):
    """Whether rod position s is within `travel` of an end stop (s_min, s_max), or past one."""
    return not stops[0] + travel < s < stops[1] - travel


class HydraulicCylinder(Slave):
    author = "hydrocosim"
    description = ("Valve-controlled hydraulic cylinder driving a revolute joint: chamber flow balance "
                   "(eqs. 4-5) and generalized force Q = N s' (eqs. 2, 3, 6), Bagautdinov et al. 2014")
    spec = MODELS["HydraulicCylinder"]
    p1 = p2 = predicted = at = port_terms = None  # the state, until initial_state; at: (s, s', s'', dN/ds,
    # dN/dsd) of the force outputs; port_terms: what the port outputs take of the flow outputs
    spool, substeps, last_step = (), (None, None), 0.0
    state_attributes = ("time", "initialized", "p1", "p2", "spool", "substeps", "last_step", "predicted", "written",
                        "problems")

    def derive(self):
        """What follows from the parameters: the geometry and which effects beyond the paper are on."""
        self.geometry = hydraulic_cylinder.geometry(self.v)
        self.rod_effects = hydraulic_cylinder.effects(self.v)[0]
        self.chambers = hydraulic_cylinder.chamber_model(self.v)  # the paper's eqs. 4-5 or the general balance
        self.kin_memo = None
        a, L, b, d, c = self.geometry
        self.arm = kin.joint_frame_arm(a, L, c)

    def initial_state(self):
        self.derive()
        v = self.v
        self.p1, self.p2 = float(v["p1_0"]), float(v["p2_0"])
        self.spool = [float(v["u"]), 0.0][:self.chambers.n_spool]  # spool states (opening, its rate)
        self.substeps = [None, None]  # each chamber integrator's next substep
        self.last_step = 0.0
        self.predicted = None  # [vol1, vol2, q, qd] at the step end as the joint model predicted them
        self.dirty = True

    def configuration_problem(self):
        """Why the cylinder has no valid configuration at its joint angle (hinges, chamber volumes; at the start
        also the stroke), or None."""
        problem = hydraulic_cylinder.configuration_problem(self.v, self.joint()[0], initial=not self.initialized)
        return problem[1] if problem else None

    def joint(self):
        """(q, qd): the inputs, or after a joint-model step, until they are set, the predicted ones."""
        if self.predicted is not None and "q" not in self.written:
            return self.predicted[2], self.predicted[3]
        return self.v["q"], self.v["qd"]

    def kinematics(self, q):
        """(s, s', s'') at joint angle q; kept for the angle last asked about (a step and its outputs ask
        four times)."""
        memo = self.kin_memo
        if memo is None or memo[0] != q:
            memo = self.kin_memo = (q, kin.stroke_kinematics(q, self.arm, self.geometry[2], self.geometry[3]))
        return memo[1]

    output_groups = OUTPUT_GROUPS

    def compute_group(self, group):
        """A group's outputs, with the groups it is computed from (force, then flow, then port) where due."""
        for needed in PREREQUISITES[group]:
            if needed not in self.fresh:
                self.compute_group(needed)
                self.fresh.append(needed)
        if group == "force":
            self.force_outputs()
        elif group == "flow":
            self.flow_outputs()
        else:
            self.supply_port_outputs(*self.port_terms)

    def force_outputs(self):
        """The rod's position and force, the chamber pressures and volumes (eqs. 2, 3, 6)."""
        v = self.v
        q, qd = self.joint()
        try:
            s, sp, spp = self.kinematics(q)
        except ValueError:  # hinges coincide at this q: no force direction; doStep refuses such a q
            s, sp, spp = -v["d"], 0.0, 0.0
        p1, p2 = self.pressures(s)
        v["s"], v["s_prime"], v["sd"] = s, sp, sp * qd
        v["p1"], v["p2"] = p1, p2
        n = kin.rod_force(p1, p2, v["F1"], v["F2"])
        if self.rod_effects:
            n_stop, n_fric, k_rod, c_rod = self.rod_forces(s, sp * qd, sp)
            n = n + n_stop - n_fric
            if v["A_bal"]:
                try:
                    n_bal, k_bal = hydraulic_cylinder.balancing(v, s)
                except ValueError:  # the gas spent: doStep refuses such a q and says why
                    n_bal = k_bal = 0.0
                n, k_rod = n + n_bal, k_rod + k_bal
        else:
            n_stop = n_fric = k_rod = c_rod = 0.0
        v["N_stop"], v["N_fric"], v["N"] = n_stop, n_fric, n
        v["Q"] = kin.generalized_force(n, sp)
        v["vol1"], v["vol2"] = self.volumes(s)
        self.at = (s, sp, spp, k_rod, c_rod)

    def flow_outputs(self):
        """The valve's flows and the interface Jacobian across a step (eqs. 4-5)."""
        v = self.v
        s, sp, spp, k_rod, c_rod = self.at
        p1, p2, vols = v["p1"], v["p2"], (v["vol1"], v["vol2"])
        ps = self.use_supply()
        flows, net, conductances = self.chambers.valve(p1, p2, self.spool, v["u"])
        v.update(flows)
        moduli = self.chambers.moduli(p1, p2)
        # across a step each chamber is a spring E F^2 s'^2 / V relaxing through its valve (Maxwell)
        springs, damp, rate_q = hyd.relaxing_chambers(moduli, vols, (v["F1"], v["F2"]), conductances,
                                                      (net[0], -net[1]), self.last_step, sp)
        v["dQ_dq"] = hyd.locked_stiffness(v["N"], sp, spp, springs) + k_rod * sp * sp
        v["dQ_dqd"] = damp + c_rod * sp * sp
        v["dQ_dt"] = rate_q
        self.port_terms = (ps, conductances, moduli, vols)

    def supply_pressure(self):
        """p_n: the input p_s where a supply is connected (> 0), else the parameter p_supply."""
        ps = self.v["p_s"]
        return ps if ps > 0.0 else self.v["p_supply"]

    def use_supply(self):
        """The supply pressure in force in the chambers' valve; returns it."""
        ps = self.supply_pressure()
        self.chambers.supply(ps, self.v["p_LS_max"])
        return ps

    def supply_port_outputs(self, ps, conductances, moduli, vols):
        """The supply and tank ports' flows, the load-sensing pressure, each valve edge's throttling loss and the
        interface conductance dQ_supply/dp_s, weighted by how far each fed chamber follows p_s within a step."""
        v = self.v
        p1, p2, pt = v["p1"], v["p2"], v["p_tank"]
        edges, (fed1, fed2), slopes = self.chambers.supply_edges(p1, p2, v, conductances)
        (v["Q_supply"], v["Q_tank"], v["P_loss_P1"], v["P_loss_1T"], v["P_loss_P2"],
         v["P_loss_2T"]) = sup.port_outputs(*edges, p1, p2, ps, pt)
        v["p_LS"] = sup.load_pressure(fed1, fed2, p1, p2, pt)
        v["A_b"] = self.chambers.bypass(self.spool, v["u"])
        g = 0.0
        for slope, e, vol, conductance in zip(slopes, moduli, vols, conductances):
            if slope and vol > 0.0:
                g += slope * hyd.relaxation_weights(e * conductance / vol, self.last_step)[0]
        v["dQs_dps"] = g

    def rod_forces(self, s, sd, sp):
        """(N_stop, N_fric, dN/ds, dN/dsd) of the end stops and the friction at rod position s, velocity sd."""
        v = self.v
        if not self.rod_effects:
            return 0.0, 0.0, 0.0, 0.0
        n_stop = k = c = 0.0
        if v["end_stops"]:
            n_stop = rod.end_stop_force(s, sd, v["s_min"], v["s_max"], v["k_stop"], v["c_stop"])
            if n_stop != 0.0:
                k, c = -v["k_stop"], -v["c_stop"]
        args = self.friction_args()
        return n_stop, rod.friction_force(sd, *args), k, c - rod.friction_slope(sd, *args)

    def friction_args(self):
        v = self.v
        return v["b_visc"], v["F_coulomb"], v["F_static"], v["v_stribeck"], v["v_slip"]

    def joint_damping(self, s, sp):
        """v -> (Q_v, dQ_v/dv): the rod's velocity-dependent forces (friction, the end stops' dampers) on the
        joint at rod position s, as a function of the joint rate v."""
        v = self.v
        stops = (v["s_min"], v["s_max"], v["k_stop"], v["c_stop"]) if v["end_stops"] else None
        return rod.JointDamping(s, sp, self.friction_args(), stops)

    def advance(self, current_time, step_size):
        v = self.v
        if v["p_s"] < 0.0:
            return f"input p_s = {v['p_s']:.6g} Pa is negative: a supply pressure, or 0 (unconnected: p_supply)"
        if v["p_LS_max"] < 0.0:
            return f"input p_LS_max = {v['p_LS_max']:.6g} Pa is negative: a load pressure, or 0 (unconnected)"
        self.use_supply()
        q, qd = self.joint()
        try:
            s, sp, _ = self.kinematics(q)
        except ValueError as error:
            return f"{error} at q = {q:.6g} rad"
        vol1, vol2 = self.volumes(s)
        cause = hydraulic_cylinder.volume_problem(vol1, vol2, s, q)
        if cause:
            return cause
        try:
            hydraulic_cylinder.balancing(v, s)
        except ValueError as error:  # the gas spent
            return f"{error} (q = {q:.6g} rad): a larger V_bal"
        self.p1, self.p2 = self.pressures(s)
        self.predicted = None
        try:
            if v["Minv"] > 0.0:
                p1, p2, subs, spool = self.step_with_joint(step_size, q, qd, sp, vol1, vol2)
            else:
                p1, p2, subs, spool = self.step_held(step_size, s, sp * qd)
        except (ArithmeticError, ValueError, OverflowError) as error:
            return f"pressure integration failed: {error}"
        if not (math.isfinite(p1) and math.isfinite(p2) and (not spool or all(math.isfinite(x) for x in spool))):
            return "chamber pressure is not finite"
        self.p1, self.p2, self.substeps, self.spool = p1, p2, subs, spool
        self.last_step = step_size
        self.written = {}
        return None

    def volumes(self, s):
        """(vol1, vol2) at rod displacement s."""
        return self.chambers.volumes(s)

    def pressures(self, s):
        """(p1, p2) at rod displacement s: after a joint-model step, the fluid the model left in each
        chamber compressed from the predicted volume to the actual one, p = p_pred - E ln(V / V_pred)."""
        if self.predicted is None:
            return self.p1, self.p2
        vol1, vol2 = self.volumes(s)
        if vol1 <= 0.0 or vol2 <= 0.0:
            return self.p1, self.p2
        e1, e2 = self.chambers.moduli(self.p1, self.p2)
        return (self.p1 - e1 * math.log(vol1 / self.predicted[0]),
                self.p2 - e2 * math.log(vol2 / self.predicted[1]))

    def step_held(self, h, s, sd, p1=None, p2=None, subs=None, spool=None):
        """Eqs. 4-5 (or the general balance) over h with the rod position and velocity held."""
        v = self.v
        p1 = self.p1 if p1 is None else p1
        p2 = self.p2 if p2 is None else p2
        subs = self.substeps if subs is None else subs
        spool = self.spool if spool is None else spool
        return self.chambers.step(p1, p2, h, s, sd, spool, v["u"], subs, v["tolerance"] * v["p_supply"])

    def generalized_force(self, p1, p2, s, sd, sp):
        """Q = (p1 F1 - p2 F2 + N_stop - N_fric + N_bal) s' (eqs. 3, 6 with the rod effects)."""
        n_stop, n_fric, _, _ = self.rod_forces(s, sd, sp)
        n = kin.rod_force(p1, p2, self.v["F1"], self.v["F2"]) + n_stop - n_fric
        if self.rod_effects and self.v["A_bal"]:
            n += hydraulic_cylinder.balancing(self.v, s)[0]
        return kin.generalized_force(n, sp)

    def kick(self, qd, w, p1, p2, s, sp):
        """qd after a half kick of weight w (dt/2) under qdd_free + Minv Q: the pressures' and end stops' springs
        taken at the kick's start, the rod's friction and the end stops' dampers at its end (backward Euler: no
        step limit however steep the friction is near rest)."""
        v = self.v
        free, minv = v["qdd_free"], v["Minv"]
        if not self.rod_effects:
            return qd + w * (free + minv * self.generalized_force(p1, p2, s, sp * qd, sp))
        n = kin.rod_force(p1, p2, v["F1"], v["F2"])
        if v["end_stops"]:
            n += rod.end_stop_force(s, 0.0, v["s_min"], v["s_max"], v["k_stop"], v["c_stop"])
        if v["A_bal"]:
            n += hydraulic_cylinder.balancing(v, s)[0]
        return rod.dissipative_kick(qd + w * (free + minv * kin.generalized_force(n, sp)), w * minv,
                                    self.joint_damping(s, sp))

    def step_with_joint(self, h, q, qd, sp, vol1, vol2):
        """Eqs. 4-5 over h with the joint moving as qdd_free + Minv Q (Stormer-Verlet substeps, each half kick
        implicit in the rod's velocity-dependent forces). The substeps resolve the chambers' spring; where an end
        stop is, a step that brings the rod within a step's travel of it is taken again at the stop's substeps."""
        v = self.v
        F1, F2, E, minv = v["F1"], v["F2"], v["E"], v["Minv"]
        omega = math.sqrt(minv * E * (F1 * F1 / vol1 + F2 * F2 / vol2)) * abs(sp)
        n = substep_count(omega, h)
        if self.rod_effects and v["end_stops"]:
            n_stop = substep_count(max(omega, math.sqrt(minv * v["k_stop"]) * abs(sp)), h)
            if n_stop > n:
                done = self.verlet_substeps(h, n, q, qd, sp, (v["s_min"], v["s_max"]))
                if done is not None:
                    return done
                n = n_stop
        return self.verlet_substeps(h, n, q, qd, sp)

    def verlet_substeps(self, h, n, q, qd, sp, stops=None):
        """step_with_joint's n substeps: (p1, p2, substeps, spool), with self.predicted. stops: (s_min, s_max) to
        give up on (None, nothing changed) at a rod position within h |sd| of one."""
        p1, p2, subs, spool = self.p1, self.p2, self.substeps, self.spool
        whole = None if self.rod_effects else self.chambers.joint_substeps
        if whole is not None:  # the paper's chambers and a bare rod: these substeps in one call, the same bits
            v = self.v
            p1, p2, q, qd, vol1, vol2 = whole(h, n, q, qd, sp, p1, p2, v["qdd_free"], v["Minv"], self.geometry, v["u"])
            self.predicted = [vol1, vol2, q, qd]
            return p1, p2, subs, spool
        a, L, b, d, c = self.geometry
        dt = h / n
        s, _ = kin.cylinder_kinematics(q, a, L, b, d, c)
        if stops and within_reach(stops, s, h * abs(sp * qd)):
            return None
        for _ in range(n):
            qd_half = self.kick(qd, 0.5 * dt, p1, p2, s, sp)
            q_mid = q + 0.5 * dt * qd_half
            s, sp = kin.cylinder_kinematics(q_mid, a, L, b, d, c)
            if stops and within_reach(stops, s, h * abs(sp * qd_half)):
                return None
            vol1, vol2 = self.volumes(s)
            if vol1 <= 0.0 or vol2 <= 0.0:
                raise ValueError("a chamber volume reaches zero within the step")
            p1, p2, subs, spool = self.step_held(dt, s, sp * qd_half, p1, p2, subs, spool)
            q = q + dt * qd_half
            s, sp = kin.cylinder_kinematics(q, a, L, b, d, c)
            qd = self.kick(qd_half, 0.5 * dt, p1, p2, s, sp)
            if stops and within_reach(stops, s, h * abs(sp * qd)):
                return None
        self.predicted = list(self.volumes(s)) + [q, qd]
        return p1, p2, subs, spool

