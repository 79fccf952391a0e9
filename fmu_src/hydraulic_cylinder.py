"""HydraulicCylinder FMU: one valve-controlled cylinder G_k turning joint k (paper eqs. 1-6).

Over a step the chamber pressures follow eqs. 4-5 with the held joint angle and rate (adaptive
TR-BDF2, closed-form implicit stages). The outputs dQ_dq, dQ_dqd, dQ_dt describe how Q would change
across a step, for a Mechanism that models its actuators across a step (inputs K, D, dQdt).
"""
import math

from pythonfmu import Fmi2Slave

from hydrocosim_fmu_common import declare, fail, get_state, inputs_finite, set_state, to_xml_with_units, vector
from hydrocosim_fmu_core.interfaces import cylinder_variables
from hydrocosim_fmu_core.physics import hydraulics as hyd
from hydrocosim_fmu_core.physics import kinematics as kin


class HydraulicCylinder(Fmi2Slave):
    author = "hydrocosim"
    description = ("Valve-controlled hydraulic cylinder driving a revolute joint: chamber flow balance "
                   "(eqs. 4-5) and generalized force Q = N s' (eqs. 2, 3, 6), Bagautdinov et al. 2014")
    to_xml = to_xml_with_units
    _get_fmu_state = get_state
    _set_fmu_state = set_state
    state_attributes = ("time", "initialized", "p1", "p2", "substeps", "last_step", "predicted", "written")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        declare(self, cylinder_variables())
        self.p1 = self.p2 = None
        self.substeps = [None, None]  # last accepted substep of each chamber's integrator
        self.last_step = 0.0
        self.predicted = None  # [vol1, vol2, q, qd] at the step end as the joint model predicted them
        self.time = 0.0

    def setup_experiment(self, start_time, *args):
        self.time = start_time

    def exit_initialization_mode(self):
        self.initial_state()
        self.initialized = True

    def derive(self):
        """What follows from the parameters: the geometry."""
        self.geometry = (vector(self, "a"), vector(self, "L"), vector(self, "b"), self.v["d"],
                         kin.rpy_matrix(vector(self, "rpy")))

    def initial_state(self):
        self.derive()
        self.p1, self.p2 = float(self.v["p1_0"]), float(self.v["p2_0"])
        self.substeps, self.last_step, self.predicted = [None, None], 0.0, None
        self.dirty = True

    def joint(self):
        """(q, qd): the inputs, or after a joint-model step, until they are set, the predicted ones."""
        if self.predicted is not None and "q" not in self.written:
            return self.predicted[2], self.predicted[3]
        return self.v["q"], self.v["qd"]

    def kinematics(self):
        a, L, b, d, c = self.geometry
        return kin.cylinder_kinematics(self.joint()[0], a, L, b, d, c)

    def compute_outputs(self):
        v = self.v
        try:
            s, sp = self.kinematics()
            a, L, b, _, c = self.geometry
            spp = kin.transfer_function_derivative(self.joint()[0], a, L, b, c)
        except ValueError:  # hinges coincide at this q: no force direction; doStep refuses such a q
            s, sp, spp = -v["d"], 0.0, 0.0
        p1, p2 = self.pressures(s)
        v["s"], v["s_prime"], v["sd"] = s, sp, sp * self.joint()[1]
        v["p1"], v["p2"] = p1, p2
        v["N"] = kin.rod_force(p1, p2, v["F1"], v["F2"])
        v["Q"] = kin.generalized_force(v["N"], sp)
        vols = hyd.chamber_volumes(s, v["V1"], v["V2"], v["F1"], v["F2"])
        v["vol1"], v["vol2"] = vols
        v["Qv1"], v["Qv2"] = hyd.valve_flows(v["u"], p1, p2, v["p_supply"], v["p_tank"], v["mu"], v["rho"])
        # across a step each chamber is a spring E F^2 s'^2 / V relaxing through its valve (Maxwell)
        stiff, damp, rate_q = [], 0.0, 0.0
        if min(vols) > 0.0:
            for p, vol, area, src, flow in zip((p1, p2), vols, (v["F1"], v["F2"]),
                                               hyd.valve_sources(v["u"], v["p_supply"], v["p_tank"]),
                                               (v["Qv1"], -v["Qv2"])):
                g = hyd.orifice_conductance(abs(v["u"]), src, p, v["mu"], v["rho"])
                ramp, accel = hyd.relaxation_weights(v["E"] * g / vol, self.last_step)
                stiff.append(v["E"] * area * area / vol * ramp)
                damp -= v["E"] * area * area / vol * self.last_step * accel * sp * sp
                rate_q += sp * v["E"] * area * flow / vol * ramp
        v["dQ_dq"] = hyd.locked_stiffness(v["N"], sp, spp, stiff)
        v["dQ_dqd"] = damp
        v["dQ_dt"] = rate_q

    def do_step(self, current_time, step_size):
        v = self.v
        bad = inputs_finite(self)
        if bad:
            return fail(self, current_time, f"input {', '.join(bad)} is not finite")
        q, qd = self.joint()
        try:
            s, sp = self.kinematics()
        except ValueError as error:
            return fail(self, current_time, f"{error} at q = {q:.6g} rad")
        vol1, vol2 = hyd.chamber_volumes(s, v["V1"], v["V2"], v["F1"], v["F2"])
        if vol1 <= 0.0 or vol2 <= 0.0:
            return fail(self, current_time, f"chamber volume is not positive (V1 + F1 s = {vol1:.6g} m3, "
                                            f"V2 - F2 s = {vol2:.6g} m3 at s = {s:.6g} m)")
        self.p1, self.p2 = self.pressures(s)
        self.predicted = None
        try:
            if v["Minv"] > 0.0:
                p1, p2, subs = self.step_with_joint(step_size, q, qd, sp, vol1, vol2)
            else:
                p1, p2, subs = self.step_held(step_size, sp * qd, vol1, vol2)
        except (ArithmeticError, ValueError) as error:
            return fail(self, current_time, f"pressure integration failed: {error}")
        if not (math.isfinite(p1) and math.isfinite(p2)):
            return fail(self, current_time, "chamber pressure is not finite")
        self.p1, self.p2, self.substeps = p1, p2, subs
        self.last_step = step_size
        self.written = {}
        self.time = current_time + step_size
        self.dirty = True
        return True

    def pressures(self, s):
        """(p1, p2) at rod displacement s: after a joint-model step, the fluid the model left in each
        chamber compressed from the predicted volume to the actual one, p = p_pred - E ln(V / V_pred)."""
        if self.predicted is None:
            return self.p1, self.p2
        v = self.v
        vol1, vol2 = hyd.chamber_volumes(s, v["V1"], v["V2"], v["F1"], v["F2"])
        if vol1 <= 0.0 or vol2 <= 0.0:
            return self.p1, self.p2
        return (self.p1 - v["E"] * math.log(vol1 / self.predicted[0]),
                self.p2 - v["E"] * math.log(vol2 / self.predicted[1]))

    def chamber_inputs(self):
        v = self.v
        src1, src2 = hyd.valve_sources(v["u"], v["p_supply"], v["p_tank"])
        return src1, src2, v["mu"] * abs(v["u"]) * math.sqrt(2.0 / v["rho"]), v["tolerance"] * v["p_supply"]

    def step_held(self, h, sd, vol1, vol2, p1=None, p2=None, subs=None):
        """Eqs. 4-5 over h with the rod velocity and chamber volumes held."""
        v = self.v
        src1, src2, k, atol = self.chamber_inputs()
        p1 = self.p1 if p1 is None else p1
        p2 = self.p2 if p2 is None else p2
        subs = self.substeps if subs is None else subs
        p1, sub1, _ = hyd.integrate_chamber(p1, h, v["E"] / vol1, k, src1, -v["F1"] * sd, atol, subs[0])
        p2, sub2, _ = hyd.integrate_chamber(p2, h, v["E"] / vol2, k, src2, v["F2"] * sd, atol, subs[1])
        return p1, p2, [sub1, sub2]

    def step_with_joint(self, h, q, qd, sp, vol1, vol2):
        """Eqs. 4-5 over h with the joint moving as qdd_free + Minv Q (Stormer-Verlet substeps)."""
        v = self.v
        F1, F2, E, minv, free = v["F1"], v["F2"], v["E"], v["Minv"], v["qdd_free"]
        a, L, b, d, c = self.geometry
        p1, p2, subs = self.p1, self.p2, self.substeps
        omega = math.sqrt(minv * E * (F1 * F1 / vol1 + F2 * F2 / vol2)) * abs(sp)
        n = max(1, math.ceil(omega * h / 0.05))
        dt = h / n
        acc = free + minv * kin.generalized_force(kin.rod_force(p1, p2, F1, F2), sp)
        for _ in range(n):
            qd_half = qd + 0.5 * dt * acc
            q_mid = q + 0.5 * dt * qd_half
            s, sp = kin.cylinder_kinematics(q_mid, a, L, b, d, c)
            vol1, vol2 = hyd.chamber_volumes(s, v["V1"], v["V2"], F1, F2)
            if vol1 <= 0.0 or vol2 <= 0.0:
                raise ValueError("a chamber volume reaches zero within the step")
            p1, p2, subs = self.step_held(dt, sp * qd_half, vol1, vol2, p1, p2, subs)
            q = q + dt * qd_half
            s, sp = kin.cylinder_kinematics(q, a, L, b, d, c)
            acc = free + minv * kin.generalized_force(kin.rod_force(p1, p2, F1, F2), sp)
            qd = qd_half + 0.5 * dt * acc
        self.predicted = list(hyd.chamber_volumes(s, v["V1"], v["V2"], F1, F2)) + [q, qd]
        return p1, p2, subs
