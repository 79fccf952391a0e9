"""The FMU classes of fmu_src/ as ordinary Python classes, without a build: each model's class imported from its
file, with the names it imports under in an FMU (hydrocosim_fmu_common, hydrocosim_fmu_core for this package's
physics and models, the same files the build copies), so that a test or a script can instantiate it and step it
in this process, as pythonfmu does in a host.

    from hydrocosim.slaves import Harness
    with Harness("HydraulicCylinder") as cyl:
        cyl.set(u=1e-6); cyl.step(0.0, 1e-3); cyl.get("p1")
"""
import importlib
import importlib.util
import sys
from pathlib import Path

from .build import fmu_source_dir

CORE = "hydrocosim_fmu_core"


def _alias_core():
    """hydrocosim_fmu_core and its submodules as this package's physics and models (unless an FMU loaded in this
    process has put its own copy of them there already)."""
    if CORE in sys.modules:
        return
    import types

    from . import models, physics
    core = types.ModuleType(CORE, "hydrocosim.physics and hydrocosim.models under the name they have in an FMU")
    core.__path__ = []
    sys.modules[CORE] = core
    for name, package in (("physics", physics), ("models", models)):
        setattr(core, name, package)
        sys.modules[f"{CORE}.{name}"] = package
        for module in list(sys.modules):
            if module.startswith(f"{package.__name__}."):
                sys.modules[f"{CORE}.{name}.{module[len(package.__name__) + 1:]}"] = sys.modules[module]
        for path in Path(package.__path__[0]).glob("[!_]*.py"):
            full = importlib.import_module(f"{package.__name__}.{path.stem}")
            sys.modules.setdefault(f"{CORE}.{name}.{path.stem}", full)


def _from_source(name):
    """The module `name` (hydrocosim_fmu_common, hydrocosim_fmu_<file>) from fmu_src/, once per process."""
    if name in sys.modules:
        return sys.modules[name]
    source = fmu_source_dir()
    file = source / (f"{name}.py" if name == "hydrocosim_fmu_common" else f"{name[len('hydrocosim_fmu_'):]}.py")
    spec = importlib.util.spec_from_file_location(name, file)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[name]
        raise
    return module


def fmu_class(model, size=None):
    """The FMU class of a registered model at a build-time size (Mechanism with size 3: Mechanism3)."""
    _alias_core()
    common = _from_source("hydrocosim_fmu_common")
    return common.model_class(model, size, load=_from_source)


class Harness:
    """One instance of an FMU class in this process, driven through the FMI calls' Python side: parameters and
    inputs by name, initialization, steps, outputs by name."""

    def __init__(self, model, size=None, parameters=None, name="in-process", start=0.0, stop=4.0):
        self.instance = fmu_class(model, size)(instance_name=name, resources=str(fmu_source_dir()), visible=False)
        self.vrs = {var.name: vr for vr, var in self.instance.vars.items()}
        self.instance.setup_experiment(start, stop)
        self.instance.enter_initialization_mode()
        self.set(**(parameters or {}))

    def set(self, **values):
        """Real or integer variables by name, in one call of each type, as a host batches them (set before
        start() for parameters)."""
        ints = {n: v for n, v in values.items() if isinstance(v, int) and not isinstance(v, bool)}
        reals = {n: float(v) for n, v in values.items() if n not in ints}
        for setter, group in ((self.instance.set_real, reals), (self.instance.set_integer, ints)):
            if group:
                setter([self.vrs[n] for n in group], list(group.values()))
        return self

    def start(self):
        self.instance.exit_initialization_mode()
        return self

    def step(self, t, h):
        """fmi2DoStep's Python side: True where the step was taken (else the instance logged why)."""
        return self.instance.do_step(t, h)

    def get(self, *names):
        values = self.instance.get_real([self.vrs[n] for n in names])
        return values[0] if len(names) == 1 else values

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.instance.terminate()
        return False
