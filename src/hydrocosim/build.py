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


def _stage(model, size, stage, compiled=None):
    """Copy what the FMU needs into stage, files as they are: the core package (hydrocosim.physics and .models
    under hydrocosim_fmu_core, with fmu_src/core_package.py as its __init__; with compiled, the folder of the
    compiled physics modules, their extension modules in hydrocosim_fmu_core/_compiled/), the Slave template,
    the model's FMU class (as hydrocosim_fmu_<its file>), pythonfmu's entry script (fmu_src/entry.py, the same
    in every FMU) and the one data file it reads, its model and size. Returns (entry script path, project file
    paths)."""
    src = fmu_source_dir()
    spec = MODELS[model]
    pkg = stage / CORE_PACKAGE
    for sub in BUNDLED:
        (pkg / sub).mkdir(parents=True)
        for f in sorted((PACKAGE_DIR / sub).glob("*.py")):
            shutil.copy2(f, pkg / sub)
    shutil.copy2(src / "core_package.py", pkg / "__init__.py")
    if compiled is not None:
        (pkg / COMPILED).mkdir()
        sums = []
        for f in sorted(compiled.glob(f"*{_extension_suffix()}")):
            shutil.copy2(f, pkg / COMPILED)
            sums.append(f"{hashlib.sha256(f.read_bytes()).hexdigest()}  {f.name}\n")
        (pkg / COMPILED / "SHA256SUMS").write_text("".join(sums))  # a damaged copy is not loaded (core_package)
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


# ---------------------------------------------------------------- the compiled build of the physics core
# The physics modules with a Cython .pxd beside them (their C-double declarations) are compiled, from the
# unchanged .py, into extension modules that travel in hydrocosim_fmu_core/_compiled/; the FMU loads them in
# place of the .py (fmu_src/core_package.py) and falls back to the .py, saying so, where they do not load.
COMPILED = "_compiled"
PURE_ENV = "HYDROCOSIM_PURE"  # set (not 0): every build is pure, as with `hydrocosim build --pure`
# IEEE double semantics as in Python: no contraction into fused multiply-adds, no fast math, pow() called as Python
# calls it (the compiler would take x * x for pow(x, 2.0), which differs from C's pow in the last bit now and then);
# Python's division (ZeroDivisionError, the sign of % and //) and indexing
CORE_CFLAGS = ("-O2", "-ffp-contract=off", "-fno-fast-math", "-fno-builtin-pow", "-fwrapv", "-fno-strict-aliasing",
               "-fPIC", "-shared", "-s")
CYTHON_DIRECTIVES = "language_level=3,cdivision=False,boundscheck=True,wraparound=True,infer_types=False"
PURE_HINT = f"`hydrocosim build --pure` or {PURE_ENV}=1 builds without trying"


COMPILED_LINKS = 6  # the unrolled planar recursions compiled: 1 to this many links (beyond, the generated Python)


def compiled_modules():
    """The physics modules the compiled build compiles: those with a .pxd beside them, and the generated one of
    unrolled_sources."""
    from .physics.unrolled import COMPILED as unrolled
    return sorted(p.stem for p in (PACKAGE_DIR / "physics").glob("*.pxd")) + [unrolled]


def unrolled_sources():
    """(.py, .pxd) of the compiled build's module of physics.unrolled's functions, planar_mass_and_bias_<n> and
    planar_rate_and_terms_<n> for n = 1 to COMPILED_LINKS: the generated sources as they are, with math.cos,
    math.sin and math.sqrt called as such (C's, by the .pxd's cimport) and every local a C double."""
    import ast
    import re

    from .physics.unrolled import planar_rate_source, planar_source
    py, pxd = ["import math\n"], ["cimport cython\nfrom libc cimport math\n"]
    for n in range(1, COMPILED_LINKS + 1):
        for generate, name, args in ((planar_source, "planar_mass_and_bias", "chain, q, qd, gravity"),
                                     (planar_rate_source, "planar_rate_and_terms", "chain, y, tau, gravity")):
            source = generate(n).replace("    cos, sin = math.cos, math.sin\n", "").replace(
                "    sqrt = math.sqrt\n", "")
            source = re.sub(r"\b(cos|sin|sqrt)\(", r"math.\1(", source).replace(f"def {name}(", f"def {name}_{n}(", 1)
            local = sorted({node.id for node in ast.walk(ast.parse(source))
                            if isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store)})
            py.append(f"\n\n{source}")
            pxd.append(f"@cython.locals({', '.join(f'{x}=cython.double' for x in local)})\n"
                       f"cpdef tuple {name}_{n}({args})\n")
    return "".join(py), "".join(pxd)


