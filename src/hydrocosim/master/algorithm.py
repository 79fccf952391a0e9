"""The interface of a coupling algorithm: one communication step of the coupled system.

An algorithm is a class registered under the entry-point group `hydrocosim.algorithms` (see
hydrocosim.plugins and docs/algorithms.md). The execution creates it once per run from the scenario's
settings and the scenario's [simulation.algorithm_options], and calls step() for every communication step.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class StepResult:
    """What happened in one communication step."""
    held: np.ndarray        # the value each connection's input was held at over the step
    iterations: int = 0     # coupling iterations (passes over the units; 0: a single explicit pass)
    converged: bool = True  # False: an iterative scheme stopped at its iteration limit
    order: int | None = None  # the hold rule's order used, where the algorithm chose one below the scenario's
    defect: float | None = None  # the explicit pass's interface defect (relative), where the algorithm measured it


class Algorithm:
    """One communication step: set the inputs each unit is held at, step the units from t to t + h.

    step() uses the CoupledSystem it is given: system.extrapolated(t, h) (the hold rule on past points),
    system.history (the values at past points, hold weights with a fresh end value), system.set_inputs,
    system.do_step, system.outputs (or outputs_into, into an array), system.step_all, system.propagate, and
    system.rollback() to return to the FMU states saved before the step when needs_rollback is True. An FMU
    that refuses a call raises system FmuError; an algorithm may catch it and retry, or let it end the step
    (and, if the step control cannot retry it smaller, the run)."""

    needs_rollback = False  # True: the execution saves every FMU's state before each step
    implicit = False  # True: solves the bonds at the interface within a step (no stiffness limit of explicit coupling)
    sequential = False  # True: a unit sees the fresh outputs of those stepped before it (Gauss-Seidel)
    hold_order = None  # the hold rule's order this algorithm needs (None: the scenario's extrapolation)

    def __init__(self, settings, **options):
        if options:
            raise TypeError(f"{type(self).__name__} takes no options, got {sorted(options)}")
        self.settings = settings

    def start(self, system) -> None:
        """Once, after initialization, before the first step."""

    def step(self, system, t: float, h: float) -> StepResult:
        raise NotImplementedError

    def accepted(self, system, t: float, h: float, values, result: StepResult) -> None:
        """After a step from t to t + h was accepted, with the connection values at t + h (not yet in the
        history)."""

    def report(self) -> list[str]:
        """Lines for the run statistics: what the algorithm chose, where it chooses."""
        return []
