"""The stiffness check: each bond's dimensionless numbers from the interface Jacobians, held against the region in
which the plan that couples it is accurate, with one warning that names the bond, the number and a plan that holds.

A joint bond (a cylinder's torque Q on joint j, the joint's rate back) has the stiffness K = dQ/dq of the locked
fluid and the damping D = dQ/dqd of the valve's throttling, the rod's friction and the end stops; the joint answers
with its compliance Minv (diagonal of M^-1). Held inputs cut the spring and the damper across a step: explicit
coupling integrates the damper like forward Euler, which overshoots once D Minv h passes 1, and the spring like
symplectic Euler (Gauss-Seidel) or forward Euler (Jacobi, which amplifies it by exp(K Minv h t / 2) over a time t).
A supply bond (the supply pressure one way, a consumer's flow back) has the consumer's conductance G = dQ/dp_s
against the supply's compliance C_s: an RC cut across the step, G h / C_s. The interface models (the cylinder's
joint model, the arm's actuator model, the supply's conductance) take these terms into the step, and the iterative
scheme solves them at the interface: there the numbers have no limit but that of the cylinder's joint model.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

from ..models.ports import ROTATIONAL
from .observers import Observer
from .topology import bonds, given_inputs, modelled


class StiffnessWarning(UserWarning):
    """A bond is stiffer than the chosen plan integrates accurately."""


# where a plan is accurate: (number, its limit, the power of h it scales with, why)
EXPLICIT_DAMPING = ("D Minv h", 0.5, 1, "explicit coupling overshoots a damper above 1")
SEQUENTIAL_SPRING = ("K Minv h^2", 0.7, 2, "Gauss-Seidel's hold of the fluid spring goes unstable near 1.35")
MODELLED_SPRING = ("K Minv h^2", 16.0, 2, "the interface models are measured to omega h = 4")
EXPLICIT_LINE = ("G h / C_s", 0.5, 1, "a held supply pressure overshoots the line above 1")
JACOBI_GROWTH = 0.1  # Jacobi's spring: at most this growth of energy, K Minv h T / (2 h^2), over the run


@dataclass
class Bond:
    """One bond and what its numbers are read from: (instance, variable) of K, D, Minv, or of G and C_s."""
    name: str
    kind: str              # "joint" or "supply"
    reads: dict            # number's factor -> (instance, variable)
    modelled: bool         # the interface models across it are connected
    ends: dict = field(default_factory=dict)  # its connections: effort, flow (and q: the joint angle's)
    last: dict = field(default_factory=dict)  # the numbers last reported

    def numbers(self, values, h):
        """{number: value} at the factors' values (by factor name) and the step h."""
        if self.kind == "joint":
            minv = abs(values["Minv"])
            return {"K Minv h^2": abs(values["K"]) * minv * h * h, "D Minv h": abs(values["D"]) * minv * h}
        c = values["C_s"]
        return {"G h / C_s": abs(values["G"]) * h / c if c > 0.0 else 0.0}

    def state_error(self, miss, scale, values, h):
        """What misses of the held effort and flow (absolute, by connection) make of the flow side's state within
        a step, relative to its scale: a joint's rate Minv h (dQ + K dq + D dqd), a supply's pressure
        h (dQ + G dp_s) / C_s."""
        e, f = self.ends["effort"], self.ends["flow"]
        if self.kind == "joint":
            q = self.ends.get("q")
            force = abs(miss[e]) + abs(values["K"]) * (abs(miss[q]) if q is not None else 0.0) + \
                abs(values["D"]) * abs(miss[f])
            return abs(values["Minv"]) * h * force / scale[f]
        c = values["C_s"]
        return h * (abs(miss[f]) + abs(values["G"]) * abs(miss[e])) / (c * scale[e]) if c > 0.0 else 0.0


def bonds_of(scenario):
    """The scenario's bonds (master.topology.bonds) whose ports give the variables of their numbers: a rotational
    flange's stiffness and damping on the effort side and the joint's compliance on the flow side; a hydraulic
    port's conductance on the flow side and the supply's compliance on the effort side."""
    given = given_inputs(scenario)
    out = []
    for b in bonds(scenario):
        (e, effort), (f, flow) = b.effort_side, b.flow_side
        ends = {"effort": b.effort, "flow": b.flow}
        if b.kind == ROTATIONAL:
            reads = {"K": (e, effort.var("stiffness")), "D": (e, effort.var("damping")),
                     "Minv": (f, flow.var("compliance"))}
            if b.angle is not None:
                ends["q"] = b.angle
            name, kind = f"{e}.{effort.var('torque')} -> {f}.{flow.var('torque')}", "joint"
        else:
            reads = {"G": (f, flow.var("conductance")), "C_s": (e, effort.var("compliance"))}
            name, kind = f"{e}.{effort.var('pressure')} -> {f}.{flow.var('pressure')}", "supply"
        if any(var is None for _, var in reads.values()):
            continue  # a port without the interface Jacobians: nothing to hold against
        out.append(Bond(name, kind, reads, all(modelled(b, given)), ends))
    return out


