"""Build the FMUs from fmu_src/ with pythonfmu, bundling the physics core into their resources.

An FMU is rebuilt only when its sources changed: a digest of everything that goes into it is kept
beside it (`<id>.fmu.sha256`).
"""
import hashlib
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import warnings
import zipfile
from pathlib import Path

import pythonfmu
from pythonfmu.builder import FmuBuilder

from .errors import BuildError, InputError
from .models import MODELS

PACKAGE_DIR = Path(__file__).resolve().parent
DEFAULT_FMU_DIR = Path("build") / "fmus"

# the core travels under its own name: a host that imports the FMUs before hydrocosim itself (libcosim,
# a C host) must not see a partial `hydrocosim` package on sys.path
CORE_PACKAGE = "hydrocosim_fmu_core"
BUNDLED = ("physics", "models")  # the subpackages of hydrocosim that travel in every FMU
COMMON = "hydrocosim_fmu_common"



def fmu_source_dir():
    """fmu_src/: inside the installed package (wheel) or at the top of the source tree."""
    for candidate in (PACKAGE_DIR / "fmu_src", PACKAGE_DIR.parents[1] / "fmu_src"):
        if (candidate / f"{COMMON}.py").is_file():
            return candidate
    raise InputError("FMU sources (fmu_src/) not found: install hydrocosim from its source tree")


def _stage(model, size, stage):
    """Copy what the FMU needs into stage, files as they are: the core package (hydrocosim.physics and .models
    under hydrocosim_fmu_core, with fmu_src/core_package.py as its __init__), the Slave template, the model's
    FMU class (as hydrocosim_fmu_<its file>), pythonfmu's entry script (fmu_src/entry.py, the same in every FMU)
    and the one data file it reads, its model and size. Returns (entry script path, project file paths)."""
    src = fmu_source_dir()
    spec = MODELS[model]
    pkg = stage / CORE_PACKAGE
    for sub in BUNDLED:
        (pkg / sub).mkdir(parents=True)
        for f in sorted((PACKAGE_DIR / sub).glob("*.py")):
            shutil.copy2(f, pkg / sub)
    shutil.copy2(src / "core_package.py", pkg / "__init__.py")
    shutil.copy2(src / f"{COMMON}.py", stage)
    module = stage / f"hydrocosim_fmu_{Path(spec.script).stem}.py"
    shutil.copy2(src / spec.script, module)
    identifier = spec.identifier(size)
    script = stage / f"{identifier.lower()}_entry.py"  # a name of its own: pythonfmu imports it by that name
    shutil.copy2(src / "entry.py", script)
    record = script.with_suffix(".txt")
    record.write_text(f"{model}{'' if size is None else f' {size}'}\n")
    (stage / RUNTIME_FILE).write_text(python_runtime_record()[0])
    return script, [pkg, stage / f"{COMMON}.py", module, record, stage / RUNTIME_FILE]


STATUS_LAYER = ("fmi2_functions.c", "python_runtime.c", "python_runtime.h")
LINUX_BINARIES = "binaries/linux64"
RUNTIME_FILE = "python_runtime.txt"


def python_runtime_record():
    """resources/python_runtime.txt: where the FMU's C layer looks first for the Python that built it, in a
    host with no Python in it (the shared libpython and the installation's home)."""
    version = f"{sys.version_info[0]}.{sys.version_info[1]}"
    names = [sysconfig.get_config_var(k) for k in ("INSTSONAME", "LDLIBRARY")]
    dirs = [sysconfig.get_config_var("LIBDIR"), os.path.join(sys.base_prefix, "lib")]
    multiarch = sysconfig.get_config_var("MULTIARCH")
    if multiarch:
        dirs.append(os.path.join(sysconfig.get_config_var("LIBDIR") or "", multiarch))
    libraries = []
    for d in dirs:
        for name in names:
            path = os.path.join(d or "", name or "")
            if name and name.endswith((".so", ".so.1.0")) and os.path.isfile(path) and \
                    os.path.realpath(path) not in map(os.path.realpath, libraries):
                libraries.append(path)
    lines = ["# the Python that built this FMU (hydrocosim.build); the FMU's C layer loads it in a host that",
             "# has no Python in it. Other places it looks: $HYDROCOSIM_PYTHON, $PYTHONHOME, the soname.",
             f"version = {version}", f"home = {sys.base_prefix}"] + [f"library = {p}" for p in libraries]
    return "\n".join(lines) + "\n", bool(libraries)


def c_compiler():
    """The C compiler for the status layer: $CC, else cc or gcc on PATH, else None (Linux only)."""
    if not sys.platform.startswith("linux"):
        return None
    return os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")


def _layer_key():
    """What the compiled status layer depends on: its source and the compiler."""
    h = hashlib.sha256(str(c_compiler()).encode())
    for name in STATUS_LAYER:
        h.update((fmu_source_dir() / name).read_bytes())
    return h.hexdigest()


