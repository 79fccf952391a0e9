"""A valve-controlled hydraulic motor turning a joint through a gear (a crane's slew, an excavator's swing): the
4/3 valve of eqs. 4-5 (its edges with a laminar-turbulent transition, physics.valve), two lines of constant volume between it and the motor's ports A and B, the motor's
displacement D per radian carrying the flow D omega_m from A to B, cross-port and external leakage, the Stribeck
friction of physics.rod on its shaft (in torque units), and a gear of ratio i between motor and joint:

    V_A / E dp_A/dt = Q_vA - D omega_m - G_int (p_A - p_B) - G_ext (p_A - p_t)
    V_B / E dp_B/dt = Q_vB + D omega_m + G_int (p_A - p_B) - G_ext (p_B - p_t)
    T_m = D (p_A - p_B) - T_f(omega_m),   Q = i T_m,   omega_m = i dq/dt

Standard library only: bundled into every FMU. The parameters arrive as one frozen Motor, built once from the
model's declaration (models.hydraulic_motor.motor).
"""
import math
from dataclasses import dataclass

from .hydraulics import valve_sources
from .rod import friction_force, friction_slope
from .valve import regularized_orifice_flow


@dataclass(frozen=True)
class Motor:
    displacement: float  # D, m3/rad
    ratio: float         # i, motor radians per joint radian
    V1: float            # line A with its half of the motor, m3
    V2: float            # line B, m3
    E: float
    mu: float
    rho: float
    p_tank: float
    G_int: float         # cross-port leakage, m3/(s.Pa)
    G_ext: float         # external (case) leakage of each line to tank, m3/(s.Pa)
    b_visc: float        # N.m.s/rad on the motor shaft
    T_coulomb: float     # N.m
    T_static: float      # N.m
    w_stribeck: float    # rad/s
    w_slip: float        # rad/s
    p_transition: float  # Pa: each valve edge laminar below it (0: the paper's turbulent law)


def valve_edges(u, p1, p2, ps, m):
    """(Q_vA, Q_vB, |dQ_vA/dp_A|, |dQ_vB/dp_B|): the valve's flows into the lines (eqs. 4-5, the regularized
    orifice law of physics.valve) and each edge's conductance, c (dp^2/2 + p_tr^2) / (dp^2 + p_tr^2)^(5/4)."""
    c = m.mu * abs(u) * math.sqrt(2.0 / m.rho)
    out, slopes = [], []
    for src, p in zip(valve_sources(u, ps, m.p_tank), (p1, p2)):
        out.append(regularized_orifice_flow(c, src, p, m.p_transition))
        dp2, pt2 = (src - p) ** 2, m.p_transition ** 2
        slopes.append(c * (0.5 * dp2 + pt2) / (dp2 + pt2) ** 1.25 if dp2 + pt2 > 0.0 else 0.0)
    return out[0], out[1], slopes[0], slopes[1]


def shaft_rate(qd, m):
    """omega_m = i dq/dt: the motor's speed from the joint's."""
    return m.ratio * qd


def friction_torque(omega, m):
    """T_f(omega_m): the shaft's Stribeck friction (physics.rod.friction_force in torque units)."""
    return friction_force(omega, m.b_visc, m.T_coulomb, m.T_static, m.w_stribeck, m.w_slip)


def friction_torque_slope(omega, m):
    """dT_f/domega_m."""
    return friction_slope(omega, m.b_visc, m.T_coulomb, m.T_static, m.w_stribeck, m.w_slip)


def joint_torque(p1, p2, omega, m):
    """Q = i (D (p_A - p_B) - T_f(omega_m)): the motor's torque on the joint through the gear."""
    return m.ratio * (m.displacement * (p1 - p2) - friction_torque(omega, m))


def leakage(p1, p2, m):
    """(cross-port flow A -> B, external flow of A, of B)."""
    return m.G_int * (p1 - p2), m.G_ext * (p1 - m.p_tank), m.G_ext * (p2 - m.p_tank)


def line_rates(p, omega, u, ps, m):
    """(dp_A/dt, dp_B/dt) at the line pressures p, the motor speed omega_m, the opening u and supply ps."""
    q1, q2, _, _ = valve_edges(u, p[0], p[1], ps, m)
    cross, ext1, ext2 = leakage(p[0], p[1], m)
    flow = m.displacement * omega
    return [m.E / m.V1 * (q1 - flow - cross - ext1), m.E / m.V2 * (q2 + flow + cross - ext2)]


def line_linearization(p, u, ps, m):
    """(d(line_rates)/dp, d/dt at fixed p): the valve edges' and the leakage's conductances (held u, omega)."""
    _, _, g1, g2 = valve_edges(u, p[0], p[1], ps, m)
    a, b = m.E / m.V1, m.E / m.V2
    return [[-a * (g1 + m.G_int + m.G_ext), a * m.G_int], [b * m.G_int, -b * (g2 + m.G_int + m.G_ext)]], [0.0, 0.0]


def net_inflows(p1, p2, u, ps, m):
    """(net inflow of line A, of B, each one's conductance |d/dp|) through the valve and the leakage, before the
    motor's own flow: what relaxes each line's spring within a step."""
    q1, q2, g1, g2 = valve_edges(u, p1, p2, ps, m)
    cross, ext1, ext2 = leakage(p1, p2, m)
    return q1 - cross - ext1, q2 + cross - ext2, g1 + m.G_int + m.G_ext, g2 + m.G_int + m.G_ext
