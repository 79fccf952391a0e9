"""Explicit adaptive Runge-Kutta pairs for the mechanism's state with held torques.

`integrate_rk43`, what the Mechanism FMU steps with: the classical fourth-order Runge-Kutta method with a
fifth, first-same-as-last stage f(t + h, y_new) and the embedded third-order solution on it (weights 1/6,
1/3, 1/3, 0, 1/6), so the error estimate is h/6 (k4 - k5). Four new evaluations a step where
Dormand-Prince 5(4) (hydrocosim.integrator_checks, what the tests check it against) takes six; the fifth lands on
the end state, where the FMU needs the dynamics anyway (outputs, the next step's first stage).
"""
import math


def rk43_step(f, t, y, h, k1):
    """One classical RK4 step with its FSAL stage: (y_new, f(y_new), y_new minus the third-order solution)."""
    hh = 0.5 * h
    k2 = f(t + hh, [a + hh * b for a, b in zip(y, k1)])
    k3 = f(t + hh, [a + hh * b for a, b in zip(y, k2)])
    k4 = f(t + h, [a + h * b for a, b in zip(y, k3)])
    h6 = h / 6.0
    y_new = [a + h6 * (b1 + 2.0 * (b2 + b3) + b4) for a, b1, b2, b3, b4 in zip(y, k1, k2, k3, k4)]
    k5 = f(t + h, y_new)
    return y_new, k5, [h6 * (b4 - b5) for b4, b5 in zip(k4, k5)]


def integrate_rk43(f, t, y, h, rtol, atol, substep=None, max_steps=100000):
    """Advance y' = f(t, y) over [t, t + h] by rk43_step with error control; returns (y, next substep, count)."""
    # per substep the RMS over the components of err / (atol + rtol |y|) at most 1 (err: the third-order
    # solution's); the substep handed back starts the next interval: where the last one was cut short to
    # end on t + h, the one it was cut from, as far as the short one's error allows (not 5 x a sliver)
    t_end = t + h
    dt = h if substep is None else min(substep, h)
    k1 = f(t, y)
    count, n = 0, len(y)
    while t_end - t > 1e-15 * max(1.0, abs(t_end)):
        wanted = dt
        dt = min(dt, t_end - t)
        y_new, k_new, err = rk43_step(f, t, y, dt, k1)
        total = 0.0
        for e, a, b in zip(err, y, y_new):
            e /= atol + rtol * max(abs(a), abs(b))
            total += e * e
        scale_err = math.sqrt(total / n)
        if not math.isfinite(scale_err):
            raise ArithmeticError("non-finite state in the mechanism integration")
        if scale_err <= 1.0:
            t += dt
            y, k1 = y_new, k_new
            count += 1
            proposed = 0.9 * dt * scale_err ** -0.25 if scale_err > 0.0 else math.inf
            grown = min(5.0 * dt, max(0.2 * dt, proposed))
            dt = max(grown, min(wanted, proposed)) if wanted > dt else grown
        else:
            dt *= max(0.1, 0.9 * scale_err ** -0.25)
        if count > max_steps or dt < 1e-14 * h:
            raise ArithmeticError(not_converged(max_steps))
    return y, dt, count


def not_converged(max_steps):
    """The message of a substep control that gave up."""
    return (f"mechanism integration did not converge (more than {max_steps} substeps or a substep below 1e-14 "
            f"of the step: the torques drive the joints faster than the step can follow)")