def limits(bond, algorithm, h, span):
    """[(number, limit, power of h, why)] of the plan coupling the bond: none where it is solved at the
    interface (an implicit algorithm), only the joint model's where the interface models are connected."""
    if getattr(algorithm, "implicit", False):
        return []
    if bond.kind == "supply":
        return [] if bond.modelled else [EXPLICIT_LINE]
    if bond.modelled:
        return [MODELLED_SPRING]
    if getattr(algorithm, "sequential", False):
        return [SEQUENTIAL_SPRING, EXPLICIT_DAMPING]
    # Jacobi: the spring's energy grows by K Minv h T / (2 h^2) over the span T; as a limit on K Minv h^2
    growth = ("K Minv h^2", JACOBI_GROWTH * 2.0 * h / span, 1, "Jacobi's held inputs amplify the fluid spring "
              "by exp(K Minv h t / 2) over a time t")
    return [growth, EXPLICIT_DAMPING]


def excess(bond, numbers, algorithm, h, span):
    """[(number / its limit, number, limit, power of h, why)] of the numbers above their limits, the worst first."""
    return sorted(((numbers[n] / lim, n, lim, p, why) for n, lim, p, why in limits(bond, algorithm, h, span)
                   if numbers.get(n, 0.0) > lim), reverse=True)


def holding_step(over, h):
    """The step that brings every number of over (excess's rows, of any bonds) within its limit."""
    return _round_down(h * min((1.0 / ratio) ** (1.0 / p) for ratio, _, _, p, _ in over))


def advice(bond, algorithm, h, over, hosted=False):
    """Plans that would hold: a step that brings every number within its limit (over: every bond's excess rows),
    the iterative scheme (or auto), the interface models across the bond (hosted: a host's fixed-step Jacobi, only
    a step or the models)."""
    out = []
    jacobi_spring = bond.kind == "joint" and not bond.modelled and not getattr(algorithm, "sequential", False)
    if not jacobi_spring:  # (a held spring under Jacobi wants another plan, not a step)
        out.append(f"--step {holding_step(over, h):.2g}")
    if hosted:
        return out + ([] if bond.modelled else ["the interface models across the bond (an export without "
                                                "--no-interface-models)"])
    if jacobi_spring and all(n != "K Minv h^2" or ratio * lim <= SEQUENTIAL_SPRING[1] for ratio, n, lim, _, _ in over):
        out.append("--algorithm gauss-seidel")
    if not getattr(algorithm, "implicit", False):
        out.append("--algorithm iterative (or auto)")
    if not bond.modelled:
        out.append("the interface models across the bond (as in scenarios/seed_three_link_impedance.toml)")
    return out


def _round_down(x):
    """x rounded down to two significant digits."""
    scale = 10.0 ** math.floor(math.log10(x)) / 10.0
    return math.floor(x / scale) * scale


class BondGauge:
    """Reads every bond's numbers from the FMUs, one get per instance."""

    def __init__(self, system, bonds):
        self.bonds = bonds
        wanted = {}
        for bond in bonds:
            for inst, var in bond.reads.values():
                wanted.setdefault(inst, []).append(var)
        self.plan = [(inst, sorted(set(names))) for inst, names in wanted.items()]
        self.plan = [(inst, names, system.instances[inst].vr(names)) for inst, names in self.plan]

    def values(self, system):
        """[(bond, {factor: value})] now."""
        values = {}
        for inst, names, vrs in self.plan:
            values.update(zip(((inst, n) for n in names), system.read(inst, vrs)))
        return [(b, {f: values[r] for f, r in b.reads.items()}) for b in self.bonds]

    def read(self, system, h):
        """[(bond, {number: value})] now, at step h."""
        return [(b, b.numbers(values, h)) for b, values in self.values(system)]


