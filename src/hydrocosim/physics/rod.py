"""Forces on the rod beyond the pressure force of eq. 3: end stops, seal friction and a gas-charged balancing
cylinder."""
import math


def end_stop_force(s, sd, s_min, s_max, k, c):
    """Unilateral spring-damper at each end of the stroke: pushes back only while in contact and never
    pulls (the damper's share is cut where it would)."""
    if s > s_max:
        return min(0.0, -k * (s - s_max) - c * sd)
    if s < s_min:
        return max(0.0, k * (s_min - s) - c * sd)
    return 0.0


def friction_force(sd, b_visc, f_coulomb, f_static, v_stribeck, v_slip):
    """Stribeck friction opposing sd: (F_C + (F_S - F_C) exp(-(v/v_S)^2)) tanh(v/v_slip) + b v; the tanh
    makes it a steep viscous law near v = 0 instead of a sign switch, so it does not chatter."""
    peak = f_static if f_static > f_coulomb else f_coulomb
    dry = (f_coulomb + (peak - f_coulomb) * math.exp(-(sd / v_stribeck) ** 2)) * math.tanh(sd / v_slip)
    return dry + b_visc * sd


def friction_slope(sd, b_visc, f_coulomb, f_static, v_stribeck, v_slip):
    """d(friction_force)/d(sd), the friction's damping for the interface Jacobian."""
    peak = f_static if f_static > f_coulomb else f_coulomb
    g = math.exp(-(sd / v_stribeck) ** 2)
    level = f_coulomb + (peak - f_coulomb) * g
    dlevel = (peak - f_coulomb) * g * (-2.0 * sd / v_stribeck ** 2)
    th = math.tanh(sd / v_slip)
    return dlevel * th + level * (1.0 - th * th) / v_slip + b_visc


def balancing_force(s, area, volume, pressure, kappa):
    """(R1) (N_bal, dN_bal/ds) of a gas-charged balancing cylinder beside the rod, pushing it out: p_g A_bal, with
    p_g = p_bal (V_bal / V_g)^kappa and V_g = V_bal + A_bal s (an adiabatic gas; V_bal and p_bal at s = 0)."""
    vol = volume + area * s
    if not vol > 0.0:
        raise ValueError(f"the balancing cylinder's gas volume V_bal + A_bal s = {vol:.6g} m3 at s = {s:.6g} m is "
                         f"not positive")
    force = pressure * (volume / vol) ** kappa * area
    return force, -kappa * force * area / vol


def balancing_energy(s, area, volume, pressure, kappa):
    """(R2) Internal energy p_g V_g / (kappa - 1) of the balancing cylinder's gas: its fall from s to s' is the work
    N_bal does on the rod, the integral of N_bal ds."""
    vol = volume + area * s
    return pressure * (volume / vol) ** kappa * vol / (kappa - 1.0)


def end_stop_damping(s, sd, s_min, s_max, k, c):
    """The velocity-dependent share of end_stop_force, N_stop(s, sd) - N_stop(s, 0): dissipative, it never has
    the sign of sd."""
    return end_stop_force(s, sd, s_min, s_max, k, c) - end_stop_force(s, 0.0, s_min, s_max, k, c)


def end_stop_damping_slope(s, sd, s_min, s_max, k, c):
    """d(end_stop_damping)/d(sd): -c while in contact with the damper's share not cut, else 0."""
    if s > s_max:
        return -c if -k * (s - s_max) - c * sd < 0.0 else 0.0
    if s < s_min:
        return -c if k * (s_min - s) - c * sd > 0.0 else 0.0
    return 0.0


class JointDamping:
    """rate -> (Q_v, dQ_v/dv): the rod's velocity-dependent forces (friction, and with stops = (s_min, s_max, k, c)
    the end stops' dampers) on a joint at rod position s with transfer function s', as a function of the joint
    rate: what dissipative_kick takes as its force."""

    def __init__(self, s, sp, friction, stops=None):
        self.s, self.sp = s, sp
        self.b_visc, self.f_coulomb, self.f_static, self.v_stribeck, self.v_slip = friction
        self.stops = stops is not None
        self.s_min, self.s_max, self.k, self.c = stops if self.stops else (0.0, 0.0, 0.0, 0.0)

    def __call__(self, rate):
        return self.at(rate)

    def at(self, rate):
        """(Q_v, dQ_v/dv) at the joint rate `rate`."""
        sp = self.sp
        sd = sp * rate
        n = -friction_force(sd, self.b_visc, self.f_coulomb, self.f_static, self.v_stribeck, self.v_slip)
        dn = -friction_slope(sd, self.b_visc, self.f_coulomb, self.f_static, self.v_stribeck, self.v_slip)
        if self.stops:
            n += end_stop_damping(self.s, sd, self.s_min, self.s_max, self.k, self.c)
            dn += end_stop_damping_slope(self.s, sd, self.s_min, self.s_max, self.k, self.c)
        return n * sp, dn * sp * sp


def dissipative_kick(v_free, weight, force):
    """The velocity v = v_free + weight force(v) of a backward-Euler kick under a dissipative force, force(v) v <= 0
    (friction, a damper): its root lies between 0 and v_free; Newton's method kept in that bracket, from the
    better of v_free and the root of the force linearized at rest. force(v) -> (value, slope)."""
    if weight == 0.0 or v_free == 0.0:
        return v_free + weight * force(v_free)[0]
    lo, hi = (0.0, v_free) if v_free > 0.0 else (v_free, 0.0)  # g(lo) <= 0 <= g(hi), g(v) = v - v_free - w f(v)
    f0, df0 = force(0.0)
    slope0 = 1.0 - weight * df0
    v = v_free / slope0 if slope0 > 0.0 else v_free  # where a steep friction near rest (stiction) holds
    f, df = force(v)
    g = v - v_free - weight * f
    f1, df1 = force(v_free)
    g1 = -weight * f1
    if abs(g1) < abs(g):  # sliding: the force changes little between v_free and the root
        v, f, df, g = v_free, f1, df1, g1
    for _ in range(100):
        if g == 0.0:
            return v
        if g < 0.0:
            lo = v
        else:
            hi = v
        slope = 1.0 - weight * df
        if slope > 0.0:
            step = g / slope
            if abs(step) <= 1e-15 * abs(v):
                return v - step
            nxt = v - step
        if slope <= 0.0 or not lo < nxt < hi:  # Newton leaves the bracket: bisect
            nxt = 0.5 * (lo + hi)
            if hi - lo <= 1e-15 * max(abs(lo), abs(hi)):
                return nxt
        v = nxt
        f, df = force(v)
        g = v - v_free - weight * f
    return v
