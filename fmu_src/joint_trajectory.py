"""JointTrajectory FMU: joint targets q_ref[k](t) and their rates qd_ref[k](t) from a time table.

The number of channels is fixed when the FMU is built (subclass JointTrajectoryN, see hydrocosim.build).
"""
from hydrocosim_fmu_common import Slave, check_parameters, declare, fail, step_refusal
from hydrocosim_fmu_core.interfaces import TABLE_SIZE, joint_trajectory_variables, table_time_problems
from hydrocosim_fmu_core.physics.control import trajectory


class JointTrajectory(Slave):
    author = "hydrocosim"
    description = ("Joint trajectory: q_ref_k(t) through a time table, piecewise linear or smoothstep "
                   "(zero slope at the points), and qd_ref_k = dq_ref_k/dt")
    state_attributes = ("time", "initialized", "problems")
    n_channels = 3

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        declare(self, joint_trajectory_variables(self.n_channels, TABLE_SIZE))
        self.time = 0.0
        self.problems, self.table = [], None

    def derive(self):
        """What follows from the parameters: the table's times and each channel's targets."""
        v, m = self.v, int(self.v["table_n"])
        self.table = ([v[f"table_t[{i}]"] for i in range(1, m + 1)],
                      [[v[f"table_q[{k},{i}]"] for i in range(1, m + 1)] for k in range(1, self.n_channels + 1)])

    def initial_state(self):
        self.derive()

    def start(self):
        """fmi2ExitInitializationMode: the state from the parameters."""
        check_parameters(self, table_time_problems)
        self.derive()

    def compute_outputs(self):
        v, t = self.v, self.time
        if self.problems:  # no interpolant: outputs keep their values
            return
        times, tables = self.table
        for k, values in enumerate(tables, start=1):
            v[f"q_ref[{k}]"], v[f"qd_ref[{k}]"] = trajectory(t, times, values, v["interpolation"])

    def do_step(self, current_time, step_size):
        refusal = step_refusal(self, step_size)
        if refusal:
            return fail(self, current_time, refusal)
        self.time = current_time + step_size
        self.dirty = True
        return True
