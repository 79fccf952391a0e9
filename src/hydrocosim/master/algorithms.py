"""The built-in coupling algorithms, each registered under its name (pyproject.toml, hydrocosim.algorithms)."""
import numpy as np

from .algorithm import Algorithm, StepResult
from .coupling import SOLVERS
from .system import FmuError


class Jacobi(Algorithm):
    """Every unit steps from the same communication point, its inputs held by the hold rule on past points."""

    def step(self, system, t, h):
        held = system.extrapolated(t, h)
        system.step_all(held, t, h)
        return StepResult(held)


class GaussSeidel(Algorithm):
    """The units step in the scenario's order, each holding the fresh end-of-step outputs of those stepped
    before it (with the past points, by the hold rule) and the extrapolated past of the others."""

    sequential = True
    _plan = (None, ())  # (the order, its plan)

    def step(self, system, t, h):
        hist = system.history
        w_fresh = hist.weights(t, h, fresh=True)
        explicit = system.extrapolated(t, h)
        held, fresh, past = np.zeros(system.n_connections), np.zeros(system.n_connections), None
        for name, from_fresh, from_past, feeds_later in self.plan(system):
            if len(from_fresh):
                if past is None:
                    past = hist.combine(w_fresh[1:])
                held[from_fresh] = w_fresh[0] * fresh[from_fresh] + past[from_fresh]
            held[from_past] = explicit[from_past]
            system.set_inputs(name, held, h)
            system.do_step(name, t, h)
            if feeds_later:  # the last units' outputs are read at the communication point
                system.outputs_into(name, fresh)
        return StepResult(held)

    def plan(self, system):
        """Per unit in the order (kept per order): its inputs held from fresh outputs (their source stepped before
        it, not read at the step's start), those held from the past, and whether its outputs feed a later unit."""
        order = tuple(system.order)
        if self._plan[0] != order:
            rank = {name: k for k, name in enumerate(order)}
            earlier = {name: [i for i in system.inputs_of(name) if rank.get(system.source(i), len(order)) < rank[name]]
                       for name in order}  # inputs from units stepped before
            feeding = {system.source(i) for inputs in earlier.values() for i in inputs}
            plan = []
            for name in order:
                fresh = [i for i in earlier[name] if not system.held_at_start(i)]
                past = [i for i in system.inputs_of(name) if i not in fresh]
                plan.append((name, np.array(fresh, dtype=int), np.array(past, dtype=int), name in feeding))
            self._plan = (order, plan)
        return self._plan[1]


class Iterative(Algorithm):
    """Strong coupling: the step is repeated with rollback until the held inputs equal the hold rule applied
    to the end-of-step outputs (within coupling_tolerance), the interface solver (IQN-ILS or Aitken) proposing
    each next iterate. An iterate an FMU refuses is backed off towards the last accepted one; a refused
    extrapolated predictor is replaced by the held last values. A step that does not converge, or that the
    FMUs refuse, is taken again with a hold rule of lower order (down to the zero-order hold, whose fixed point
    is the stablest), so that a large step works as typed."""

    needs_rollback = True
    implicit = True
    RESOLVED = 0.1  # a step resolves the interface if its fixed point is within this of the extrapolation

    def __init__(self, settings, **options):
        super().__init__(settings, **options)
        self.solver = SOLVERS[settings.coupling]()

    def step(self, system, t, h):
        refused = result = None
        for order in range(system.history.order, -1, -1):
            if refused is not None or result is not None:
                system.rollback()
            try:
                result = self.iterate(system, t, h, order)
            except FmuError as error:
                refused, result = error, None
                continue
            if result.converged and (order == 0 or self.resolved(system, t, h, result.held, order)):
                return result
        if result is None:
            raise refused
        return result

    def resolved(self, system, t, h, x, order):
        """Whether the hold polynomial of this order represents the interface over the step: its extrapolation
        from the past points lands within RESOLVED (relative) of the fixed point. Where it does not (a step
        long against the stiff coupling's period), a higher order amplifies rather than improves."""
        predicted = system.extrapolated(t, h, order)
        return bool(np.max(np.abs(x - predicted) / system.history.scale(x)) <= self.RESOLVED)

    def iterate(self, system, t, h, order):
        """The fixed point of one step under the hold rule of the given order."""
        st, hist = self.settings, system.history
        w_fresh = hist.weights(t, h, fresh=True, order=order)
        x = system.extrapolated(t, h, order)
        self.solver.reset()
        values = np.zeros(len(x))
        x_ok, defect = None, None  # the last iterate every FMU accepted; the first pass's defect
        for it in range(1, st.max_iterations + 1):
            if it > 1:
                system.rollback()
            try:
                system.step_all(x, t, h)
            except FmuError as refused:
                x = self.back_off(x, x_ok, hist.latest, refused)
                continue
            x_ok = x.copy()
            system.propagate(values)
            hx = system.start_held(w_fresh[0] * values + hist.combine(w_fresh[1:]))
            change = np.abs(hx - x) / hist.scale(hx)
            if it == 1:  # how far the explicit (Jacobi) pass is from its predictor, RMS relative
                defect = float(np.sqrt(np.mean(change ** 2)))
            if np.max(change) <= st.coupling_tolerance:
                return StepResult(x, it, order=order, defect=defect)
            x = self.solver.update(x, hx)
        if x_ok is None:
            raise FmuError("every unit", "fmi2DoStep", 3, ["no iterate of the step was accepted"])
        if not np.array_equal(x, x_ok):  # end on a step the FMUs completed
            system.rollback()
            system.step_all(x_ok, t, h)
        return StepResult(x_ok, st.max_iterations, converged=False, order=order, defect=defect)

    @staticmethod
    def back_off(x, x_ok, latest, refused):
        """The next iterate after a refused one: halfway to the last accepted one, or, if the predictor itself
        was refused, the held last values; if even those were refused, the step fails."""
        if x_ok is not None:
            return x_ok + 0.5 * (x - x_ok)
        if not np.array_equal(x, latest):
            return latest.copy()
        raise refused
