"""The energy balance of a run after the valves close: kinetic + gravity + locked-fluid energy."""
import numpy as np

from .models.mechanism import chain
from .physics import dynamics as dyn


def energy_change(results, scenario, after):
    """(kinetic energy, change of the total energy since `after`) for the samples from `after` on.

    The locked-fluid energy of a chamber is -(p + E) V (physics.hydraulics.locked_chamber_energy), with a
    constant part E V of about 1e5 J: its change is taken as (p - p_a) V + (p_a + E)(V - V_a), which
    keeps the round-off far below the kinetic energy. Needs each Mechanism's E_kin and q[k] and each
    cylinder's p1, p2, vol1, vol2 recorded.
    """
    late = results.time >= after
    kinetic = np.zeros(int(late.sum()))
    change = np.zeros(int(late.sum()))
    for inst in scenario.instances.values():
        if inst.model == "Mechanism":
            links, gravity = chain(inst.values(), inst.size)
            e_kin = results[f"{inst.name}.E_kin"][late]
            qs = np.column_stack([results[f"{inst.name}.q[{k}]"][late] for k in range(1, inst.size + 1)])
            potential = np.array([dyn.potential_energy(links, list(q), gravity) for q in qs])
            kinetic += e_kin
            change += (e_kin - e_kin[0]) + (potential - potential[0])
        elif inst.model == "HydraulicCylinder":
            e = inst.parameter("E")
            for i in (1, 2):
                p, vol = results[f"{inst.name}.p{i}"][late], results[f"{inst.name}.vol{i}"][late]
                change -= (p - p[0]) * vol + (p[0] + e) * (vol - vol[0])
    return kinetic, change


def energy_drift(results, scenario, after):
    """Spread (max - min) of the total energy after `after`, over the largest kinetic energy there.

    Never divided by the total, whose constant part would hide any drift.
    """
    kinetic, change = energy_change(results, scenario, after)
    return float((change.max() - change.min()) / kinetic.max())
