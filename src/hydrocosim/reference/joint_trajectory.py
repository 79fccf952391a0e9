"""JointTrajectory as a unit of the monolithic reference: q_ref[k](t), qd_ref[k](t)."""
from ..physics import control
from .assembly import Unit, table_of


class TrajectoryUnit(Unit):
    """JointTrajectory: q_ref[k](t) and qd_ref[k](t) through its table (control.trajectory)."""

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


UNIT = TrajectoryUnit
