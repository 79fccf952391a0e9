"""hydrocosim's physics core and model declarations, bundled into an FMU as hydrocosim_fmu_core (copies of
hydrocosim.physics and hydrocosim.models; the build copies this file as the package's __init__). Every
submodule is imported at once: the package is cached by name for the whole process, and another FMU's resources
folder, where it was found first, may be gone when a submodule is wanted.

A compiled build carries, in _compiled/, extension modules of some physics modules (the same .py, compiled by
Cython with their .pxd's C doubles): they are imported in place of the .py. If one of them does not import (another
Python, a damaged file), the whole core is the pure Python one: `core` says which one this process runs, and
`fallback` why the compiled modules were not taken (the FMUs log it, hydrocosim_fmu_common)."""
import hashlib
import importlib
import importlib.machinery
import importlib.util
import pkgutil
import sys
from pathlib import Path

core = "pure"  # "compiled" where the physics modules in _compiled/ are the ones imported
fallback = None  # why the compiled modules were there but not taken


class _CompiledFinder:
    """Finds hydrocosim_fmu_core.physics.<name> as the extension module _compiled/<name><suffix>."""

    def __init__(self, files):
        self.files = files

    def find_spec(self, name, path=None, target=None):
        file = self.files.get(name)
        if file is None:
            return None
        return importlib.util.spec_from_file_location(
            name, file, loader=importlib.machinery.ExtensionFileLoader(name, str(file)))


def _import_all():
    for sub in ("physics", "models"):
        package = importlib.import_module(f"{__name__}.{sub}")
        for module in pkgutil.iter_modules(package.__path__):
            importlib.import_module(f"{package.__name__}.{module.name}")


def _compiled_files():
    """{module name: extension module file} of _compiled/, checked against the build's SHA256SUMS (a damaged
    file can end the process when it is loaded); raises ImportError for a damaged file or another Python's."""
    folder = Path(__file__).with_name("_compiled")
    if not folder.is_dir():
        return {}
    sums = dict(reversed(line.split("  ", 1)) for line in (folder / "SHA256SUMS").read_text().splitlines())
    suffix = importlib.machinery.EXTENSION_SUFFIXES[0]
    files = {}
    for name, digest in sorted(sums.items()):
        if not name.endswith(suffix):
            raise ImportError(f"{name} is not an extension module of this Python (*{suffix})")
        if hashlib.sha256((folder / name).read_bytes()).hexdigest() != digest:
            raise ImportError(f"{name} is damaged (not the file the build made)")
        files[f"{__name__}.physics.{name[:-len(suffix)]}"] = folder / name
    return files


def _load():
    global core, fallback
    try:
        files = _compiled_files()
    except (ImportError, OSError, ValueError) as error:  # ValueError: a damaged SHA256SUMS
        files, fallback = {}, f"{type(error).__name__}: {error}"
    if files:
        finder = _CompiledFinder(files)
        sys.meta_path.insert(0, finder)
        try:
            for name in files:  # those with no .py (physics.unrolled's compiled recursions) first
                if not Path(__file__).with_name("physics").joinpath(f"{name.rsplit('.', 1)[1]}.py").is_file():
                    importlib.import_module(name)
            _import_all()
            core = "compiled"
            return
        except Exception as error:  # noqa: BLE001 - any failure of the compiled modules: the pure ones instead
            fallback = f"{type(error).__name__}: {error}"
            for name in [n for n in sys.modules if n.startswith((f"{__name__}.physics", f"{__name__}.models"))]:
                del sys.modules[name]
        finally:
            sys.meta_path.remove(finder)
    _import_all()


_load()
