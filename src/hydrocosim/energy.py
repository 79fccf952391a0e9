"""Energy balances of a run: after the valves close, kinetic + gravity + locked-fluid energy; on a supply, what
the pump delivered against where it went."""
import numpy as np

from .models.mechanism import chain
from .physics import dynamics as dyn
from .physics import fluid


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


def integral(results, expression):
    """The trapezoidal integral over the run of a sampled power (an array over results.time)."""
    y = np.asarray(expression, dtype=float)
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(results.time)))


def _consumer_terms(results, inst):
    """Where the energy a cylinder drew at its supply port went (gauge, relative to its tank pressure), in J:
    its valve's throttling, leakage and port reliefs, friction and end stops, the compression of its chambers and
    the tank pressure on the rod's area. The rest is the work on the mechanism (docs/scenarios.md)."""
    p, r = inst.parameter, (lambda var: np.asarray(results[f"{inst.name}.{var}"]))  # noqa: E731
    pt, sd = p("p_tank"), r("sd")
    valve = integral(results, sum(r(f"P_loss_{e}") for e in ("P1", "1T", "P2", "2T")))
    p1, p2 = r("p1"), r("p2")
    leak = integral(results, r("Q_leak") * (p1 - p2) + p("G_ext1") * (p1 - pt) ** 2 + p("G_ext2") * (p2 - pt) ** 2)
    relief = integral(results, (p1 - pt) * r("Q_relief1") + (p2 - pt) * r("Q_relief2"))
    friction = integral(results, r("N_fric") * sd)
    stops = -integral(results, r("N_stop") * sd)
    mod = (p("E"), p("air_fraction"), p("p_atm"), p("kappa"), p("E_line"))
    stored = 0.0
    for i in (1, 2):
        pc, vol = r(f"p{i}"), r(f"vol{i}")
        mid, vmid = 0.5 * (pc[1:] + pc[:-1]), 0.5 * (vol[1:] + vol[:-1])
        modulus = np.array([fluid.effective_bulk_modulus(x, *mod) for x in mid])
        stored += float(np.sum((mid - pt) * vmid / modulus * np.diff(pc)))
    s = r("s")
    stored -= pt * (p("F1") - p("F2")) * (s[-1] - s[0])
    return {"valve": valve, "leakage and port reliefs": leak + relief, "friction": friction, "end stops": stops,
            "stored in the chambers": stored}


def supply_balance(results, scenario):
    """The energy balance of a run on HydraulicSupply units, in J: what the pumps delivered and where it went
    (relief valves, the supply lines' stored energy, each consumer's terms, the work on the mechanisms as the
    change of their kinetic and potential energy) and the residual. Needs the outputs of docs/scenarios.md's
    energy table recorded (the supplies' E_*, the cylinders' ports, pressures, volumes and rod forces, E_kin, q)."""
    first_last = lambda name: float(results[name][-1] - results[name][0])  # noqa: E731
    terms, fed = {"pump": 0.0, "relief valve": 0.0, "stored in the supply line": 0.0}, set()
    for inst in scenario.instances.values():
        if inst.model == "HydraulicSupply":
            terms["pump"] += first_last(f"{inst.name}.E_pump")
            terms["relief valve"] += first_last(f"{inst.name}.E_relief")
            terms["stored in the supply line"] += first_last(f"{inst.name}.E_stored")
            fed |= {c.dst[0] for c in scenario.connections if c.src == (inst.name, "p_s")}
    consumers = {}
    for name in sorted(fed):
        consumers[name] = _consumer_terms(results, scenario.instances[name])
    work = 0.0
    for inst in scenario.instances.values():
        if inst.model == "Mechanism":
            links, gravity = chain(inst.values(), inst.size)
            qs = [np.asarray(results[f"{inst.name}.q[{k}]"]) for k in range(1, inst.size + 1)]
            ends = [dyn.potential_energy(links, [q[j] for q in qs], gravity) for j in (0, -1)]
            work += first_last(f"{inst.name}.E_kin") + ends[1] - ends[0]
    spent = terms["relief valve"] + terms["stored in the supply line"] + work + \
        sum(sum(c.values()) for c in consumers.values())
    return {**terms, "consumers": consumers, "work on the mechanism": work, "residual": terms["pump"] - spent}


SUPPLY_COLUMNS = ("E_pump", "E_relief", "E_stored")
CONSUMER_COLUMNS = ("p1", "p2", "vol1", "vol2", "s", "sd", "N_fric", "N_stop", "Q_leak", "Q_relief1", "Q_relief2",
                    "P_loss_P1", "P_loss_1T", "P_loss_P2", "P_loss_2T")


def supply_missing(results, scenario):
    """The recorded columns supply_balance needs and the results lack (none: it can be computed)."""
    need = []
    for inst in scenario.instances.values():
        if inst.model == "HydraulicSupply":
            need += [f"{inst.name}.{v}" for v in SUPPLY_COLUMNS]
            fed = {c.dst[0] for c in scenario.connections if c.src == (inst.name, "p_s")}
            need += [f"{name}.{v}" for name in sorted(fed) for v in CONSUMER_COLUMNS]
        elif inst.model == "Mechanism":
            need += [f"{inst.name}.E_kin"] + [f"{inst.name}.q[{k}]" for k in range(1, inst.size + 1)]
    return [name for name in need if name not in results.names]


def supply_report(results, scenario):
    """The lines `hydrocosim run` prints for a run on HydraulicSupply units: the pump's energy and where it went,
    each term in J and in % of the pump's, and the residual; [] without a supply."""
    if not any(inst.model == "HydraulicSupply" for inst in scenario.instances.values()):
        return []
    missing = supply_missing(results, scenario)
    if missing:
        return [f"energy balance of the supply: not computed, not recorded: {', '.join(missing[:4])}"
                + (f" and {len(missing) - 4} more" if len(missing) > 4 else "")]
    b = supply_balance(results, scenario)
    pump = b["pump"]
    pct = lambda x: f"{x + 0.0:.4g} J ({100 * x / pump + 0.0:.3g} %)" if pump else f"{x + 0.0:.4g} J"  # noqa: E731
    lines = [f"energy balance of the supply: pump {pump:.4g} J = relief valve {pct(b['relief valve'])} + stored "
             f"in the line {pct(b['stored in the supply line'])} + work on the mechanism "
             f"{pct(b['work on the mechanism'])} + the consumers':"]
    for name, terms in b["consumers"].items():
        lines.append(f"  {name}: " + ", ".join(f"{k} {pct(v)}" for k, v in terms.items()))
    lines.append(f"  residual {pct(b['residual'])}")
    return lines
