"""ValveProgram FMU: open-loop valve openings u[k](t), the paper's triangular program or a table.

The number of channels is fixed when the FMU is built (subclass ValveProgramN, see hydrocosim.build).
"""
from hydrocosim_fmu_common import TimeTable
from hydrocosim_fmu_core.models import MODELS
from hydrocosim_fmu_core.models.valve_program import TABLE
from hydrocosim_fmu_core.physics.programs import table_program, triangular_program


class ValveProgram(TimeTable):
    author = "hydrocosim"
    description = "Valve opening program: u_k(t) = sign_k u(t), triangular (paper) or piecewise-linear table"
    spec = MODELS["ValveProgram"]
    table_values = "table_u"

    def derive(self):
        super().derive()
        n = self.n_channels
        self.channels = [(f"u[{k}]", f"sign[{k}]") for k in range(1, n + 1)]

    def compute_outputs(self):
        v, t = self.v, self.time
        if self.problems:  # no interpolant: outputs keep their values
            return
        if v["program"] == TABLE:
            times, tables = self.table
            for (out, sign), values in zip(self.channels, tables):
                v[out] = v[sign] * table_program(t, times, values)
        else:
            u = triangular_program(t, v["U"], v["tau"])
            for out, sign in self.channels:
                v[out] = v[sign] * u
