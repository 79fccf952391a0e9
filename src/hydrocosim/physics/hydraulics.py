"""Chamber flow balance of a valve-controlled cylinder (paper eqs. 4, 5 with the signs of docs/model.md).

Index 1 is the piston (cap) chamber, index 2 the rod chamber. One 4/3 valve with a signed
opening u covers both of the paper's cases: u > 0 connects supply to chamber 1 and chamber 2
to tank (eq. 4), u < 0 the reverse (eq. 5), |u| being the window area.
"""
import math


def signed_sqrt(x):
    """sign(x) sqrt(|x|), the orifice law's pressure dependence."""
    return math.sqrt(x) if x >= 0.0 else -math.sqrt(-x)


def orifice_flow(area, p_up, p_down, mu, rho):
    """q = mu A sqrt(2 |p_up - p_down| / rho) sign(p_up - p_down): turbulent orifice flow."""
    return mu * area * math.sqrt(2.0 / rho) * signed_sqrt(p_up - p_down)


def valve_sources(u, p_supply, p_tank):
    """Pressures that the valve connects to chambers 1 and 2 for the sign of u (eqs. 4, 5)."""
    return (p_supply, p_tank) if u >= 0.0 else (p_tank, p_supply)


def valve_flows(u, p1, p2, p_supply, p_tank, mu, rho):
    """(Qin_1, Qin_2): net valve flows into the two chambers for a signed opening u (eqs. 4, 5)."""
    return valve_interface(u, p1, p2, p_supply, p_tank, mu, rho)[:2]


def valve_interface(u, p1, p2, p_supply, p_tank, mu, rho, dp_min=1.0):
    """(Qin_1, Qin_2, G_1, G_2): the valve flows into the two chambers (eqs. 4, 5) and each edge's orifice
    conductance |dQ/dp| (orifice_conductance), from one evaluation of the sources and pressure drops."""
    src1, src2 = valve_sources(u, p_supply, p_tank)
    g = mu * abs(u)
    k = g * math.sqrt(2.0 / rho)
    d1, d2 = src1 - p1, src2 - p2
    return (k * signed_sqrt(d1), k * signed_sqrt(d2),
            g / math.sqrt(2.0 * rho * max(abs(d1), dp_min)), g / math.sqrt(2.0 * rho * max(abs(d2), dp_min)))


def chamber_volumes(s, v1, v2, f1, f2):
    """(V1 + F1 s, V2 - F2 s): the chamber volumes at rod displacement s."""
    return v1 + f1 * s, v2 - f2 * s


def locked_stiffness(n, s_prime, s_second, p_rates):
    """dQ/dq at fixed fluid mass: (dN/ds) s'^2 + N s'' with dN/ds = -sum E F_i^2 / V_i (p_rates = E F^2/V)."""
    return -sum(p_rates) * s_prime * s_prime + n * s_second


def orifice_conductance(area, p_src, p, mu, rho, dp_min=1.0):
    """|dq/dp| of the orifice law, mu A / sqrt(2 rho |dp|), with |dp| floored at dp_min (its slope is
    infinite at zero pressure drop)."""
    return mu * area / math.sqrt(2.0 * rho * max(abs(p_src - p), dp_min))


def relaxation_weights(rate, h):
    """(w_ramp, w_accel) of a chamber relaxing through its valve at `rate` (1/s), x = rate h.

    A chamber is a spring k = E F^2 / V whose force relaxes as exp(-rate t). Modelled across a step
    as linear, dQ = K dq + D dqd + R t, it carries the right impulse over h for a constant rod velocity
    and a constant flow with K = k w_ramp, R = R0 w_ramp, w_ramp = 2 (x - 1 + exp(-x)) / x^2, and for a
    constant acceleration with D = -k h w_accel, w_accel = 2 c - w_ramp / 3,
    c = (x^2/2 - x + 1 - exp(-x)) / x^3.
    """
    x = rate * h
    if x < 1e-2:
        return (1.0 + x * (-1.0 / 3.0 + x * (1.0 / 12.0 + x * (-1.0 / 60.0 + x / 360.0))),
                x * (1.0 / 36.0 + x * (-1.0 / 90.0 + x * (1.0 / 360.0 - x / 1890.0))))
    w = 2.0 * (x + math.expm1(-x)) / (x * x)
    c = (0.5 * x * x - x - math.expm1(-x)) / (x * x * x)
    return w, 2.0 * c - w / 3.0


