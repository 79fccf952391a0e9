"""ValveProgram: n channels of open-loop valve openings, the paper's triangular program or a table.

Standard library only: bundled into every FMU.
"""
from .joint_trajectory import table_time_problems
from .ports import signal
from .variables import POSITIVE, TABLE_SIZE, Var

TRIANGULAR, TABLE = 1, 2


def variables(n, table_size=TABLE_SIZE):
    """ValveProgram with n channels: the paper's triangular program or a piecewise-linear table."""
    par = "parameter"
    out = [
        Var("program", par, "1", "1: triangular u = U tri(t/tau) (paper), 2: piecewise-linear table",
            TRIANGULAR, type="Integer", check=(1, 2, "1 (triangular) or 2 (table)")),
        Var("U", par, "m2", "peak opening U of the triangular program", 1e-6),
        Var("tau", par, "s", "duration tau of the triangular program", 2.0, check=POSITIVE),
        Var("table_n", par, "1", f"number of table points used (1..{table_size})", 1, type="Integer",
            check=(1, table_size, f"an integer from 1 to {table_size}")),
    ]
    signs = (1.0, -1.0, -1.0) if n == 3 else (1.0,) * n
    out += [Var(f"sign[{k}]", par, "1", f"factor on channel {k}", signs[k - 1]) for k in range(1, n + 1)]
    out += [Var(f"table_t[{i}]", par, "s", f"time of table point {i}", float(i - 1)) for i in range(1, table_size + 1)]
    out += [Var(f"table_u[{k},{i}]", par, "m2", f"opening of channel {k} at table point {i}", 0.0)
            for k in range(1, n + 1) for i in range(1, table_size + 1)]
    out += [Var(f"u[{k}]", "output", "m2", f"signed valve opening of channel {k}") for k in range(1, n + 1)]
    return out


def problems(p):
    """(name, allowed) problems of a ValveProgram's parameters: its table, when it is used."""
    return table_time_problems(p) if p["program"] == TABLE else []


def ports(n):
    """Each channel's valve opening."""
    return [signal(f"channel[{k}]", opening=f"u[{k}]") for k in range(1, n + 1)]
