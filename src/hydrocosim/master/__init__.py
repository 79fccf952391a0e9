"""The co-simulation master, split as libcosim splits it: the execution loop (execution.py), algorithms
behind one small interface (algorithm.py; the built-in ones in algorithms.py), step control
(step_control.py), observers that record (observers.py), manipulators that adjust inputs before a step
(manipulators.py), and the coupled system they act on (system.py, with the hold rule in hold.py, the
interface solvers in coupling.py and the scenario's feedthrough order and power bonds in topology.py)."""
from .algorithm import Algorithm, StepResult
from .execution import Execution, co_simulate
from .system import CoupledSystem, FmuError
from .topology import power_bonds, propagation_levels

__all__ = ["Algorithm", "StepResult", "Execution", "co_simulate", "CoupledSystem", "FmuError", "power_bonds",
           "propagation_levels"]
