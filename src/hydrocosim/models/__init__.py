"""The models this project builds as FMUs, declared once: one ModelSpec each, read by the FMUs, the build,
the scenario loader, the monolithic reference, the documentation and the tests.

Standard library only: bundled into every FMU (as hydrocosim_fmu_core.models).
"""
from collections.abc import Callable
from dataclasses import dataclass

from . import cylinder, joint_controller, joint_trajectory, mechanism, supply, valve_program
from .units import UNITS  # noqa: F401
from .variables import TABLE_SIZE, Var  # noqa: F401


def _no_problems(p):
    return []


@dataclass(frozen=True)
class ModelSpec:
    """One model: its FMU script in fmu_src/, its build-time size, its variables and its parameter check."""

    name: str
    script: str                   # fmu_src/<script>: the FMU class, named as the model
    variables: Callable           # size -> [Var]
    description: str              # one line for the documentation
    size_key: str | None = None        # the scenario's key for the size ("links"), None: no size
    size_attribute: str | None = None  # the FMU class attribute that holds it ("n_links")
    check: Callable = _no_problems        # parameter values -> [(name, what is allowed)], all parameters at once
    table_length: str | None = None    # a table parameter whose length in a scenario sets table_n
    default_size: int | None = None    # the size built by default (the paper's example: 3)

    def identifier(self, size=None):
        """FMU model identifier: the model name, with the build-time size appended (Mechanism3)."""
        return self.name if size is None else f"{self.name}{size}"

    def declare(self, size=None):
        """The variables of the model with this size."""
        return self.variables(size)


MODELS = {spec.name: spec for spec in (
    ModelSpec("HydraulicCylinder", "hydraulic_cylinder.py", cylinder.variables,
              "one valve-controlled cylinder G_k turning joint k (eqs. 1-6)", check=cylinder.problems),
    ModelSpec("Mechanism", "mechanism.py", mechanism.variables,
              "n rigid links on revolute joints, M(q) q'' + h(q, q') = Q (eq. 7)", "links", "n_links",
              default_size=3),
    ModelSpec("ValveProgram", "valve_program.py", valve_program.variables,
              "open-loop valve openings: the paper's triangular program or a table", "channels", "n_channels",
              valve_program.problems, "table_t", 3),
    ModelSpec("JointTrajectory", "joint_trajectory.py", joint_trajectory.variables,
              "joint targets and their rates from a time table", "channels", "n_channels",
              joint_trajectory.problems, "table_t", 3),
    ModelSpec("JointPositionController", "joint_position_controller.py", joint_controller.variables,
              "PID with feed-forward: joint targets to valve openings", "channels", "n_channels", default_size=3),
    ModelSpec("HydraulicSupply", "hydraulic_supply.py", supply.variables,
              "a flow-limited pump, relief valve and supply line feeding n consumers", "channels", "n_channels",
              supply.problems, default_size=3),
)}


def model_identifier(model, size=None):
    """FMU model identifier of a registered model: Mechanism3, HydraulicCylinder."""
    return MODELS[model].identifier(size)
