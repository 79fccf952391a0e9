"""Valve opening programs u(t) (the paper's throttle program and a piecewise-linear table)."""
import bisect


def triangular_program(t, amplitude, tau):
    """u(t) = 2Ut/tau on [0, tau/2], 2U(1 - t/tau) on (tau/2, tau], 0 after (paper's example)."""
    if t <= 0.0 or t >= tau:
        return 0.0
    if t <= 0.5 * tau:
        return 2.0 * amplitude * t / tau
    return 2.0 * amplitude * (1.0 - t / tau)


def table_program(t, times, values):
    """Piecewise-linear interpolation of (times, values), held constant outside the table."""
    if t <= times[0]:
        return values[0]
    if t >= times[-1]:
        return values[-1]
    i = bisect.bisect_right(times, t) - 1
    w = (t - times[i]) / (times[i + 1] - times[i])
    return values[i] + w * (values[i + 1] - values[i])
