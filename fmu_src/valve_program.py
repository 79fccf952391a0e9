"""ValveProgram FMU: open-loop valve openings u[k](t), the paper's triangular program or a table.

The number of channels is fixed when the FMU is built (subclass ValveProgramN, see hydrocosim.build).
"""
from hydrocosim_fmu_common import Slave, check_parameters, declare, fail, step_refusal
from hydrocosim_fmu_core.interfaces import TABLE, TABLE_SIZE, valve_program_problems, valve_program_variables
from hydrocosim_fmu_core.physics.programs import table_program, triangular_program


class ValveProgram(Slave):
    author = "hydrocosim"
    description = "Valve opening program: u_k(t) = sign_k u(t), triangular (paper) or piecewise-linear table"
    state_attributes = ("time", "initialized", "problems")
    n_channels = 3

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        declare(self, valve_program_variables(self.n_channels, TABLE_SIZE))
        self.time = 0.0
        self.problems, self.table = [], None

    def derive(self):
        """What follows from the parameters: the table's times and each channel's openings."""
        v, m = self.v, int(self.v["table_n"])
        self.table = ([v[f"table_t[{i}]"] for i in range(1, m + 1)],
                      [[v[f"table_u[{k},{i}]"] for i in range(1, m + 1)] for k in range(1, self.n_channels + 1)])

    def initial_state(self):
        self.derive()

    def start(self):
        """fmi2ExitInitializationMode: the state from the parameters."""
        check_parameters(self, valve_program_problems)
        self.derive()

    def compute_outputs(self):
        v, t = self.v, self.time
        if self.problems:  # no interpolant: outputs keep their values
            return
        if v["program"] == TABLE:
            times, tables = self.table
            for k, values in enumerate(tables, start=1):
                v[f"u[{k}]"] = v[f"sign[{k}]"] * table_program(t, times, values)
        else:
            u = triangular_program(t, v["U"], v["tau"])
            for k in range(1, self.n_channels + 1):
                v[f"u[{k}]"] = v[f"sign[{k}]"] * u

    def do_step(self, current_time, step_size):
        refusal = step_refusal(self, step_size)
        if refusal:
            return fail(self, current_time, refusal)
        self.time = current_time + step_size
        self.dirty = True
        return True
