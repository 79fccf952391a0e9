"""Observers: what the execution tells at each communication point and each accepted step, and what they
keep: the recorded variables, the energy at the power bonds, progress."""
import math

import numpy as np

from .topology import power_bonds, supply_bonds


class Observer:
    """Told of the start, of every communication point reached (the step may still be rejected) and of every
    accepted step."""

    def started(self, system, t):
        pass

    def communicated(self, system, t):
        pass

    def accepted(self, system, t):
        pass


class Recorder(Observer):
    """The scenario's recorded variables at every accepted communication point."""

    def __init__(self, scenario):
        self.names = [f"{i}.{v}" for i, v in scenario.record]
        self.times, self.rows, self.pending = [], [], None
        self.plan = None

    def started(self, system, t):
        plan = {}
        for j, (inst, var) in enumerate(system.scenario.record):
            plan.setdefault(inst, ([], []))
            plan[inst][0].append(j)
            plan[inst][1].append(system.instances[inst].vr([var])[0])
        self.plan = [(inst, np.array(cols, dtype=int), system.every_point(inst, vrs))
                     for inst, (cols, vrs) in plan.items()]
        self.communicated(system, t)
        self.accepted(system, t)

    def communicated(self, system, t):
        row = np.empty(len(self.names))
        for inst, cols, positions in self.plan:
            row[cols] = system.point_values(inst)[positions]
        self.pending = row

    def accepted(self, system, t):
        self.times.append(t)
        self.rows.append(self.pending)


def bond_residuals(bonds, start, end, held, h):
    """Energy residual of each power bond over a step: what the effort side gave (its own torque, the
    flow it was held at) minus what the flow side received (the torque it was held at, its own rate).
    bonds: the index arrays of the bonds' effort and flow connections."""
    e, f = bonds
    given = 0.5 * (start[e] + end[e]) * held[f] * h
    received = held[e] * 0.5 * (start[f] + end[f]) * h
    return given - received


class EnergyMonitor(Observer):
    """The energy residual at the power bonds, per step and in total: the cylinder-joint bonds (torque x joint
    rate) first, then the supply-consumer bonds (supply pressure x supply-port flow), whose share of the total
    and the energy they carried are kept apart as well."""

    def __init__(self, scenario):
        self.joints = power_bonds(scenario)
        self.bonds = self.joints + supply_bonds(scenario)
        self._index = (np.array([e for e, _ in self.bonds], dtype=int), np.array([f for _, f in self.bonds], dtype=int))
        self.total = self.supply_total = self.supply_carried = 0.0

    def measure(self, start, end, held, h):
        """Each bond's residual over a step from start to end values, the inputs held at held."""
        return bond_residuals(self._index, start, end, held, h)

    def error(self, residual, start, end, held, h, rtol):
        """ECCO-style scaled error: the bond residuals against the energy the bonds carried in the step."""
        if not self.bonds:
            return 0.0
        carried = sum(abs(held[e] * 0.5 * (start[f] + end[f]) * h) for e, f in self.bonds)
        return float(np.sum(np.abs(residual)) / (rtol * carried + 1e-12))

    def add(self, residual, start=None, end=None, held=None, h=0.0):
        self.total += float(residual.sum())
        n = len(self.joints)
        if len(self.bonds) > n:
            self.supply_total += float(residual[n:].sum())
            self.supply_carried += sum(abs(held[e] * 0.5 * (start[f] + end[f]) * h) for e, f in self.bonds[n:])


class Diverged(Exception):
    """The coupling diverges: the message names the connection, the time, the growth and what to do."""


ADVICE = ("use a smaller step (--step), the interface models across the cylinder-joint bonds (as in "
          "scenarios/seed_three_link_impedance.toml), or --algorithm iterative")


class DivergenceMonitor(Observer):
    """Watches the efforts of the power bonds (the cylinders' torques on the joints) for the growth of a
    diverging coupling: one that outgrows, step after step, the largest value it had before (each of the last
    RUN steps by at least STEP times, by FACTOR over them). A motion that begins grows once, not step after
    step; a torque, unlike a rate starting from rest or an opening at zero, is no round-off at the start."""

    RUN, STEP, FACTOR = 3, 3.0, 1e3
    NOISE = 1e-6  # of the largest value of its unit: below, a connection's value is round-off, not a signal

    def __init__(self, scenario):
        self.connections = scenario.connections
        self.watched = [e for e, _ in power_bonds(scenario)]  # all in N.m
        self._watched = np.array(self.watched, dtype=int)
        self.peak, self.growth = [], []  # the largest |value| so far; per step (factor, connection)

    def started(self, system, t):
        self.peak = [abs(float(system.history.latest[i])) for i in self.watched]

    def accepted(self, system, t):
        if not self.watched:
            return
        latest = system.history.latest
        values = np.abs(latest[self._watched]).tolist()
        floor = self.NOISE * max(max(self.peak), max(values))
        worst, which = 0.0, self.watched[0]
        for k, (value, peak) in enumerate(zip(values, self.peak)):
            before = max(peak, floor)
            if before > 0.0 and value / before > worst:
                worst, which = value / before, self.watched[k]
            self.peak[k] = max(peak, value)
        self.growth = (self.growth + [(worst, which)])[-10:]
        last = self.growth[-self.RUN:]
        factor = math.prod(g for g, _ in last)
        if len(last) == self.RUN and all(g >= self.STEP for g, _ in last) and factor >= self.FACTOR:
            i = last[-1][1]
            raise Diverged(f"the coupling diverges at t = {t:.9g} s: {self.connections[i]} grew {factor:.3g} times "
                           f"over the last {self.RUN} steps, to {latest[i]:.4g}; {ADVICE}")

    def diagnosis(self):
        """After a failed step: what the recent growth says (a sentence to append, or "")."""
        factor = math.prod(max(g, 1.0) for g, _ in self.growth)
        if factor < 10.0:
            return ""
        c = self.connections[max(self.growth)[1]]
        return f"; the coupling was diverging ({c} and others grew {factor:.3g} times over the last " \
               f"{len(self.growth)} steps): {ADVICE}"


class Progress(Observer):
    """Calls progress(done, total) in simulated seconds after every accepted step."""

    def __init__(self, progress, t0, t_end):
        self.progress, self.t0, self.t_end = progress, t0, t_end

    def accepted(self, system, t):
        self.progress(t - self.t0, self.t_end - self.t0)
