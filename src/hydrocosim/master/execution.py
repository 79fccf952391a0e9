"""The execution loop: time, the communication points, Ctrl-C, statistics. Each step the algorithm steps the
coupled system, the outputs pass through the connections (in feedthrough order, or as read right after the
step, as libcosim does), the step control accepts it or repeats it from the saved FMU states, and the
observers record what was accepted."""
from __future__ import annotations

import math
import signal
import threading
import time
from contextlib import contextmanager

import numpy as np

from ..errors import SimulationError
from ..results import Results
from .manipulators import EnergyCorrection
from .observers import Diverged, DivergenceMonitor, EnergyMonitor, Progress, Recorder
from .step_control import AdaptiveStep, FixedGrid
from .stiffness import StiffnessMonitor
from .system import FmuError

SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextmanager
def interrupts():
    """Ctrl-C and SIGTERM noted, to be taken between steps: raised inside an FMU's Python code they would be a
    fatal error of that FMU. Yields the list the signal numbers are appended to; both handlers are restored."""
    caught, previous = [], {}
    if threading.current_thread() is threading.main_thread():
        for signum in SIGNALS:
            previous[signum] = signal.signal(signum, lambda signum, frame: caught.append(signum))
    try:
        yield caught
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler if handler is not None else signal.SIG_DFL)


