"""HydraulicMotor as a unit of the monolithic reference: the pressures of its two lines."""
from ..models import hydraulic_motor as motor_model
from ..physics import hydraulic_motor as motor
from ..physics import supply as sup
from .assembly import PRESSURES, Unit


class MotorUnit(Unit):
    """HydraulicMotor: p1, p2 of its lines (physics.hydraulic_motor), the joint's rate through the gear."""

    def __init__(self, inst):
        super().__init__(inst)
        self.values = inst.values()
        self.m = motor_model.motor(self.values)
        self.blocks = ((PRESSURES, 2),)

    def placed(self):
        i = self.offset[PRESSURES]
        self.state_index = {"p1": i, "p2": i + 1}

    def initial(self, signals):
        return {PRESSURES: [self.values["p1_0"], self.values["p2_0"]]}

    def tolerances(self, rtol):
        return {PRESSURES: [rtol * self.values["p_supply"]] * 2}

    def supply(self, ev):
        ps = ev.input(self, "p_s")
        return ps if ps > 0.0 else self.values["p_supply"]

    def core(self, ev):
        i = self.offset[PRESSURES]
        p1, p2 = ev.x[i], ev.x[i + 1]
        omega = motor.shaft_rate(ev.input(self, "qd"), self.m)
        return {"Q": motor.joint_torque(p1, p2, omega, self.m), "p1": p1, "p2": p2, "omega_m": omega,
                "T_fric": motor.friction_torque(omega, self.m)}

    def rates(self, ev):
        c = ev.core(self)
        return {PRESSURES: motor.line_rates([c["p1"], c["p2"]], c["omega_m"], ev.input(self, "u"), self.supply(ev),
                                            self.m)}

    def outputs(self, ev):
        out, u, ps, m = dict(ev.core(self)), ev.input(self, "u"), self.supply(ev), self.m
        p1, p2 = out["p1"], out["p2"]
        out["Qv1"], out["Qv2"] = motor.valve_edges(u, p1, p2, ps, m)[:2]
        out["Q_leak"] = motor.leakage(p1, p2, m)[0]
        names = ("Q_supply", "Q_tank", "P_loss_P1", "P_loss_1T", "P_loss_P2", "P_loss_2T")
        out.update(zip(names, sup.port_outputs(*sup.paper_edge_flows(u, out["Qv1"], out["Qv2"]), p1, p2, ps,
                                               m.p_tank)))
        out["p_LS"] = sup.load_pressure(u > 0.0, u < 0.0, p1, p2, m.p_tank)
        return out


UNIT = MotorUnit
