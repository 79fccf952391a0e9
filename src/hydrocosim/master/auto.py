"""`auto`: the cheapest plan expected to meet error_tolerance, chosen step by step from the bonds' stiffness numbers
(master.stiffness) and the explicit pass's interface defect.

Gauss-Seidel with a second-order hold is the cheap plan; the iterative scheme (also at order 2: its zero-order
hold is implicit Euler at the interface, which damps the fluid's oscillations and with them the pressures) costs
two to five passes a step. Gauss-Seidel is taken where every bond is inside its explicit region and its interface
defect (how far the inputs it held are from the hold rule on the values it produced, relative) is within
error_tolerance; the iterative scheme where a bond leaves the region (friction near rest, a stop) or the defect
grows, until both are back, with some margin, for DWELL steps. A finer step for Gauss-Seidel is told, not taken:
the communication grid is the scenario's.
"""
import numpy as np

from .algorithm import Algorithm
from .algorithms import GaussSeidel, Iterative
from .stiffness import BondGauge, bonds_of, limits


class Auto(Algorithm):
    """Gauss-Seidel where it is accurate, the iterative scheme where a bond is too stiff for it."""

    hold_order, sequential = 2, True
    DWELL, MAX_DWELL = 10, 640  # steps the iterative scheme is kept at least; doubled at each early return
    MARGIN = 0.8   # back to Gauss-Seidel only below this share of each limit

    def __init__(self, settings, **options):
        super().__init__(settings, **options)
        self.explicit, self.implicit_plan = GaussSeidel(settings), Iterative(settings)
        self.mode, self.kept, self.dwell = None, 0, self.DWELL
        self.counts = {"gauss-seidel": 0, "iterative": 0}
        self.switches = []  # (t, plan, why)
        self.gauge = None

    @property
    def needs_rollback(self):
        return self.mode == "iterative"

    @property
    def implicit(self):  # what the stiffness monitor holds the bonds against
        return self.mode == "iterative"

    def start(self, system):
        self.gauge = BondGauge(system, bonds_of(system.scenario))
        st = system.scenario.settings
        why = self.too_stiff(system, st.step, 1.0)
        self.choose(st.start_time, *(("iterative", why) if why else ("gauss-seidel", "every bond inside the "
                                                                                    "explicit region")))

    def step(self, system, t, h):
        self.counts[self.mode] += 1
        self.kept += 1
        return (self.implicit_plan if self.mode == "iterative" else self.explicit).step(system, t, h)

    def accepted(self, system, t, h, values, result):
        if self.mode == "gauss-seidel":
            why = self.too_stiff(system, h, 1.0)
            defect = self.defect(system, t, h, values, result.held)
            if why is None and defect > self.settings.error_tolerance and len(system.history.times) > 2:
                why = f"its interface defect {defect:.2g} is above error_tolerance {self.settings.error_tolerance:g}"
                self.dwell = min(2 * self.dwell, self.MAX_DWELL)  # back off: each return to it was too early
            elif why is None:
                if self.kept >= self.MAX_DWELL:
                    self.dwell = self.DWELL
                return
            self.choose(t + h, "iterative", why)
        elif self.kept >= self.dwell and self.too_stiff(system, h, self.MARGIN) is None:
            self.choose(t + h, "gauss-seidel", "every bond inside the explicit region")

    def too_stiff(self, system, h, share):
        """Why a bond is too stiff for Gauss-Seidel at step h (a number above share of its limit), or None."""
        for bond, numbers in self.gauge.read(system, h):
            for n, lim, _, _ in limits(bond, self.explicit, h, 1.0):
                if numbers[n] > share * lim:
                    return f"bond {bond.name}: {n} = {numbers[n]:.3g} above {share * lim:.3g}"
        return None

    def defect(self, system, t, h, values, held):
        """The explicit step's local error estimate: the miss of each held input (the hold rule on the new values
        less the value held; 0 where the step used the fresh value of a source stepped before), relative to its
        scale, or across a bond, what the misses made of the flow side's state (Bond.state_error); the RMS."""
        if not len(held):
            return 0.0
        hist = system.history
        w = hist.weights(t, h, fresh=True)
        target = system.start_held(w[0] * values + hist.combine(w[1:]))
        scale = hist.scale(target)
        miss = target - held
        errors = np.abs(miss) / scale
        for bond, factors in self.gauge.values(system):
            errors[list(bond.ends.values())] = 0.0
            errors[bond.ends["flow"]] = bond.state_error(miss, scale, factors, h)
        return float(np.sqrt(np.mean(errors ** 2)))

    def choose(self, t, plan, why):
        if plan != self.mode:
            self.mode, self.kept = plan, 0
            self.switches.append((t, plan, why))

    def report(self):
        total = sum(self.counts.values()) or 1
        lines = [f"auto: gauss-seidel for {self.counts['gauss-seidel']} steps, iterative for "
                 f"{self.counts['iterative']} ({100 * self.counts['iterative'] / total:.0f} %), hold order 2, "
                 f"{len(self.switches) - 1} switches"]
        lines += [f"auto at t = {t:.6g} s: {plan}: {why}" for t, plan, why in self.switches[:3]]
        if len(self.switches) > 3:
            lines.append(f"auto: {len(self.switches) - 3} more switches")
        return lines
