"""JointTrajectory FMU: joint targets q_ref[k](t) and their rates qd_ref[k](t) from a time table.

The number of channels is fixed when the FMU is built (subclass JointTrajectoryN, see hydrocosim.build).
"""
from hydrocosim_fmu_common import TimeTable
from hydrocosim_fmu_core.models import MODELS
from hydrocosim_fmu_core.physics.control import trajectory


class JointTrajectory(TimeTable):
    author = "hydrocosim"
    description = ("Joint trajectory: q_ref_k(t) through a time table, piecewise linear or smoothstep "
                   "(zero slope at the points), and qd_ref_k = dq_ref_k/dt")
    spec = MODELS["JointTrajectory"]
    table_values = "table_q"

    def compute_outputs(self):
        v, t = self.v, self.time
        if self.problems or self.table is None:  # no interpolant: outputs keep their values
            return
        times, tables = self.table
        for k, values in enumerate(tables, start=1):
            v[f"q_ref[{k}]"], v[f"qd_ref[{k}]"] = trajectory(t, times, values, v["interpolation"])
