"""JointTrajectory: n channels of joint targets q_ref and their rates qd_ref from a time table.

Standard library only: bundled into every FMU.
"""
from .ports import signal
from .variables import TABLE_SIZE, Var

LINEAR, SMOOTHSTEP = 1, 2


def variables(n, table_size=TABLE_SIZE):
    """JointTrajectory with n channels: a time table of joint targets q_ref and their rates qd_ref."""
    par = "parameter"
    out = [
        Var("interpolation", par, "1", "1: piecewise linear, 2: piecewise cubic with zero slope at every table "
            "point (smoothstep: continuous qd_ref)", SMOOTHSTEP, type="Integer",
            check=(1, 2, "1 (piecewise linear) or 2 (smoothstep)")),
        Var("table_n", par, "1", f"number of table points used (1..{table_size})", 1, type="Integer",
            check=(1, table_size, f"an integer from 1 to {table_size}")),
    ]
    out += [Var(f"table_t[{i}]", par, "s", f"time of table point {i}", float(i - 1)) for i in range(1, table_size + 1)]
    out += [Var(f"table_q[{k},{i}]", par, "rad", f"target angle of channel {k} at table point {i}", 0.0)
            for k in range(1, n + 1) for i in range(1, table_size + 1)]
    out += [Var(f"q_ref[{k}]", "output", "rad", f"target angle of channel {k}, held outside the table")
            for k in range(1, n + 1)]
    out += [Var(f"qd_ref[{k}]", "output", "rad/s", f"target rate of channel {k}: the time derivative of q_ref[{k}], "
                "0 outside the table") for k in range(1, n + 1)]
    return out


def table_time_problems(p):
    """(name, allowed) for every table_t[i] not above table_t[i-1] among the table_n points used."""
    n = int(p["table_n"])
    if n < 1 or f"table_t[{n}]" not in p:  # an FMU's table_n is not range-checked when it is set
        return [("table_n", "an integer from 1 to the table size")]
    return [(f"table_t[{i}]", f"greater than table_t[{i - 1}] = {p[f'table_t[{i - 1}]']!r}: table_t must be "
             f"strictly increasing over the table_n = {n} points used")
            for i in range(2, n + 1) if not p[f"table_t[{i}]"] > p[f"table_t[{i - 1}]"]]


problems = table_time_problems


def ports(n):
    """Each channel's target angle and rate."""
    return [signal(f"channel[{k}]", target_angle=f"q_ref[{k}]", target_rate=f"qd_ref[{k}]") for k in range(1, n + 1)]
