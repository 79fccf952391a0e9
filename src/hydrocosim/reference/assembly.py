"""The monolithic model's assembly: each instance a unit of the ODE (its blocks of states in x, its inputs through
the connections, its outputs and rates), found in the reference module named as its model's FMU source
(reference/<model>.py beside models/<model>.py and fmu_src/<model>.py), and the evaluation of the scenario's
signals at one (t, x)."""
import importlib
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..models import MODELS

# state blocks, in this order in x: the links, the chamber pressures, the spools, the controllers' integrals, the
# supplies' stored volumes and quadratures
LINKS, PRESSURES, SPOOLS, INTEGRALS, SUPPLIES = range(5)


def unit_class(model):
    """The Unit class of a registered model (its reference module's UNIT), or None."""
    if model not in MODELS:
        return None
    try:
        module = importlib.import_module(f"{__package__}.{Path(MODELS[model].script).stem}")
    except ModuleNotFoundError:
        return None
    return getattr(module, "UNIT", None)


def table_of(inst, values):
    """(times, per channel the values) of a time table's table_n points used (as its FMU derives them)."""
    p, m = inst.parameter, int(inst.parameter("table_n"))
    times = [p(f"table_t[{i}]") for i in range(1, m + 1)]
    return times, [[p(f"{values}[{k},{i}]") for i in range(1, m + 1)] for k in range(1, inst.size + 1)]


class Unit:
    """One instance as a part of the ODE: its blocks of states in x, its inputs through the connections, the
    values the others and its rates need (core), its outputs (as its FMU computes them) and its rates."""
    blocks = ()  # (block, number of states) of this unit
    switching = False  # True: it has switches located as events of the ODE (reference.events)

    def __init__(self, inst):
        self.inst, self.name = inst, inst.name
        self.breaks = []  # times where an output has a kink
        self.offset = {}  # block -> index of its first state in x
        self.state_index = {}  # output variable -> index in x, for outputs that are states

    def placed(self):
        """Called once the blocks have their places in x."""

    def initial(self, signals):
        """The initial values of the unit's states, block by block ({block: [values]}); signals: an Evaluation
        at the start with the states of every unit that needs none (None when those are being found)."""
        return {}

    def tolerances(self, rtol):
        return {}

    def core(self, ev):
        return {}

    def outputs(self, ev):
        return dict(ev.core(self))

    def rates(self, ev):
        """{block: [d/dt of its states]}."""
        return {}


class Evaluation:
    """The scenario's signals at one (t, x): each unit's core computed once, when first asked for, through the
    connections (an output that is a state is read from x directly)."""

    def __init__(self, model, t, x):
        self.model, self.t, self.x = model, t, x
        self.cores, self.full = {}, {}

    def core(self, unit):
        c = self.cores.get(unit.name)
        if c is None:
            if unit.name in self.cores:
                raise InputError(f"{self.model.path}: reference: an algebraic loop through {unit.name}")
            self.cores[unit.name] = None
            c = self.cores[unit.name] = unit.core(self)
        return c

    def output(self, unit, var):
        i = unit.state_index.get(var)
        if i is not None:
            return self.x[i]
        c = self.core(unit)
        if var in c:
            return c[var]
        if unit.name not in self.full:
            self.full[unit.name] = unit.outputs(self)
        return self.full[unit.name][var]

    def input(self, unit, var):
        """The value of an input: its connection's source, or its fixed value."""
        src = self.model.feeds[unit.name].get(var)
        return self.model.fixed[unit.name][var] if src is None else self.output(src[0], src[1])


class MonolithicModel:
    """Every instance of the scenario as one ODE x' = f(t, x): x = (q, q' of every Mechanism; p1, p2 of every
    cylinder; the spool states; the controllers' integrals; each supply's stored volume and quadratures), each
    unit's states in the order of the scenario."""

    def __init__(self, scenario):
        self.scenario, self.path = scenario, scenario.path
        self.units = {name: self._unit(inst) for name, inst in scenario.instances.items()}
        self.feeds = {name: {} for name in self.units}
        across = {(inst.name, p.var(role)) for inst in scenario.instances.values() for p in inst.ports
                  for role in p.interface_roles()}
        for c in scenario.connections:
            if c.dst not in across:  # the interface models model a step, which this model does not have
                self.feeds[c.dst[0]][c.dst[1]] = (self.units[c.src[0]], c.src[1])
        self.fixed = {name: inst.values() for name, inst in scenario.instances.items()}
        self.breaks = {b for unit in self.units.values() for b in unit.breaks}
        self.order = self._place()
        self.switching = [unit for unit in self.units.values() if unit.switching]
        self.switch_count = 0  # the switches located so far

    def _unit(self, inst):
        if inst.model is None:
            raise InputError(f"{self.path}: instances.{inst.name}: an external FMU file ({inst.fmu_path.name}) cannot "
                             f"be part of the monolithic reference: its equations are not known to it")
        unit = unit_class(inst.model)
        if unit is None:
            raise InputError(f"{self.path}: instances.{inst.name}: model {inst.model} has no monolithic form")
        return unit(inst)

    def _place(self):
        """Give every unit's blocks their places in x: block by block, within a block in scenario order."""
        slots = sorted(((block, j, unit, size) for j, unit in enumerate(self.units.values())
                        for block, size in unit.blocks), key=lambda s: (s[0], s[1]))
        offset, order = 0, []
        for block, _, unit, size in slots:
            unit.offset[block] = offset
            order.append((unit, block, offset, size))
            offset += size
        self.size = offset
        for unit in self.units.values():
            unit.placed()
        return order

    def _gather(self, per_unit):
        x = np.zeros(self.size)
        for unit, block, offset, size in self.order:
            if size:
                x[offset:offset + size] = per_unit[unit.name][block]
        return x

    def initial_state(self):
        x = self._gather({name: unit.initial(None) for name, unit in self.units.items()})
        signals = Evaluation(self, self.scenario.settings.start_time, x)  # the spools start at their command
        return self._gather({name: unit.initial(signals) for name, unit in self.units.items()})

    def rhs(self, t, x):
        """x' = f(t, x): eq. 7 for the links, eqs. 4-5 or the general balance for the chambers, the spools and
        the controllers' integrals, coupled through the connections (Q = N s', q, qd, u)."""
        ev = Evaluation(self, t, x)
        f = self._gather({name: unit.rates(ev) for name, unit in self.units.items()})
        for unit in self.switching:
            if unit.sliding():
                unit.slide_rates(self, t, x, f)
        return f

    def outputs(self, t, x):
        """Every output variable of every instance, by '<instance>.<variable>', at state x."""
        ev = Evaluation(self, t, x)
        out = {}
        for name, unit in self.units.items():
            out.update({f"{name}.{var}": value for var, value in unit.outputs(ev).items()})
        return out

    def tolerances(self, rtol):
        """Absolute tolerances: rtol in rad and rad/s for the links, rtol x p_supply for the pressures, ..."""
        return self._gather({name: unit.tolerances(rtol) for name, unit in self.units.items()})