class StiffnessMonitor(Observer):
    """Reads each bond's numbers at the start and every EVERY accepted steps; reports a bond's numbers at the start
    and where they change by more than CHANGE times, and warns once, for the first bond outside the plan's region."""

    EVERY, CHANGE = 20, 2.0

    def __init__(self, scenario, algorithm, notify=None):
        st = scenario.settings
        self.judge_start = not st.adaptive  # an adaptive step is not the scenario's step for long
        self.algorithm, self.name, self.span = algorithm, st.algorithm, st.stop_time - st.start_time
        self.bonds = bonds_of(scenario)
        self.enabled = st.stiffness_check != "off" and bool(self.bonds)
        self.accepted_why = st.stiffness_accepted  # the scenario's reason for keeping its plan: no warning
        self.notify = notify or (lambda message: warnings.warn(message, StiffnessWarning, stacklevel=2))
        self.reports, self.warnings = [], []  # (t, bond, numbers); the warning messages
        self.worst = {b.name: {} for b in self.bonds}  # number -> (largest value, its time)
        self.count, self.gauge = 0, None

    def started(self, system, t):
        if self.enabled:
            self.gauge = BondGauge(system, self.bonds)
            self.check(system, t, system.scenario.settings.step, judge=self.judge_start)

    def accepted(self, system, t):
        self.count += 1
        if self.enabled and self.count % self.EVERY == 0:
            times = system.history.times
            self.check(system, t, times[0] - times[1])

    def check(self, system, t, h, judge=True):
        found = []
        for bond, numbers in self.gauge.read(system, h):
            worst = self.worst[bond.name]
            for n, x in numbers.items():
                if x > worst.get(n, (-1.0, t))[0]:
                    worst[n] = (x, t)
            if changed(bond.last, numbers, self.CHANGE):
                bond.last = numbers
                self.reports.append((t, bond.name, numbers))
            over = excess(bond, numbers, self.algorithm, h, self.span)
            if over:
                found.append((bond, over))
        if judge and found and not self.warnings:
            message = warning(found, self.algorithm, self.name, h, t)
            self.warnings.append(message)
            if not self.accepted_why:
                self.notify(message)

    def summary(self):
        """{bond: {number: (largest, at time)}} with the reports and the warnings, for the run statistics."""
        return {"bonds": self.worst, "reports": self.reports, "warnings": self.warnings,
                "accepted": self.accepted_why}


def changed(last, numbers, factor, floor=1e-3):
    """Whether a bond's numbers moved by factor or more since they were last reported (below floor a number
    counts as floor: its changes there mean nothing for any plan)."""
    if not last:
        return True
    for n, x in numbers.items():
        a, b = max(x, floor), max(last.get(n, 0.0), floor)
        if max(a / b, b / a) >= factor:
            return True
    return False


def warning(found, algorithm, name, h, t=None, hosted=False):
    """The warning for the stiffest of the bonds outside the plan's region, found: [(bond, excess rows)]."""
    bond, over = max(found, key=lambda item: item[1][0][0])
    ratio, n, lim, _, why = over[0]
    everything = [row for _, rows in found for row in rows]
    plans = advice(bond, algorithm, h, everything, hosted)
    plans = ", ".join(plans[:-1]) + f" or {plans[-1]}" if len(plans) > 1 else plans[0]
    plan = f"{name}{' with interface models' if bond.modelled else ''}"
    when = "" if t is None else f" at t = {t:.6g} s"
    more = f"; {len(found) - 1} more bond{'s' if len(found) > 2 else ''} outside it" if len(found) > 1 else ""
    return (f"stiffness: bond {bond.name}: {n} = {ratio * lim:.3g}{when}, above {lim:.3g}, where {plan} is accurate "
            f"({why}){more}; a plan that would hold: {plans}")


def start_warnings(scenario, fmus, algorithm):
    """The stiffness check of a host's plan at its start, without running it: the FMUs initialized, each bond's
    numbers at the scenario's step against the algorithm's region; the warning for the first bond outside it (with
    how many others are), as a list (an export's: its host runs the plan)."""
    from .system import CoupledSystem
    st = scenario.settings
    bonds = bonds_of(scenario)
    if not bonds or st.stiffness_check == "off" or st.stiffness_accepted:
        return []
    system = CoupledSystem(scenario, fmus, logging_on=False)
    try:
        system.initialize(st.start_time, st.stop_time, 0)
        span = st.stop_time - st.start_time
        found = [(b, over) for b, numbers in BondGauge(system, bonds).read(system, st.step)
                 if (over := excess(b, numbers, algorithm, st.step, span))]
        return [warning(found, algorithm, st.algorithm, st.step, st.start_time, hosted=True)] if found else []
    finally:
        system.close()
