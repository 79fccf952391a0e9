"""Integrators that only the tests and the benchmarks use, to check the FMUs' own against: TR-BDF2 for one
chamber with held inputs (what the paper's path solves exactly), Dormand-Prince 5(4) for the mechanism (what its
RK4(3) replaced) and the Rosenbrock W-method with a finite-difference Jacobian (what the analytic one replaced).
They stay out of the FMUs: the build bundles hydrocosim.physics and hydrocosim.models only."""
import math

from .physics.hydraulics import signed_sqrt
from .physics.integrators import not_converged
from .physics.stiff import integrate_stiff_fsal


def implicit_orifice_stage(rhs, beta, rate, k, p_src, w):
    """Solve p - beta*rate*(k sign(p_src-p) sqrt|p_src-p| + w) = rhs for p in closed form.

    This is one implicit stage of dp/dt = rate (Qin(p) + w) with Qin the orifice flow from a
    source at p_src (k = mu A sqrt(2/rho) >= 0). With y = sign(x) sqrt|x|, x = p_src - p,
    the stage is y|y| + b y = c, monotone in y, so no Newton iteration is needed even where
    the square root has an infinite slope (x = 0).
    """
    b = beta * rate * k
    c = p_src - rhs - beta * rate * w
    if b == 0.0:
        return p_src - c
    y = 2.0 * c / (b + math.sqrt(b * b + 4.0 * abs(c)))
    return p_src - y * abs(y)


_GAMMA = 2.0 - math.sqrt(2.0)


def tr_bdf2_step(p, h, rate, k, p_src, w):
    """One TR-BDF2 step (L-stable, 2nd order) of dp/dt = rate (k sqrt-law(p_src - p) + w)."""
    g = _GAMMA
    f0 = rate * (k * signed_sqrt(p_src - p) + w)
    pg = implicit_orifice_stage(p + 0.5 * g * h * f0, 0.5 * g * h, rate, k, p_src, w)
    rhs = (pg - (1.0 - g) ** 2 * p) / (g * (2.0 - g))
    return implicit_orifice_stage(rhs, (1.0 - g) / (2.0 - g) * h, rate, k, p_src, w)


def integrate_chamber(p, h, rate, k, p_src, w, atol, substep=None):
    """Advance one chamber's pressure over h with held inputs by adaptive TR-BDF2.

    The local error is estimated by step doubling; returns (p, last accepted substep, substeps).
    """
    t = 0.0
    dt = h if substep is None else min(substep, h)
    count = 0
    while t < h:
        dt = min(dt, h - t)
        full = tr_bdf2_step(p, dt, rate, k, p_src, w)
        half = tr_bdf2_step(p, 0.5 * dt, rate, k, p_src, w)
        half = tr_bdf2_step(half, 0.5 * dt, rate, k, p_src, w)
        err = abs(half - full) / 3.0
        if err <= atol or dt <= h * 1e-12:
            t += dt
            p = half
            count += 1
            factor = 2.0 if err == 0.0 else min(2.0, max(0.2, 0.9 * (atol / err) ** (1.0 / 3.0)))
            dt *= factor
        else:
            dt *= max(0.1, 0.9 * (atol / err) ** (1.0 / 3.0))
        if count > 100000:
            raise ArithmeticError("chamber pressure integration did not converge")
    return p, dt, count


_C = (0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0, 1.0)
_A = (
    (),
    (1 / 5,),
    (3 / 40, 9 / 40),
    (44 / 45, -56 / 15, 32 / 9),
    (19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729),
    (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656),
    (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84),
)
_B = _A[6] + (0.0,)
_E = (71 / 57600, 0.0, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40)


def dopri_step(f, t, y, h, k1):
    """One Dormand-Prince step: (y_new, f(y_new), error estimate vector)."""
    ks = [k1]
    for i in range(1, 7):
        yi = [y[j] + h * sum(_A[i][m] * ks[m][j] for m in range(i)) for j in range(len(y))]
        ks.append(f(t + _C[i] * h, yi))
        if i == 6:
            y_new = yi
    err = [h * sum(_E[m] * ks[m][j] for m in range(7)) for j in range(len(y))]
    return y_new, ks[6], err


def integrate_dopri(f, t, y, h, rtol, atol, substep=None, max_steps=100000):
    """Advance y' = f(t, y) over [t, t + h] with error control; returns (y, last substep, count)."""
    t_end = t + h
    dt = h if substep is None else min(substep, h)
    k1 = f(t, y)
    count = 0
    while t_end - t > 1e-15 * max(1.0, abs(t_end)):
        dt = min(dt, t_end - t)
        y_new, k_new, err = dopri_step(f, t, y, dt, k1)
        scale_err = math.sqrt(sum((e / (atol + rtol * max(abs(a), abs(b)))) ** 2
                                  for e, a, b in zip(err, y, y_new)) / len(y))
        if not math.isfinite(scale_err):
            raise ArithmeticError("non-finite state in the mechanism integration")
        if scale_err <= 1.0:
            t += dt
            y, k1 = y_new, k_new
            count += 1
            dt *= 5.0 if scale_err == 0.0 else min(5.0, max(0.2, 0.9 * scale_err ** -0.2))
        else:
            dt *= max(0.1, 0.9 * scale_err ** -0.2)
        if count > max_steps or dt < 1e-14 * h:
            raise ArithmeticError(not_converged(max_steps))
    return y, dt, count


def jacobian(f, t, y, fy, scale):
    """Forward-difference Jacobian of f(t, .) at y, increments relative to `scale` per state."""
    n = len(y)
    cols = []
    for j in range(n):
        dy = 1e-7 * max(abs(y[j]), scale[j])
        yj = list(y)
        yj[j] += dy
        fj = f(t, yj)
        cols.append([(fj[i] - fy[i]) / dy for i in range(n)])
    return [[cols[j][i] for j in range(n)] for i in range(n)]


def integrate_stiff(f, y, h, atol, scale, substep=None, project=None, max_steps=200000):
    """Advance y' = f(t, y) over t in [0, h] by the adaptive Rosenbrock method above (per state tolerance
    atol[i]); `project` maps each accepted state onto its admissible set. The Jacobian is formed at the
    start and again after a rejected substep (a W-method keeps its order with an outdated one), here by
    forward differences (increments relative to `scale`); integrate_stiff_fsal takes an analytic one.
    Returns (y, last substep)."""
    def linearization(t, y, fy):
        dt_t = 1e-7 * h
        return jacobian(f, t, y, fy, scale), [(a - b) / dt_t for a, b in zip(f(t + dt_t, y), fy)]
    y, dt, _ = integrate_stiff_fsal(f, y, h, atol, linearization, substep, project, max_steps)
    return y, dt
