"""A cylinder's joint model across a step (docs/master.md) for the paper's chambers, in one function.

Over a step the joint moves as q'' = qdd_free + Minv Q while the chambers follow eqs. 4-5: Stormer-Verlet
substeps, each a half kick under Q = (p1 F1 - p2 F2) s' (eqs. 3, 6), a drift to the midpoint, the chambers'
exact step there with s and s' held (chamber_step_exact), a drift and a half kick. The FMU's general loop
(fmu_src/hydraulic_cylinder.py: any chamber model, the rod's friction, end stops and balancing) takes the same
steps; this is that loop for the paper's chambers and a bare rod, with every quantity a local, so that the
compiled build runs it with C doubles. It gives the general loop's bits (tests/test_interface_models.py).
"""
import math

from .hydraulics import chamber_step_exact, chamber_volumes, valve_sources
from .kinematics import cylinder_kinematics, generalized_force, rod_force


def paper_kick(qd, w, free, minv, p1, p2, f1, f2, sp):
    """q' after a half kick of weight w under qdd_free + Minv Q, Q = (p1 F1 - p2 F2) s' (eqs. 3, 6); the general
    loop adds the rod's N_stop - N_fric, here 0.0 (so a -0.0 force is 0.0 there too)."""
    return qd + w * (free + minv * generalized_force(rod_force(p1, p2, f1, f2) + 0.0 - 0.0, sp))


def paper_substeps(h, n, q, qd, sp, p1, p2, free, minv, geometry, chambers, u):
    """n substeps over h from the joint (q, q') with s' = sp at q and the chamber pressures (p1, p2), the rod
    bare; chambers: (F1, F2, V1, V2, E, mu, rho, p_supply, p_tank) of eqs. 4-5, u the valve's opening. Returns
    (p1, p2, q, q', vol1, vol2) at the step's end; n is at least 1."""
    a, L, b, d, c = geometry
    f1, f2, v1, v2, e, mu, rho, p_supply, p_tank = chambers
    src1, src2 = valve_sources(u, p_supply, p_tank)
    k = mu * abs(u) * math.sqrt(2.0 / rho)
    dt = h / n
    w = 0.5 * dt
    s = 0.0
    for _ in range(n):
        qd_half = paper_kick(qd, w, free, minv, p1, p2, f1, f2, sp)
        q_mid = q + 0.5 * dt * qd_half
        s, sp = cylinder_kinematics(q_mid, a, L, b, d, c)
        vol1, vol2 = chamber_volumes(s, v1, v2, f1, f2)
        if vol1 <= 0.0 or vol2 <= 0.0:
            raise ValueError("a chamber volume reaches zero within the step")
        sd = sp * qd_half
        p1 = chamber_step_exact(p1, dt, e / vol1, k, src1, -f1 * sd)
        p2 = chamber_step_exact(p2, dt, e / vol2, k, src2, f2 * sd)
        q = q + dt * qd_half
        s, sp = cylinder_kinematics(q, a, L, b, d, c)
        qd = paper_kick(qd_half, w, free, minv, p1, p2, f1, f2, sp)
    vol1, vol2 = chamber_volumes(s, v1, v2, f1, f2)
    return p1, p2, q, qd, vol1, vol2
