"""The fluid and chambers beyond the paper's assumptions: entrained air, hose compliance, leakage,
relief valves and cavitation (the paper's eqs. 4, 5 with E constant are the limit case)."""
import math


def effective_bulk_modulus(p, e_fluid, air_fraction, p_atm, kappa, e_line):
    """1/E_eff = (1 - x)/E + x/(kappa p) + 1/E_line with x(p) the volume fraction of the air, compressed
    polytropically from air_fraction at p_atm, the oil with modulus E (air_fraction 0, E_line 0: E)."""
    inv = 0.0
    if air_fraction > 0.0:
        p = max(p, 1e-3 * p_atm)  # the air law has no meaning at or below vacuum
        air = air_fraction * (p_atm / p) ** (1.0 / kappa)
        oil = (1.0 - air_fraction) * math.exp(-(p - p_atm) / e_fluid)
        x = air / (air + oil)
        inv = (1.0 - x) / e_fluid + x / (kappa * p)
    else:
        inv = 1.0 / e_fluid
    if e_line > 0.0:
        inv += 1.0 / e_line
    return 1.0 / inv


def leakage_flows(p1, p2, p_tank, g_int, g_ext1, g_ext2):
    """(net leakage into chamber 1, into chamber 2, internal flow 1 -> 2): laminar, q = G dp."""
    q_int = g_int * (p1 - p2)
    return -q_int - g_ext1 * (p1 - p_tank), q_int - g_ext2 * (p2 - p_tank), q_int


def relief_flow(p, p_crack, conductance):
    """Flow out of a chamber through its relief valve: G (p - p_crack) above cracking, 0 below or without one."""
    if p_crack <= 0.0 or p <= p_crack:
        return 0.0
    return conductance * (p - p_crack)


def cavitation_rate(p, rate, p_vapor):
    """dp/dt with the pressure floored at the vapour pressure: below it the chamber fills with vapour."""
    return max(rate, 0.0) if p <= p_vapor else rate


def effective_bulk_modulus_slope(p, e_fluid, air_fraction, p_atm, kappa, e_line):
    """dE_eff/dp of effective_bulk_modulus: -E_eff^2 d(1/E_eff)/dp, with dx/dp = x (1 - x)(1/E - 1/(kappa p))
    for the air fraction x(p); 0 without air (and below the vacuum floor of the air law)."""
    if air_fraction <= 0.0 or p < 1e-3 * p_atm:
        return 0.0
    e = effective_bulk_modulus(p, e_fluid, air_fraction, p_atm, kappa, e_line)
    air = air_fraction * (p_atm / p) ** (1.0 / kappa)
    oil = (1.0 - air_fraction) * math.exp(-(p - p_atm) / e_fluid)
    x = air / (air + oil)
    g = 1.0 / e_fluid - 1.0 / (kappa * p)
    d_inv = -x * (1.0 - x) * g * g - x / (kappa * p * p)
    return -e * e * d_inv


def relief_slope(p, p_crack, conductance):
    """d(relief_flow)/dp: G above the cracking pressure, 0 below it or without a relief valve."""
    return conductance if p_crack > 0.0 and p > p_crack else 0.0