def relaxing_chambers(moduli, vols, areas, conductances, inflows, h, s_prime):
    """(springs, D, R) of both chambers across a step h: each a spring k = E F^2 / V relaxing through its valve
    (relaxation_weights at the rate E G / V), modelled as dQ = K dq + D dqd + R t: the springs k w_ramp (for
    locked_stiffness), D = -sum k h w_accel s'^2 and R = sum s' E F Qin / V w_ramp (Qin: into chamber 1, out of
    chamber 2); nothing where a volume is not positive."""
    (e1, e2), (v1, v2), (f1, f2), (g1, g2), (q1, q2) = moduli, vols, areas, conductances, inflows
    if not (v1 > 0.0 and v2 > 0.0):
        return [], 0.0, 0.0
    ramp1, accel1 = relaxation_weights(e1 * g1 / v1, h)
    ramp2, accel2 = relaxation_weights(e2 * g2 / v2, h)
    k1, k2 = e1 * f1 * f1 / v1, e2 * f2 * f2 / v2
    damp = 0.0 - k1 * h * accel1 * s_prime * s_prime - k2 * h * accel2 * s_prime * s_prime
    rate = 0.0 + s_prime * e1 * f1 * q1 / v1 * ramp1 + s_prime * e2 * f2 * q2 / v2 * ramp2
    return [k1 * ramp1, k2 * ramp2], damp, rate


def locked_chamber_energy(p, vol, e):
    """-(p + E) V: energy stored in a locked chamber, up to a constant.

    With no valve flow, mass balance gives dp = -E dV / V; then d/dt[-(p + E) V] = -p dV/dt, the power
    the fluid gives to the piston, so kinetic energy plus this sum is constant once the valves close.
    """
    return -(p + e) * vol


# ---------------------------------------------------------------- exact step with held inputs
#
# Over one communication step the cylinder holds s and s', so each chamber obeys the scalar autonomous
# ODE dp/dt = rate (k sign(x) sqrt|x| + w), x = p_src - p (eqs. 4-5). With sigma = sign(x), y = sqrt|x|
# and w' = sigma w it becomes dy/dt = -rate (k y + w') / (2 y) on each side of x = 0: separable. With the
# flow variable z = k y + w' (> 0: y falls, < 0: y rises; z moves monotonically towards 0 and keeps its
# sign) and v = ln(z / z0), the time taken is t = -(2 / (rate k)) G(v) with
#     G(v) = y0 v + (z0 / k)(expm1(v) - v),   G'(v) = y(v) = y0 + (z0 / k) expm1(v) >= 0,
# so the step is the root of the monotone G(v) + rate k h / 2 = 0, found by Newton's method. It is
# asymptotically linear where y approaches the equilibrium y* = -w'/k (v -> -inf), so Newton needs a
# few iterations however stiff the chamber is. Where w' >= 0, y reaches 0 (p reaches p_src) after a
# finite time t0; the rest of the step continues on the other side (w' < 0 there) or, with w = 0,
# stays at p_src.

def _log1p_defect(b):
    """(b - log1p(b)) / b^2 for b > -1, by its series near 0 (no cancellation)."""
    if abs(b) < 1e-2:
        return 0.5 + b * (-1.0 / 3.0 + b * (0.25 + b * (-0.2 + b * (1.0 / 6.0 + b * (-1.0 / 7.0 + b / 8.0)))))
    return (b - math.log1p(b)) / (b * b)


def _expm1_defect(v, e):
    """(expm1(v) - v) / v^2, with e = expm1(v), by its series near 0 (no cancellation)."""
    if abs(v) < 1e-2:
        return 0.5 + v * (1.0 / 6.0 + v * (1.0 / 24.0 + v * (1.0 / 120.0 + v * (1.0 / 720.0 + v / 5040.0))))
    return (e - v) / (v * v)


