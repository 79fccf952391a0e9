"""JointTrajectory FMU: joint targets q_ref[k](t) and their rates qd_ref[k](t) from a time table.

The number of channels is fixed when the FMU is built (subclass JointTrajectoryN, see hydrocosim.build).
"""
from pythonfmu import Fmi2Slave

from hydrocosim_fmu_common import (declare, fail, get_state, mark_terminated, set_state, step_refusal, to_xml_with_units)
from hydrocosim_fmu_core.interfaces import TABLE_SIZE, joint_trajectory_variables, table_time_problems
from hydrocosim_fmu_core.physics.control import trajectory


class JointTrajectory(Fmi2Slave):
    author = "hydrocosim"
    description = ("Joint trajectory: q_ref_k(t) through a time table, piecewise linear or smoothstep "
                   "(zero slope at the points), and qd_ref_k = dq_ref_k/dt")
    to_xml = to_xml_with_units
    terminate = mark_terminated
    _get_fmu_state = get_state
    _set_fmu_state = set_state
    state_attributes = ("time", "initialized")
    n_channels = 3

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        declare(self, joint_trajectory_variables(self.n_channels, TABLE_SIZE))
        self.time = 0.0

    def setup_experiment(self, start_time, *args):
        self.time = start_time
        self.dirty = True

    def derive(self):
        pass

    def initial_state(self):
        pass

    def problems(self):
        """The table's inconsistencies, as 'name must be ...' phrases."""
        return [f"parameter {name} must be {allowed}" for name, allowed in table_time_problems(self.v)]

    def exit_initialization_mode(self):
        self.initialized = True
        bad = self.problems()
        if bad:  # logged now; every step is refused (pythonfmu ignores this method's result)
            fail(self, self.time, "; ".join(bad))

    def compute_outputs(self):
        v, t = self.v, self.time
        if self.problems():  # no interpolant: outputs keep their values
            return
        m = int(v["table_n"])
        times = [v[f"table_t[{i}]"] for i in range(1, m + 1)]
        for k in range(1, self.n_channels + 1):
            values = [v[f"table_q[{k},{i}]"] for i in range(1, m + 1)]
            v[f"q_ref[{k}]"], v[f"qd_ref[{k}]"] = trajectory(t, times, values, v["interpolation"])

    def do_step(self, current_time, step_size):
        refusal = step_refusal(self, step_size)
        if refusal:
            return fail(self, current_time, refusal)
        bad = self.problems()
        if bad:
            return fail(self, current_time, "; ".join(bad))
        self.time = current_time + step_size
        self.dirty = True
        return True
