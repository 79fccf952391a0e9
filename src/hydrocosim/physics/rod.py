"""Forces on the rod beyond the pressure force of eq. 3: end stops and seal friction."""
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


def limited_friction(force, sd, mass, h):
    """The friction force capped at what stops the rod (effective mass `mass`) within one step h, so that a
    force held over the step does not reverse the motion it opposes; mass 0: no cap."""
    if mass <= 0.0 or h <= 0.0:
        return force
    cap = mass * abs(sd) / h
    return max(-cap, min(cap, force))
