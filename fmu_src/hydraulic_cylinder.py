"""HydraulicCylinder FMU: one valve-controlled cylinder G_k turning joint k (paper eqs. 1-6).

Over a step the chamber pressures follow eqs. 4-5 with the held rod velocity (adaptive TR-BDF2, the
volume taken at its logarithmic mean over the step, so that a locked chamber is exact). Each pressure
is kept with the volume it belongs to: at any other configuration q the exact locked-fluid law
p - E ln(V / V_ref) applies, so the fluid mass is conserved whatever the coupling, and p1, p2, Q
follow the input q directly. The outputs dQ_dq, dQ_dqd let a Mechanism model the actuator across a step.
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
    state_attributes = ("time", "initialized", "p", "vol_ref", "substeps", "last_step", "fresh")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        declare(self, cylinder_variables())
        self.p = None  # chamber pressures at the volumes vol_ref
        self.vol_ref = None
        self.substeps = [None, None]  # last accepted substep of each chamber's integrator
        self.last_step = 0.0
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
        self.p = [float(self.v["p1_0"]), float(self.v["p2_0"])]
        self.substeps, self.last_step = [None, None], 0.0
        try:  # p1_0, p2_0 hold at the initial configuration
            self.vol_ref = list(self.volumes(self.kinematics()[0]))
        except ValueError:  # not a valid configuration (yet): the first step's fixes it
            self.vol_ref = None
        self.dirty = True

    def kinematics(self):
        a, L, b, d, c = self.geometry
        return kin.cylinder_kinematics(self.v["q"], a, L, b, d, c)

    def volumes(self, s):
        v = self.v
        return hyd.chamber_volumes(s, v["V1"], v["V2"], v["F1"], v["F2"])

    def pressures(self, vols):
        """The chamber pressures at the volumes vols: locked compression from vol_ref."""
        if self.vol_ref is None:
            return list(self.p)
        return [hyd.locked_compression(p, v0, v1, self.v["E"]) for p, v0, v1 in zip(self.p, self.vol_ref, vols)]

    def current_volumes(self, s):
        """The volumes the outputs refer to: at the input q if it was set since the step, else where the
        step's held rod velocity has carried the piston (the input q belongs to the step's start)."""
        if "q" in self.fresh or self.vol_ref is None:
            return self.volumes(s)
        return tuple(self.vol_ref)

    def compute_outputs(self):
        v = self.v
        try:
            s, sp = self.kinematics()
            a, L, b, d, c = self.geometry
            spp = kin.transfer_function_derivative(v["q"], a, L, b, c)
        except ValueError:  # hinges coincide at this q: no force direction; doStep refuses such a q
            s, sp, spp = -v["d"], 0.0, 0.0
        vols = self.current_volumes(s)
        p1, p2 = self.pressures(vols) if min(vols) > 0.0 else self.p
        v["s"], v["s_prime"], v["sd"] = s, sp, sp * v["qd"]
        v["p1"], v["p2"] = p1, p2
        v["N"] = kin.rod_force(p1, p2, v["F1"], v["F2"])
        v["Q"] = kin.generalized_force(v["N"], sp)
        v["vol1"], v["vol2"] = vols
        v["Qv1"], v["Qv2"] = hyd.valve_flows(v["u"], p1, p2, v["p_supply"], v["p_tank"], v["mu"], v["rho"])
        # the actuator across a step: each chamber a spring E F^2 s'^2 / V relaxing through its valve
        stiff, damp = [], 0.0
        for p, vol, area, src in zip((p1, p2), vols, (v["F1"], v["F2"]),
                                     hyd.valve_sources(v["u"], v["p_supply"], v["p_tank"])):
            rate = v["E"] * area * area / vol if vol > 0.0 else 0.0
            g = hyd.orifice_conductance(abs(v["u"]), src, p, v["mu"], v["rho"])
            spring, damper = hyd.maxwell_weights(v["E"] * g / vol if vol > 0.0 else 0.0, self.last_step)
            stiff.append(rate * spring)
            damp -= (area * area / g if g > 0.0 else 0.0) * damper * sp * sp
        v["dQ_dq"] = hyd.locked_stiffness(v["N"], sp, spp, stiff)
        v["dQ_dqd"] = damp
        v["dQ_dt"] = sp * v["E"] * (v["F1"] * v["Qv1"] / vols[0] - v["F2"] * v["Qv2"] / vols[1]) \
            if min(vols) > 0.0 else 0.0

    def do_step(self, current_time, step_size):
        v = self.v
        bad = inputs_finite(self)
        if bad:
            return fail(self, current_time, f"input {', '.join(bad)} is not finite")
        try:
            s, sp = self.kinematics()
        except ValueError as error:
            return fail(self, current_time, f"{error} at q = {v['q']:.6g} rad")
        sd = sp * v["qd"]
        # held inputs stand for the step: q at its middle, qd its mean rate, so the piston starts at s - sd h/2
        s_start = s - 0.5 * sd * step_size
        vols = self.volumes(s_start)
        if min(vols) <= 0.0:
            return fail(self, current_time, f"chamber volume is not positive (V1 + F1 s = {vols[0]:.6g} m3, "
                                            f"V2 - F2 s = {vols[1]:.6g} m3 at s = {s_start:.6g} m)")
        p = self.pressures(vols)
        k = v["mu"] * abs(v["u"]) * math.sqrt(2.0 / v["rho"])
        atol = v["tolerance"] * v["p_supply"]
        new, ends, substeps = [], [], []
        try:
            for i, src in enumerate(hyd.valve_sources(v["u"], v["p_supply"], v["p_tank"])):
                rate_in = (-v["F1"] * sd, v["F2"] * sd)[i]  # the piston's share of the chamber's inflow
                end = vols[i] - rate_in * step_size
                if end <= 0.0:
                    return fail(self, current_time, f"chamber {i + 1} would empty within the step "
                                                    f"(volume {vols[i]:.6g} m3, rod velocity {sd:.6g} m/s)")
                pi, sub, _ = hyd.integrate_chamber(p[i], step_size, v["E"] / hyd.log_mean(vols[i], end), k, src,
                                                   rate_in, atol, self.substeps[i])
                new.append(pi)
                ends.append(end)
                substeps.append(sub)
        except (ArithmeticError, ValueError) as error:
            return fail(self, current_time, f"pressure integration failed: {error}")
        if not all(math.isfinite(x) for x in new):
            return fail(self, current_time, "chamber pressure is not finite")
        self.p, self.vol_ref, self.substeps = new, ends, substeps
        self.fresh.pop("q", None)
        self.last_step = step_size
        self.time = current_time + step_size
        self.dirty = True
        return True