def branch_end_time(y0, rate, k, w):
    """t0 = (2 / rate) int_0^y0 y / (k y + w) dy, the time dy/dt = -rate (k y + w)/(2 y) takes from y0 to 0
    (w >= 0): 2 y0^2 (b - log1p(b)) / (rate w b^2) = 2 y0 (1 - log1p(b) / b) / (rate k), b = k y0 / w."""
    b = k * y0 / w if w > 0.0 else math.inf
    if b < 1e-2:
        return 2.0 * y0 * y0 * _log1p_defect(b) / (rate * w)
    return 2.0 * y0 / (rate * k) * (1.0 - math.log1p(b) / b if b < 1e300 else 1.0)


def _branch_advance(y0, t, rate, k, w, scale):
    """(d, count): y(t) - y0 of dy/dt = -rate (k y + w)/(2 y) from y0 >= 0 where y stays positive over t,
    by Newton's method on G(v) + rate k t / 2 = 0 (see above); `scale` sets the pressure resolution."""
    z0 = k * y0 + w
    if z0 == 0.0:  # at the equilibrium
        return 0.0, 0
    q = z0 / k
    c = 0.5 * rate * k * t
    if q < 0.0:  # y rises to y* = y0 - q (G concave): start from the quadratic model (G's root to 2nd order)
        root = y0 + math.sqrt(y0 * y0 - 2.0 * q * c)
        if root == 0.0:  # y0 = 0 and y* so small that q c underflows: at the equilibrium
            return -q, 0
        v = -2.0 * c / root
    else:  # y falls (G convex): Newton from v = 0 approaches the root monotonically from above
        v = 0.0
    hi, lo = 0.0, -math.inf
    if w > 0.0:  # y reaches 0 at v = ln(w / z0); the caller has checked that t ends before
        lo = -math.log1p(k * y0 / w)
    tol = 1e-11 * scale
    for count in range(1, 200):  # noqa: B007 (the iteration count, returned)
        e = math.expm1(v)
        y = y0 + q * e
        g = y0 * v + q * v * v * _expm1_defect(v, e) + c
        if g == 0.0:
            break
        if g > 0.0:
            hi = v
        else:
            lo = v
        new = v - g / y if y > 0.0 else -math.inf
        if not lo <= new <= hi:  # safeguard: bisect the bracket (or widen it downwards)
            new = 0.5 * (lo + hi) if lo > -math.inf else 2.0 * hi - 1.0
        if new == v:  # converged to rounding
            break
        dy = q * (e + 1.0) * (new - v)  # y'(v) dv, and the pressure change of the update is |d(y^2)|
        v = new
        if 2.0 * (y + abs(dy)) * abs(dy) <= tol:
            break
        if lo > -math.inf and hi - lo <= 1e-15 * (1.0 - lo):  # bracket exhausted (lo <= v <= hi <= 0)
            break
    return q * math.expm1(v), count


def chamber_step_exact(p, h, rate, k, p_src, w, counts=None):
    """p(h) of dp/dt = rate (k sign(p_src - p) sqrt|p_src - p| + w) with held inputs, exactly (eqs. 4-5).

    rate = E/V > 0, k = mu |u| sqrt(2/rho) >= 0, w = -F1 s' or +F2 s' (m3/s). Solves the separable ODE's
    implicit time relation (see above) by a safeguarded Newton iteration, crossing p = p_src at most once.
    `counts`, a list, gets the number of Newton iterations appended.
    """
    if k == 0.0 or rate == 0.0 or h == 0.0:  # valve shut: linear
        return p + h * rate * w
    x = p_src - p
    if x > 0.0:
        sigma = 1.0
    elif x < 0.0:
        sigma = -1.0
    elif w == 0.0:  # at the source pressure with no rod flow: at rest
        return p
    else:  # at x = 0, dx/dt = -rate w picks the side
        sigma = -1.0 if w > 0.0 else 1.0
    y0 = math.sqrt(abs(x))
    wb = sigma * w
    scale = abs(p_src) + abs(x)
    t = h
    if wb >= 0.0:  # y falls to 0 in a finite time
        t0 = branch_end_time(y0, rate, k, wb)
        if t >= t0:
            if wb == 0.0:
                return p_src  # x = 0 is an equilibrium when w = 0
            t -= t0
            sigma, y0, wb, p = -sigma, 0.0, -wb, p_src
    d, count = _branch_advance(y0, t, rate, k, wb, scale)
    if counts is not None:
        counts.append(count)
    return p - sigma * d * (2.0 * y0 + d)
