"""ValveProgram as a unit of the monolithic reference: u[k](t)."""
from ..models.valve_program import TABLE
from ..physics.programs import table_program, triangular_program
from .assembly import Unit, table_of


def program_of(inst):
    """(u(t) per channel as functions, the times where u has a kink)."""
    p, n = inst.parameter, inst.size
    signs = [p(f"sign[{k}]") for k in range(1, n + 1)]
    if int(p("program")) == TABLE:
        times, tables = table_of(inst, "table_u")
        return [lambda t, s=s, v=v: s * table_program(t, times, v) for s, v in zip(signs, tables)], times
    amp, tau = p("U"), p("tau")
    return [lambda t, s=s: s * triangular_program(t, amp, tau) for s in signs], [0.5 * tau, tau]


class ValveProgramUnit(Unit):
    """ValveProgram: u[k](t), the triangular program or a table."""

    def __init__(self, inst):
        super().__init__(inst)
        self.funcs, self.breaks = program_of(inst)

    def core(self, ev):
        return {f"u[{k + 1}]": f(ev.t) for k, f in enumerate(self.funcs)}


UNIT = ValveProgramUnit