def _core_sources(name):
    """(.py, .pxd) text of a compiled module."""
    from .physics.unrolled import COMPILED as unrolled
    if name == unrolled:
        return unrolled_sources()
    return tuple((PACKAGE_DIR / "physics" / f"{name}{suffix}").read_text() for suffix in (".py", ".pxd"))


def _extension_suffix():
    return sysconfig.get_config_var("EXT_SUFFIX") or ".so"


def core_build(pure=None):
    """The key of the core an FMU gets: None for the pure build (pure, $HYDROCOSIM_PURE, or no C compiler or Cython,
    with a note), else what its compiled modules depend on (sources, Cython, compiler, flags, Python)."""
    if pure is None:
        pure = os.environ.get(PURE_ENV, "0") not in ("", "0")
    if pure:
        return None
    import importlib.util
    compiler = c_compiler()
    missing = "C compiler (CC, cc or gcc)" if compiler is None else \
        "Cython" if importlib.util.find_spec("Cython") is None else None
    if missing:
        warnings.warn(f"no {missing}: the FMUs are built with the pure Python physics core", stacklevel=2)
        return None
    import Cython
    h = hashlib.sha256(f"Cython {Cython.__version__} {compiler} {CORE_CFLAGS} {CYTHON_DIRECTIVES} "
                       f"{_extension_suffix()} {sys.version}".encode())
    for name in compiled_modules():
        for text in _core_sources(name):
            h.update(text.encode())
    return h.hexdigest()


def _core_cache(out_dir):
    """Where the compiled cores are kept, one folder per key, shared by every FMU folder: $HYDROCOSIM_CACHE, else
    $XDG_CACHE_HOME/hydrocosim (~/.cache/hydrocosim), else out_dir where those cannot be written."""
    home = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    for folder in (os.environ.get("HYDROCOSIM_CACHE"), os.path.join(home, "hydrocosim")):
        if folder:
            try:
                folder = writable_folder(folder, "HYDROCOSIM_CACHE")
            except InputError:
                continue
            folder.mkdir(parents=True, exist_ok=True)  # (the check leaves no folder it made)
            return folder
    out_dir = writable_folder(out_dir, "--fmu-dir")
    out_dir.mkdir(parents=True, exist_ok=True)
    return out_dir


def compile_core(key, out_dir):
    """The folder of the compiled physics modules of core_build's key, compiled once per key (_core_cache):
    Cython on the staged package (the .py with its .pxd), then the C compiler with CORE_CFLAGS."""
    cache = _core_cache(out_dir)
    out = cache / f"compiled_core-{key[:16]}"
    names = compiled_modules()
    if all((out / f"{name}{_extension_suffix()}").is_file() for name in names):
        return out
    with tempfile.TemporaryDirectory(prefix=".compiling_core-", dir=cache) as tmp:
        physics = Path(tmp) / CORE_PACKAGE / "physics"
        physics.mkdir(parents=True)
        (physics.parent / "__init__.py").write_text("")
        (physics / "__init__.py").write_text("")
        for name in names:
            for suffix, text in zip((".py", ".pxd"), _core_sources(name)):
                (physics / f"{name}{suffix}").write_text(text)
        cython = subprocess.run([sys.executable, "-m", "cython", "-X", CYTHON_DIRECTIVES,
                                 *(str(physics / f"{name}.py") for name in names)],
                                capture_output=True, text=True, cwd=tmp)
        if cython.returncode != 0:
            raise BuildError(f"Cython failed on the physics core ({PURE_HINT}): {cython.stderr.strip()[-600:]}")
        partial = Path(tmp) / "out"
        partial.mkdir()
        cmd = [*c_compiler().split(), *CORE_CFLAGS, f"-I{sysconfig.get_paths()['include']}"]
        jobs = [(name, subprocess.Popen([*cmd, "-o", str(partial / f"{name}{_extension_suffix()}"),
                                         str(physics / f"{name}.c")], stderr=subprocess.PIPE, text=True))
                for name in names]
        for name, job in jobs:
            said = job.communicate()[1]
            if job.returncode != 0:
                raise BuildError(f"compiling the physics module {name} failed ({PURE_HINT}): {said.strip()[-600:]}")
        try:
            partial.rename(out)  # at once: another process compiling the same key may have been first
        except OSError:
            if not out.is_dir():
                raise
    return out