class Execution:
    """One run of a coupled system under an algorithm, a step control and observers."""

    def __init__(self, system, algorithm, progress=None, notify=None):
        self.system, self.algorithm = system, algorithm
        self.settings = st = system.scenario.settings
        self.recorder, self.energy = Recorder(system.scenario), EnergyMonitor(system.scenario)
        self.divergence = DivergenceMonitor(system.scenario)
        self.stiffness = StiffnessMonitor(system.scenario, algorithm, notify)
        self.observers = [self.recorder, self.energy, self.divergence, self.stiffness]
        if progress is not None:
            self.observers.append(Progress(progress, st.start_time, st.stop_time))
        self.control = AdaptiveStep(st, self.energy) if st.adaptive else FixedGrid(st)
        self.correction = EnergyCorrection(system.scenario, self.energy.joints) if st.energy_correction else None
        if self.correction:
            system.manipulators.append(self.correction)
        self.steps = self.iterations = self.unconverged = self.reduced = 0
        self.step_range = [math.inf, 0.0]  # the smallest and largest accepted step
        self.order = st.extrapolation if algorithm.hold_order is None else algorithm.hold_order

    def run(self) -> Results:
        """Simulate to the stop time; Results with complete=False if an FMU refused a step or Ctrl-C came."""
        st, system = self.settings, self.system
        wall0 = time.perf_counter()
        t, error, phase = st.start_time, None, "initialization"
        stop = st.stop_time - 1e-12 * max(1.0, abs(st.stop_time))
        with interrupts() as interrupted:
            try:
                system.initialize(st.start_time, st.stop_time, self.order)
                self.algorithm.start(system)
                for observer in self.observers:
                    observer.started(system, t)
                phase = "step"
                while t < stop and not interrupted:
                    t = self.advance(t)
            except FmuError as refused:  # an FMU call failed: keep what was computed
                error = f"{phase} at t = {t:.9g} s failed: {refused}{self.divergence.diagnosis()}"
            except Diverged as diverged:  # stopped before garbage is computed for long
                error = str(diverged)
        if interrupted and error is None and t < stop:
            how = "terminated (SIGTERM)" if interrupted[0] == signal.SIGTERM else "interrupted"
            error = f"{how} at t = {t:.9g} s"
        results = self.results(error, bool(interrupted), time.perf_counter() - wall0)
        results.stats["signal"] = interrupted[0] if interrupted else None
        return results

    def advance(self, t):
        """One accepted communication step from t (repeated smaller where the step control says so)."""
        system, control = self.system, self.control
        rollback = control.rollback or self.algorithm.needs_rollback
        while True:
            t_next = control.next_time(t, self.steps)
            h = t_next - t
            system.checkpoint = system.save() if rollback else None
            try:
                accepted = self.try_step(t, h)
            finally:
                if system.checkpoint:
                    system.release(system.checkpoint)
                system.checkpoint = None
            if accepted:
                self.steps += 1
                return t_next

    def try_step(self, t, h):
        """The algorithm's step, the communication point t + h, the step control's verdict."""
        system, control = self.system, self.control
        try:
            result = self.algorithm.step(system, t, h)
            system.settle()
        except FmuError:
            if not control.retry(h):
                raise
            system.rollback()  # a refused step is a rejected step: retry smaller
            return False
        values = np.zeros(system.n_connections)
        if self.settings.propagation == "feedthrough":
            system.propagate(values)
            self.communicated(t + h)
        else:  # what the peers record: the outputs as read right after the step
            self.communicated(t + h)
            system.transfer(values)
        residual = self.energy.measure(system.history.latest, values, result.held, h)
        if not control.accept(system, t, h, values, result.held, residual):
            system.rollback()
            return False
        self.step_range = [min(self.step_range[0], h), max(self.step_range[1], h)]
        self.iterations += result.iterations
        self.unconverged += not result.converged
        self.reduced += result.order is not None and result.order < self.order
        if self.correction is not None:
            self.correction.observe(residual)
        self.energy.add(residual, system.history.latest, values, result.held, h)
        self.algorithm.accepted(system, t, h, values, result)
        system.history.push(values, t + h)
        for observer in self.observers:
            observer.accepted(system, t + h)
        return True

    def supply_stats(self):
        """The supply-consumer bonds' share of the energy residual and the energy they carried, where there are."""
        if len(self.energy.bonds) == len(self.energy.joints):
            return {}
        return {"supply_energy_residual": self.energy.supply_total, "supply_energy_carried": self.energy.supply_carried}

    def communicated(self, t):
        for observer in self.observers:
            observer.communicated(self.system, t)

    def results(self, error, interrupted, wall):
        st, rec = self.settings, self.recorder
        fmu_time = self.system.fmu_time
        stats = {"steps": len(rec.times) - 1, "step": st.step, "algorithm": st.algorithm, "adaptive": st.adaptive,
                 "step_min": self.step_range[0] if self.steps else st.step, "step_max": self.step_range[1],
                 "extrapolation": self.order, "propagation": st.propagation, "choices": self.algorithm.report(),
                 "iterations": self.iterations, "unconverged_steps": self.unconverged,
                 "reduced_order_steps": self.reduced,
                 "rejected_steps": getattr(self.control, "rejected", 0), "energy_residual": self.energy.total,
                 **self.supply_stats(), "stiffness": self.stiffness.summary(),
                 "wall_time": wall, "fmu_time": fmu_time, "master_time": wall - fmu_time, "error": error,
                 "interrupted": interrupted}
        return Results(np.array(rec.times), rec.names, np.array(rec.rows), stats, complete=error is None)


def co_simulate(scenario, fmus=None, fmu_dir=None, progress=None, archives=None, notify=None) -> Results:
    """Run the scenario as a co-simulation; raise SimulationError with the partial Results attached on failure.

    fmus: {instance: FMU file}; by default the scenario's own files and the built-in models built into
    fmu_dir (hydrocosim.build.fmu_paths). archives: {FMU file: fmi2.FmuArchive} already unpacked, reused and
    left open. notify(message): where the stiffness check's warning goes (default: warnings.warn)."""
    from .. import plugins
    from .system import CoupledSystem
    if fmus is None:
        from ..build import DEFAULT_FMU_DIR, fmu_paths
        fmus = fmu_paths(scenario, fmu_dir or DEFAULT_FMU_DIR)
    st = scenario.settings
    algorithm = plugins.algorithm_class(st.algorithm)(st, **st.algorithm_options)
    system = CoupledSystem(scenario, fmus, archives=archives)
    try:
        results = Execution(system, algorithm, progress, notify).run()
    finally:
        system.close()
    if not results.complete:
        raise SimulationError(results.stats["error"], results)
    return results
