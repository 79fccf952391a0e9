"""hydrocosim's physics core and model declarations, bundled into an FMU as hydrocosim_fmu_core (copies of
hydrocosim.physics and hydrocosim.models; the build copies this file as the package's __init__). Every
submodule is imported at once: the package is cached by name for the whole process, and another FMU's resources
folder, where it was found first, may be gone when a submodule is wanted."""
import importlib
import pkgutil

for _sub in ("physics", "models"):
    _package = importlib.import_module(f"{__name__}.{_sub}")
    for _module in pkgutil.iter_modules(_package.__path__):
        importlib.import_module(f"{_package.__name__}.{_module.name}")
