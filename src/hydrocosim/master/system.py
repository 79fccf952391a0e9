"""The coupled system: a scenario's FMU instances and their connections, what an algorithm acts on.

An algorithm sees the units by name, the connections by index (values are numpy arrays over all
connections), the history of connection values with its hold rule, and the FMU calls it needs: set a unit's
inputs, step it, read its outputs, roll the whole system back to the state saved before the step.
"""
from __future__ import annotations

import numpy as np

from ..fmi2 import FmuArchive, FmuCallError, FmuInstance
from .hold import History
from .processes import RemoteInstance, WorkerProcess, placement
from .topology import propagation_levels, start_values

FmuError = FmuCallError  # what an FMU call that is refused raises


class CoupledSystem:
    """The instances of a scenario, loaded from the FMU files given for them (nothing is built here); with
    scenario.settings.processes above 1, spread over that many processes (this one and workers)."""

    def __init__(self, scenario, paths: dict, archives: dict | None = None, logging_on: bool = True):
        self.scenario = scenario
        self.units = list(scenario.instances)  # in declaration order
        self.order = scenario.settings.order or self.units  # the Gauss-Seidel order
        self.connections = scenario.connections
        self.n_connections = len(scenario.connections)
        self.log = []  # (status, message) of every FMU of the run
        self.manipulators = []  # adjust held inputs before they are set (EnergyCorrection)
        self.history = None  # from initialize()
        self.checkpoint = None  # FMU states saved before the current step, when the execution rolls back
        self.levels = propagation_levels(scenario)
        self.at_start = start_values(scenario)  # connections held at their value at the step's start
        self._at_start = frozenset(self.at_start)
        self._shared = dict(archives or {})  # unpacked by the caller, left open
        self._archives, self.instances, self.workers = {}, {}, []
        where = placement(scenario, scenario.settings.processes)
        try:
            self.workers = [WorkerProcess(k, self.log) for k in range(1, scenario.settings.processes)]
            for name in self.units:
                path = paths[name]
                archive = self._shared.get(path) or self._archives.get(path)
                if archive is None:
                    archive = self._archives[path] = FmuArchive(path)
                k = where[name]
                self.instances[name] = (RemoteInstance(self.workers[k - 1], archive, name, logging_on) if k else
                                        FmuInstance(archive, name, logging_on, log=self.log))
        except BaseException:
            self.close()
            raise
        for worker in self.workers:  # as an instance's clock, which starts after fmi2Instantiate
            worker.waited = 0.0
        self._remote = frozenset(name for name in self.units if where[name])
        self._remote_first = sorted(self.units, key=lambda name: name not in self._remote)
        self._read_after_step = scenario.settings.propagation == "after-step"
        self._plan()

    def _plan(self):
        """The batched calls of a step, made once: per instance, the connections of each call with its RealGroup
        (one fmi2GetReal or fmi2SetReal, its arrays built here)."""
        conns, fmus = self.connections, self.instances
        self.src_vr = [fmus[c.src[0]].vr([c.src[1]])[0] for c in conns]
        self.dst_vr = [fmus[c.dst[0]].vr([c.dst[1]])[0] for c in conns]
        self._groups = {}

        def by_instance(indices, end):
            groups = {}
            for i in indices:
                groups.setdefault(getattr(conns[i], end)[0], []).append(i)
            return [(name, np.array(idx, dtype=int), fmus[name].real_group(
                [self.src_vr[i] if end == "src" else self.dst_vr[i] for i in idx])) for name, idx in groups.items()]

        self.level_plan = [(by_instance(lv, "src"), by_instance(lv, "dst")) for lv in self.levels]
        self._inputs = {name: by_instance([i for i, c in enumerate(conns) if c.dst[0] == name], "dst")
                        for name in self.units}
        self._outputs = {name: by_instance([i for i, c in enumerate(conns) if c.src[0] == name], "src")
                         for name in self.units}
        self._into = {name: [int(i) for _, idx, _ in self._inputs[name] for i in idx] for name in self.units}
        # what is read of each unit at every communication point (its connected outputs, then what observers
        # register), in one fmi2GetReal: [value references, their RealGroup or None, FmuInstance.calls after its
        # last read, the values it read]
        self._point = {name: [[], None, None, None] for name in self.units}
        sources = {}
        for i, c in enumerate(conns):
            sources.setdefault(c.src[0], []).append(i)
        self._transfer_plan = [(name, np.array(idx, dtype=int), self.every_point(name, [self.src_vr[i] for i in idx]))
                               for name, idx in sources.items()]

    # -- what an algorithm uses ------------------------------------------------------------------------
    def inputs_of(self, name: str) -> list[int]:
        """The connections into unit `name`."""
        return self._into[name]

    def source(self, i: int) -> str:
        """The unit connection i comes from."""
        return self.connections[i].src[0]

    def extrapolated(self, t: float, h: float, order: int | None = None) -> np.ndarray:
        """Every connection held over [t, t + h] by the hold rule on past communication points (of the history's
        order, or a lower one), those read at the step's start at their latest value."""
        return self.start_held(self.history.combine(self.history.weights(t, h, fresh=False, order=order)))

    def start_held(self, held: np.ndarray) -> np.ndarray:
        """held with the connections read at the step's start set to their value there (in place)."""
        if self.at_start:
            held[self.at_start] = self.history.latest[self.at_start]
        return held

    def held_at_start(self, i: int) -> bool:
        """Whether connection i is read at the step's start: no hold rule, no fresh value within the step."""
        return i in self._at_start

    def set_inputs(self, name: str, held: np.ndarray, h: float) -> None:
        """Set unit `name`'s connected inputs from held[connection], after the manipulators adjusted held."""
        for manipulator in self.manipulators:
            manipulator.adjust(name, held, h)
        for _, idx, group in self._inputs[name]:
            group.set(held[idx])

    def do_step(self, name: str, t: float, h: float) -> None:
        """Step unit `name` from t. Before a unit of this process steps, what is queued to the workers is posted, so
        that their units step meanwhile."""
        if self.workers and name not in self._remote:
            for worker in self.workers:
                worker.flush()
        self.instances[name].do_step(t, h)

    def outputs(self, name: str) -> dict[int, float]:
        """{connection: value} of unit `name`'s connected outputs, as they are now."""
        out = {}
        for _, idx, group in self._outputs[name]:
            out.update(zip(idx.tolist(), group.get().tolist()))
        return out

    def outputs_into(self, name: str, values: np.ndarray) -> None:
        """values[connection] = unit `name`'s connected outputs, as they are now."""
        for _, idx, group in self._outputs[name]:
            values[idx] = group.get()

    def step_all(self, held: np.ndarray, t: float, h: float) -> None:
        """Every unit stepped from t with its inputs held at held: those in worker processes first, so that they step
        while this process steps its own, each in declaration order. A refusal is the first unit's to refuse, in
        declaration order, once every worker has answered."""
        refused = []
        try:
            for name in self._remote_first:
                self.set_inputs(name, held, h)
                self.do_step(name, t, h)
                if self._read_after_step and name in self._remote:
                    self._point_group(name).prefetch()  # in the step's batch: the next call on it is this read
        except FmuError as error:
            refused.append(error)
        self.settle(refused)

    def settle(self, refused=()) -> None:
        """Wait for every call queued to a worker process; raise the first refusal among them and `refused`, in
        declaration order. The execution settles after every algorithm's step: a unit's refusal is its step's."""
        refused = list(refused)
        for worker in self.workers:
            try:
                worker.settle()
            except FmuError as error:
                refused.append(error)
        if refused:
            raise min(refused, key=lambda error: self.units.index(error.instance)
                      if error.instance in self.units else -1)

    def rollback(self) -> None:
        """Back to the FMU states saved before the current step (the execution saves them for algorithms
        and step controls that need them)."""
        self.restore(self.checkpoint)

    # -- communication points --------------------------------------------------------------------------
    def propagate(self, values: np.ndarray) -> np.ndarray:
        """Get every connected output and set its inputs, level by level through direct feedthrough."""
        for gets, sets in self.level_plan:
            for _, idx, group in gets:
                values[idx] = group.get()
            for _, idx, group in sets:
                group.set(values[idx])
        return values

    def transfer(self, values: np.ndarray) -> np.ndarray:
        """Get every connected output first, then set every input (as libcosim does): no feedthrough. The gets are
        each unit's point read (one call, shared with the recorder's), the sets each unit's own input groups, which
        set_inputs then finds already set where the hold keeps them."""
        for name, idx, positions in self._transfer_plan:
            values[idx] = self.point_values(name)[positions]
        for name in self.units:
            for _, idx, group in self._inputs[name]:
                group.set(values[idx])
        return values

    def every_point(self, name: str, vrs: list) -> np.ndarray:
        """Value references of unit `name` read at every communication point: they join its point read; returns
        their positions in point_values(name)."""
        point = self._point[name]
        wanted = point[0]
        wanted.extend(vr for vr in dict.fromkeys(vrs) if vr not in wanted)
        point[1] = None  # the group made anew, with them, at the next read
        return np.array([wanted.index(vr) for vr in vrs], dtype=int)

    def point_values(self, name: str) -> np.ndarray:
        """The values of unit `name`'s point read now: one fmi2GetReal, none where no FMI call has reached the unit
        since the last one (valid until the next point_values of the unit)."""
        point, fmu = self._point[name], self.instances[name]
        self._point_group(name)
        if point[2] != fmu.calls:
            point[3] = point[1].get()
            point[2] = fmu.calls
        return point[3]

    def _point_group(self, name):
        point = self._point[name]
        if point[1] is None:
            point[1], point[2] = self.instances[name].real_group(point[0]), None
        return point[1]

    def read(self, name: str, vrs: list) -> np.ndarray:
        """The values of unit `name`'s value references vrs now (its RealGroup made at the first read)."""
        key = (name, tuple(vrs))
        group = self._groups.get(key) or self._groups.setdefault(key, self.instances[name].real_group(vrs))
        return group.get()

    def initialize(self, t0: float, t_end: float, order: int) -> np.ndarray:
        """Initialization mode: parameters and fixed inputs set, connected inputs given their initial values,
        then the communication point t0; the history starts there."""
        for fmu in self.instances.values():
            fmu.enter_initialization(t0, t_end)
        for inst in self.scenario.instances.values():
            fmu = self.instances[inst.name]
            for values in (inst.parameters, inst.inputs):
                reals = [(k, v) for k, v in values.items() if inst.variables[k].type == "Real"]
                ints = [(k, v) for k, v in values.items() if inst.variables[k].type == "Integer"]
                if reals:
                    fmu.set_real(fmu.vr([k for k, _ in reals]), [float(v) for _, v in reals])
                if ints:
                    fmu.set_integer(fmu.vr([k for k, _ in ints]), [int(v) for _, v in ints])
        values = self.propagate(np.zeros(self.n_connections))  # connected inputs in initialization mode
        for fmu in self.instances.values():
            fmu.exit_initialization()
        values = self.propagate(values)
        self.history = History(values, t0, order)
        return values

    # -- FMU states ------------------------------------------------------------------------------------
    def save(self) -> dict:
        return {name: fmu.get_state() for name, fmu in self.instances.items()}

    def restore(self, saved: dict) -> None:
        for name, state in saved.items():
            self.instances[name].set_state(state)

    def release(self, saved: dict) -> None:
        for name, state in saved.items():
            self.instances[name].free_state(state)

    @property
    def fmu_time(self) -> float:
        """Wall time spent inside FMU calls so far: this process's own, and its waits for the worker processes."""
        return (sum(fmu.fmu_time for fmu in self.instances.values() if isinstance(fmu, FmuInstance))
                + sum(worker.waited for worker in self.workers))

    def close(self) -> None:
        for fmu in self.instances.values():
            fmu.free()
        for worker in self.workers:
            worker.close()
        for archive in self._archives.values():
            archive.close()
