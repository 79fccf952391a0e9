"""HydraulicMotor FMU: a valve-controlled hydraulic motor turning joint k through a gear (physics.hydraulic_motor).

Over a step the two line pressures follow their flow balance with the joint's rate held, integrated by the
adaptive Rosenbrock W-method of physics.stiff with the analytic Jacobian (the cross-port leakage couples the
lines). With the joint's compliance Minv connected it models its joint across the step as the cylinder does:
Stormer-Verlet substeps of qdd_free + Minv Q, the shaft friction taken implicitly in each half kick, and when the
joint's actual angle arrives the lines take the fluid the difference displaced. The outputs dQ_dq, dQ_dqd, dQ_dt
describe how Q would change across a step, for a joint that models its actuators (the Mechanism's K, D, dQdt).
"""
import math

from hydrocosim_fmu_common import Slave
from hydrocosim_fmu_core.models import MODELS, hydraulic_motor
from hydrocosim_fmu_core.physics import hydraulic_motor as motor
from hydrocosim_fmu_core.physics import hydraulics as hyd
from hydrocosim_fmu_core.physics import rod, stiff
from hydrocosim_fmu_core.physics import supply as sup


class HydraulicMotor(Slave):
    author = "hydrocosim"
    description = ("Valve-controlled hydraulic motor turning a joint through a gear: the lines' flow balance with "
                   "compressibility and leakage, the motor's torque D (p1 - p2) less its friction")
    spec = MODELS["HydraulicMotor"]
    p1 = p2 = predicted = m = None  # the state, until initial_state; predicted: [q, qd] of the joint model's step end
    substep, last_step = None, 0.0
    state_attributes = ("time", "initialized", "p1", "p2", "substep", "last_step", "predicted", "written",
                        "problems")

    def derive(self):
        self.m = hydraulic_motor.motor(self.v)

    def initial_state(self):
        self.derive()
        self.p1, self.p2 = float(self.v["p1_0"]), float(self.v["p2_0"])
        self.substep, self.last_step, self.predicted = None, 0.0, None
        self.dirty = True

    def supply_pressure(self):
        ps = self.v["p_s"]
        return ps if ps > 0.0 else self.v["p_supply"]

    def joint(self):
        """(q, qd): the inputs, or after a joint-model step, until they are set, the predicted ones."""
        if self.predicted is not None and "q" not in self.written:
            return self.predicted[0], self.predicted[1]
        return self.v["q"], self.v["qd"]

    def pressures(self):
        """(p1, p2) at the joint's angle: after a joint-model step, with the fluid that the difference between the
        actual and the predicted angle displaced (the lines' volumes are constant: dp = -+ E D i dq / V)."""
        if self.predicted is None or "q" not in self.written:
            return self.p1, self.p2
        m, dq = self.m, self.v["q"] - self.predicted[0]
        shift = m.displacement * m.ratio * dq
        return self.p1 - m.E / m.V1 * shift, self.p2 + m.E / m.V2 * shift

    def compute_outputs(self):
        v, m = self.v, self.m
        q, qd = self.joint()
        p1, p2 = self.pressures()
        omega, u, ps = motor.shaft_rate(qd, m), v["u"], self.supply_pressure()
        v["p1"], v["p2"], v["omega_m"] = p1, p2, omega
        v["T_fric"] = motor.friction_torque(omega, m)
        v["Q"] = motor.joint_torque(p1, p2, omega, m)
        q1, q2, g1, g2 = motor.valve_edges(u, p1, p2, ps, m)
        v["Qv1"], v["Qv2"], v["Q_leak"] = q1, q2, motor.leakage(p1, p2, m)[0]
        net1, net2, c1, c2 = motor.net_inflows(p1, p2, u, ps, m)
        springs, damp, rate = hyd.relaxing_chambers((m.E, m.E), (m.V1, m.V2), (m.displacement, m.displacement),
                                                    (c1, c2), (net1, -net2), self.last_step, m.ratio)
        v["dQ_dq"] = hyd.locked_stiffness(0.0, m.ratio, 0.0, springs)
        v["dQ_dqd"] = damp - motor.friction_torque_slope(omega, m) * m.ratio * m.ratio
        v["dQ_dt"] = rate
        edges = sup.paper_edge_flows(u, q1, q2)
        (v["Q_supply"], v["Q_tank"], v["P_loss_P1"], v["P_loss_1T"], v["P_loss_P2"],
         v["P_loss_2T"]) = sup.port_outputs(*edges, p1, p2, ps, m.p_tank)
        v["p_LS"] = sup.load_pressure(u > 0.0, u < 0.0, p1, p2, m.p_tank)
        fed = (g1, m.V1) if u > 0.0 else (g2, m.V2) if u < 0.0 else (0.0, 1.0)
        v["dQs_dps"] = fed[0] * hyd.relaxation_weights(m.E * fed[0] / fed[1], self.last_step)[0]

    def advance(self, current_time, step_size):
        v = self.v
        if v["p_s"] < 0.0:
            return f"input p_s = {v['p_s']:.6g} Pa is negative: a supply pressure, or 0 (unconnected: p_supply)"
        q, qd = self.joint()
        self.p1, self.p2 = self.pressures()
        self.predicted = None
        try:
            if v["Minv"] > 0.0:
                p1, p2, sub, predicted = self.step_with_joint(step_size, q, qd)
            else:
                (p1, p2), sub = self.step_held(step_size, motor.shaft_rate(qd, self.m))
                predicted = None
        except (ArithmeticError, ValueError, OverflowError) as error:
            return f"pressure integration failed: {error}"
        if not (math.isfinite(p1) and math.isfinite(p2)):
            return "line pressure is not finite"
        self.p1, self.p2, self.substep, self.predicted = p1, p2, sub, predicted
        self.last_step = step_size
        self.written = {}
        return None

    def step_held(self, h, omega, p=None, substep=None):
        """The lines' flow balance over h at the motor speed omega held: ((p1, p2), the next substep)."""
        m, u, ps = self.m, self.v["u"], self.supply_pressure()
        atol = self.v["tolerance"] * self.v["p_supply"]
        p = [self.p1, self.p2] if p is None else p
        y, sub, _ = stiff.integrate_stiff_fsal(lambda t, y: motor.line_rates(y, omega, u, ps, m), p, h, [atol] * 2,
                                               lambda t, y, _: motor.line_linearization(y, u, ps, m),
                                               self.substep if substep is None else substep)
        return (y[0], y[1]), sub

    def kick(self, qd, w, p1, p2):
        """qd after a half kick of weight w (dt/2) under qdd_free + Minv Q, the shaft friction taken at its end."""
        v, m = self.v, self.m
        i = m.ratio

        def friction(rate):
            omega = i * rate
            return -i * motor.friction_torque(omega, m), -i * i * motor.friction_torque_slope(omega, m)
        drive = v["qdd_free"] + v["Minv"] * i * m.displacement * (p1 - p2)
        return rod.dissipative_kick(qd + w * drive, w * v["Minv"], friction)

    def step_with_joint(self, h, q, qd):
        """The lines over h with the joint moving as qdd_free + Minv Q (Stormer-Verlet substeps, omega dt <= 0.05)."""
        m = self.m
        omega = math.sqrt(self.v["Minv"] * m.E * (1.0 / m.V1 + 1.0 / m.V2)) * m.displacement * m.ratio
        n = max(1, math.ceil(omega * h / 0.05))
        dt = h / n
        p, sub = [self.p1, self.p2], self.substep
        for _ in range(n):
            qd_half = self.kick(qd, 0.5 * dt, p[0], p[1])
            p, sub = self.step_held(dt, motor.shaft_rate(qd_half, m), list(p), sub)
            q += dt * qd_half
            qd = self.kick(qd_half, 0.5 * dt, p[0], p[1])
        return p[0], p[1], sub, [q, qd]