def _compile_status_layer(out_dir):
    """fmu_src/fmi2_functions.c and python_runtime.c compiled against fmpy's FMI 2.0 headers, once per source and
    compiler (kept in out_dir); its path, or None without a compiler."""
    compiler = c_compiler()
    if compiler is None:
        warnings.warn("no C compiler (set CC, or put cc or gcc on PATH): the FMUs are built with pythonfmu's "
                      "binary alone, so a refused call returns fmi2Discard or fmi2Fatal instead of fmi2Error",
                      stacklevel=2)
        return None
    out = out_dir / f".status_layer-{_layer_key()[:16]}.so"
    if out.is_file():
        return out
    import fmpy
    partial = out.with_suffix(".part")
    cmd = [*compiler.split(), "-std=c99", "-O2", "-fPIC", "-shared", "-fvisibility=hidden", "-Wall", "-Wextra",
           f"-I{Path(fmpy.__file__).resolve().parent / 'c-code'}", "-o", str(partial),
           *(str(fmu_source_dir() / name) for name in STATUS_LAYER if name.endswith(".c")), "-ldl", "-lpthread"]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        said = next((line for line in done.stderr.splitlines() if "error" in line), done.stderr.strip()[:300])
        raise BuildError(f"compiling fmu_src/{STATUS_LAYER[0]} failed: {compiler} exited with {done.returncode}"
                         f"{': ' + said if said else ''} (CC names the compiler)")
    partial.replace(out)
    return out


def _insert_status_layer(fmu, identifier, layer):
    """The FMU's Linux binary becomes <identifier>_pythonfmu.so, loaded by the status layer in its place."""
    binary = f"{LINUX_BINARIES}/{identifier}.so"
    rewritten = fmu.with_name(fmu.name + ".tmp")
    with zipfile.ZipFile(fmu) as old, zipfile.ZipFile(rewritten, "w", zipfile.ZIP_DEFLATED) as new:
        for info in old.infolist():
            data = old.read(info)
            if info.filename == binary:
                new.writestr(f"{LINUX_BINARIES}/{identifier}_pythonfmu.so", data)
                new.write(layer, binary)
            else:
                new.writestr(info, data)
    rewritten.replace(fmu)


def _digest(stage, model, size):
    h = hashlib.sha256(f"{model}:{size}:pythonfmu {pythonfmu.__version__}".encode())
    h.update(_layer_key().encode())
    for f in sorted(p for p in stage.rglob("*") if p.suffix in (".py", ".txt") and "__pycache__" not in p.parts):
        h.update(str(f.relative_to(stage)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def writable_folder(folder, option):
    """The folder, created if need be, after a check that files can be written there; else InputError naming
    the option (the check comes before any simulation, so that no result is computed only to be lost)."""
    folder = Path(folder)
    created = [p for p in (folder, *folder.parents) if not p.exists()]  # left as they were after the check
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".hydrocosim_write_check_"):
            pass
    except OSError as error:
        raise InputError(f"{option} {folder}: cannot write there ({error.strerror or error})") from None
    finally:
        for path in created:
            if path.is_dir():
                path.rmdir()
    return folder


def build_fmu(model, size=None, out_dir=DEFAULT_FMU_DIR, force=False):
    """Build (or reuse, when up to date) the FMU of model with its build-time size; returns its path."""
    if model not in MODELS:
        raise InputError(f"unknown model {model!r}: allowed are {', '.join(MODELS)}")
    if (size is None) != (MODELS[model].size_attribute is None):
        raise InputError(f"model {model!r} {'needs' if size is None else 'takes no'} a size")
    out_dir = Path(out_dir)
    identifier = MODELS[model].identifier(size)
    target = out_dir / f"{identifier}.fmu"
    stamp = out_dir / f"{identifier}.fmu.sha256"
    with tempfile.TemporaryDirectory(prefix="hydrocosim_build_") as tmp:
        stage = Path(tmp)
        script, files = _stage(model, size, stage)
        digest = _digest(stage, model, size)
        if not force and target.is_file() and stamp.is_file() and stamp.read_text().strip() == digest:
            return target
        if not FmuBuilder.has_binary():
            raise BuildError(f"pythonfmu was imported from {Path(pythonfmu.__file__).parent}, a copy without its "
                               "binaries (an FMU's resources?): build the FMUs before loading FMUs in this process")
        writable_folder(out_dir, "--fmu-dir")
        partial = out_dir / f".{identifier}.fmu.part"
        saved_path = list(sys.path)
        try:
            FmuBuilder.build_FMU(script, dest=partial.with_suffix(".fmu"), project_files=files,
                                 canGetAndSetFMUstate=True, canSerializeFMUstate=True)
        finally:
            sys.path[:] = saved_path
            for name, module in list(sys.modules.items()):  # the build imported the staged copies
                if str(getattr(module, "__file__", None) or "").startswith(str(stage)):
                    del sys.modules[name]
        layer = _compile_status_layer(out_dir)
        if layer is not None:
            _insert_status_layer(partial.with_suffix(".fmu"), identifier, layer)
        partial.with_suffix(".fmu").replace(target)
        stamp.write_text(digest + "\n")
    return target


def build_all(requirements=None, out_dir=DEFAULT_FMU_DIR, force=False):
    """Build every (model, size) in requirements (default: every model at its default size); returns
    {(model, size): path}."""
    if requirements is None:
        requirements = [(name, spec.default_size) for name, spec in MODELS.items()]
    return {(m, s): build_fmu(m, s, out_dir, force) for m, s in requirements}


def fmu_paths(scenario, fmu_dir=DEFAULT_FMU_DIR, force=False):
    """{instance name: FMU file} of a scenario: its own files as given, the built-in models built (or reused)."""
    built = build_all(sorted({(i.model, i.size) for i in scenario.instances.values() if i.model},
                             key=lambda ms: (ms[0], ms[1] or 0)), fmu_dir, force)
    return {i.name: Path(i.fmu_path) if i.fmu_path else built[(i.model, i.size)] for i in scenario.instances.values()}