STATUS_LAYER = ("fmi2_functions.c", "python_runtime.c", "python_runtime.h", "slave_calls.c", "slave_calls.h")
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
    partial = out.with_name(f"{out.name}.{os.getpid()}.part")  # per process: builds may run side by side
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
                if f"/{COMPILED}/" in info.filename:  # pythonfmu stores resources uncompressed
                    info.compress_type = zipfile.ZIP_DEFLATED
                new.writestr(info, data)
    rewritten.replace(fmu)


def _digest(stage, model, size, core=None):
    h = hashlib.sha256(f"{model}:{size}:pythonfmu {pythonfmu.__version__}".encode())
    h.update(f"core: {core or 'pure'}".encode())  # core_build's key: a pure and a compiled build differ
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
            try:
                path.rmdir()  # only while empty: a process sharing the folder may have written to it meanwhile
            except OSError:
                pass
    return folder


def build_fmu(model, size=None, out_dir=DEFAULT_FMU_DIR, force=False, pure=None):
    """Build (or reuse, when up to date) the FMU of model with its build-time size; returns its path. pure: the
    physics core as Python alone; default: compiled where a C compiler and Cython are (core_build)."""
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
        core = core_build(pure)
        digest = _digest(stage, model, size, core)
        if not force and target.is_file() and stamp.is_file() and stamp.read_text().strip() == digest:
            return _described(target, model, size)
        if not FmuBuilder.has_binary():
            raise BuildError(f"pythonfmu was imported from {Path(pythonfmu.__file__).parent}, a copy without its "
                               "binaries (an FMU's resources?): build the FMUs before loading FMUs in this process")
        writable_folder(out_dir, "--fmu-dir").mkdir(parents=True, exist_ok=True)
        layer = _compile_status_layer(out_dir)  # first: a compiler that cannot is its error, not the core's
        if core is not None:
            try:
                compiled = compile_core(core, out_dir)
            except BuildError as error:  # a compiler that cannot: the pure build, as without one
                warnings.warn(f"{error.args[0]}: the FMUs are built with the pure Python physics core", stacklevel=2)
                digest = _digest(stage, model, size, None)
            else:
                script, files = _stage(model, size, Path(tempfile.mkdtemp(dir=stage)), compiled)
        partial = out_dir / f".{identifier}.{os.getpid()}.part"  # per process: builds may run side by side
        saved_path = list(sys.path)
        try:
            FmuBuilder.build_FMU(script, dest=partial.with_suffix(".fmu"), project_files=files,
                                 canGetAndSetFMUstate=True, canSerializeFMUstate=True)
        finally:
            sys.path[:] = saved_path
            for name, module in list(sys.modules.items()):  # the build imported the staged copies
                if str(getattr(module, "__file__", None) or "").startswith(str(stage)):
                    del sys.modules[name]
        if layer is not None:
            _insert_status_layer(partial.with_suffix(".fmu"), identifier, layer)
        partial.with_suffix(".fmu").replace(target)
        stamp.write_text(digest + "\n")
    return _described(target, model, size)


def _described(fmu, model, size):
    """The FMU, with the OSP-IS model description of its ports beside it (<modelName>_OspModelDescription.xml)."""
    from .osp_model_description import write_model_description
    write_model_description(fmu, MODELS[model].ports(size))
    return fmu


def build_all(requirements=None, out_dir=DEFAULT_FMU_DIR, force=False, pure=None):
    """Build every (model, size) in requirements (default: every model at its default size); returns
    {(model, size): path}."""
    if requirements is None:
        requirements = [(name, spec.default_size) for name, spec in MODELS.items()]
    return {(m, s): build_fmu(m, s, out_dir, force, pure) for m, s in requirements}


def fmu_paths(scenario, fmu_dir=DEFAULT_FMU_DIR, force=False, pure=None):
    """{instance name: FMU file} of a scenario: its own files as given, the built-in models built (or reused)."""
    built = build_all(sorted({(i.model, i.size) for i in scenario.instances.values() if i.model},
                             key=lambda ms: (ms[0], ms[1] or 0)), fmu_dir, force, pure)
    return {i.name: Path(i.fmu_path) if i.fmu_path else built[(i.model, i.size)] for i in scenario.instances.values()}
