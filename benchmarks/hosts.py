"""What the benchmark and verification scripts share: one private FMU set, and one runner per host.

- Env: the FMUs every scenario of a script needs, built (or reused) once at the start and copied into a
  private directory; every scenario it loads is pinned to those copies, and as_files() gives a copy of a
  scenario that the exports write without building anything;
- run_master (this project's master, hydrocosim.master.co_simulate), run_libcosim (libcosim through
  libcosimpy on an OSP or SSP export), run_fmpy_ssp (fmpy's SSP runner), run_container (fmpy's container
  FMU through simulate_fmu): each returns {'wall', 'load', 'steps', 'rows' or 'results', 'status'};
- the floor of bare FMU calls: Probe (the stepping phase's clock and, optionally, every FMU call of the
  master counted and timed per instance), NoopUnits (the calls replayed on no-op FMUs, benchmarks/noop_fmu.py)
  and mirror_toml (the scenario with every unit replaced by a no-op FMU, for the master itself);
- log (progress to stderr), machine() and markdown() (the header of a table and the file it goes to).
"""
import dataclasses
import datetime
import math
import os
import platform
import shlex
import shutil
import sys
import time
from contextlib import ExitStack, contextmanager
from pathlib import Path

import numpy as np

from hydrocosim.build import build_all
from hydrocosim.errors import SimulationError
from hydrocosim.master import co_simulate
from hydrocosim.scenario import load_scenario, required_fmus

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
SEED = SCENARIOS / "seed_three_link.toml"
IMPEDANCE = SCENARIOS / "seed_three_link_impedance.toml"  # the seed with interface models
SYSTEMS = {"seed": SEED, "impedance": IMPEDANCE, "bench": SCENARIOS / "cylinder_bench.toml",
           "excavator": SCENARIOS / "excavator_dig_cycle.toml", "forestry": SCENARIOS / "forestry_crane_lift.toml"}
NOOP_SCRIPT = Path(__file__).resolve().parent / "noop_fmu.py"
JACOBI_AFTER = dict(algorithm="jacobi", extrapolation=0, propagation="after-step")
JACOBI_THROUGH = dict(algorithm="jacobi", extrapolation=0, propagation="feedthrough")
GS0 = dict(algorithm="gauss-seidel", extrapolation=0, propagation="feedthrough")
GS2 = dict(algorithm="gauss-seidel", extrapolation=2, propagation="feedthrough")


def log(*args):
    print(*args, file=sys.stderr, flush=True)


def machine():
    """Machine, CPU count, Python and fmpy, in one line."""
    import fmpy
    cpu = ""
    try:
        cpu = next((line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                    if line.startswith("model name")), "")
    except OSError:
        pass
    return (f"{platform.machine()}{f' ({cpu})' if cpu else ''}, {os.cpu_count()} CPUs, "
            f"Python {platform.python_version()}, fmpy {fmpy.__version__}")


def command_line(script):
    return " ".join(["python", f"benchmarks/{script}"] + [shlex.quote(a) for a in sys.argv[1:]])


def provenance(script, started, extra=""):
    """`command`, date, machine, how long the run took (the second line of every generated page)."""
    return (f"`{command_line(script)}`, {datetime.datetime.now().isoformat(timespec='seconds')}, {machine()}"
            f"{extra}; {time.perf_counter() - started:.0f} s in all. Every run in one process on the same FMU "
            f"files, built once at the start into a private directory.")


def markdown(lines, out, name):
    """Print the page and write it to out/name (when out is given); returns the path or None."""
    text = "\n".join(lines) + "\n"
    print(text)
    if out is None:
        return None
    path = Path(out) / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    log(f"wrote {path}")
    return path


# ---------------------------------------------------------------------------------------------- systems

CYLINDER = dict(d=0.395, F1=3.14e-4, F2=2.34e-4, V1=8.06e-5, V2=7.28e-5, mu=0.7, E=1.3e9, rho=800.0,
                p_supply=1.5e6, p_tank=1.0e5, p1_0=1.0e5, p2_0=1.0e5)


def _vec(values):
    return "[" + ", ".join(repr(float(x)) for x in values) + "]"


def _chain_instances(n):
    zeros = _vec([0.0] * n)
    lines = ["[instances.arm]", 'model = "Mechanism"', f"links = {n}",
             f"inputs = {{ K = {zeros}, D = {zeros}, dQdt = {zeros} }}", ""]
    for k in range(1, n + 1):
        a, L = ((-0.25, 0.0, 0.0), (0.0, 0.0, 0.0)) if k == 1 else ((0.55, 0.0, 0.0), (0.8, 0.0, 0.0))
        lines += [f"[instances.G{k}]", 'model = "HydraulicCylinder"', f"[instances.G{k}.parameters]",
                  f"a = {_vec(a)}", f"L = {_vec(L)}", f"b = {_vec((0.25, 0.08, 0.0))}"]
        lines += [f"{key} = {value!r}" for key, value in CYLINDER.items()] + [""]
    signs = [1.0 if k % 2 == 0 else -1.0 for k in range(n)]
    lines += ["[instances.program]", 'model = "ValveProgram"', f"channels = {n}", "[instances.program.parameters]",
              "program = 1", "U = 1.0e-6", "tau = 2.0", f"sign = {_vec(signs)}", ""]
    return lines


def chain_toml(n=10):
    """A planar n-link chain (the Mechanism's default links, q0 = 0), one cylinder per joint.

    Every cylinder has the same hinge geometry relative to its joint, a_{k-1} - L_{k-1} = (-0.25, 0, 0)
    (the seed's G2: a = (0.55, 0, 0), L = (0.8, 0, 0); joint 1, where L_0 = 0: a = (-0.25, 0, 0)), with the
    rod hinge b = (0.25, 0.08, 0) lifted off the link axis: with b = (0.25, 0, 0) the cylinder would lie
    along the link at q = 0, s'(0) = 0, and the chain would never move. At q = 0: s = 0.111 m,
    s' = -0.0395 m/rad, both chamber volumes positive. Valve program: triangular, signs alternating.
    """
    lines = [f'description = "{n}-link planar chain, one valve-controlled cylinder per joint (benchmarks)"',
             "connections = ["]
    for k in range(1, n + 1):
        lines.append(f'  ["arm.q[{k}]", "G{k}.q"], ["arm.qd[{k}]", "G{k}.qd"], ["G{k}.Q", "arm.Q[{k}]"], '
                     f'["program.u[{k}]", "G{k}.u"],')
    lines.append("]")
    order = ", ".join(['"program"'] + [f'"G{k}"' for k in range(1, n + 1)] + ['"arm"'])
    lines += ["", "[simulation]", "stop_time = 4.0", "step = 1e-3", 'algorithm = "gauss-seidel"', "extrapolation = 2",
              f"order = [{order}]", ""]
    lines += _chain_instances(n) + ["[reference]", "rtol = 1e-10", ""]
    return "\n".join(lines)


def _hinges(inst):
    return [tuple(inst.parameter(f"{name}[{i}]") for i in (1, 2, 3)) for name in ("a", "L", "b")]


def check_chain(path):
    """The chain's cylinder geometry at q = 0: hinges apart, s' nonzero (load_scenario checks the volumes)."""
    from hydrocosim.physics import kinematics as kin
    sc = load_scenario(path)
    for inst in sc.instances.values():
        if inst.model == "HydraulicCylinder":
            s, sp = kin.cylinder_kinematics(0.0, *_hinges(inst), inst.parameter("d"))
            if abs(sp) < 1e-3:
                raise RuntimeError(f"{path}: {inst.name}: s'(0) = {sp}: no moment arm")
    return sc


def build_noop(dest):
    """The no-op FMU (benchmarks/noop_fmu.py), built with pythonfmu's FmuBuilder into dest."""
    from pythonfmu.builder import FmuBuilder
    saved = list(sys.path)
    try:
        return Path(FmuBuilder.build_FMU(NOOP_SCRIPT, dest=Path(dest)))
    finally:
        sys.path[:] = saved


class Env:
    """A private FMU set for the scenarios of a run: built (or reused) in fmu_dir, by default a private one,
    before any host loads an FMU in this process (see hydrocosim.build), and copied into tmp/pinned so that
    FMUs rebuilt elsewhere while the run goes on cannot change it. systems: names of SYSTEMS, 'chain10'
    (generated), or scenario paths."""

    def __init__(self, tmp, systems=("seed",), fmu_dir=None, noop=False):
        self.tmp = Path(tmp)
        self.systems = dict(SYSTEMS)
        if "chain10" in systems:
            self.systems["chain10"] = self.tmp / "chain10.toml"
            self.systems["chain10"].write_text(chain_toml(10))
            check_chain(self.systems["chain10"])
        needed = {ms for s in systems for ms in required_fmus(load_scenario(self.systems.get(s, s)))}
        self.fmu_dir = Path(fmu_dir) if fmu_dir else self.tmp / "fmus"
        log(f"building (or reusing) {len(needed)} FMUs in {self.fmu_dir}")
        built = build_all(sorted(needed, key=lambda ms: (ms[0], ms[1] or 0)), self.fmu_dir)
        pinned = self.tmp / "pinned"
        pinned.mkdir(parents=True, exist_ok=True)
        self.paths = {key: Path(shutil.copy2(path, pinned / path.name)) for key, path in built.items()}
        self.noop = build_noop(self.tmp / "noop") if noop else None

    def load(self, system, **overrides):
        """load_scenario with every built-in instance pinned to the FMU built at the start."""
        sc = load_scenario(self.systems.get(system, system), **overrides)
        for inst in sc.instances.values():
            if inst.model:
                inst.fmu_path = self.paths[(inst.model, inst.size)]
        return sc


def fmus_of(sc):
    """{instance: FMU file} of a pinned scenario (co_simulate's fmus: nothing is built)."""
    missing = [n for n, i in sc.instances.items() if i.fmu_path is None]
    if missing:
        raise RuntimeError(f"{sc.path}: instances {missing} are not pinned to an FMU file (Env.load)")
    return {n: Path(i.fmu_path) for n, i in sc.instances.items()}


def as_files(sc):
    """A copy of a pinned scenario whose instances are plain FMU files: export_osp, export_ssp and
    export_container write it without building (or checking) any FMU."""
    fmus = fmus_of(sc)
    return dataclasses.replace(sc, instances={n: dataclasses.replace(i, model=None, size=None, fmu_path=fmus[n])
                                              for n, i in sc.instances.items()})


def joints(sc):
    mech = next(i for i in sc.instances.values() if i.model == "Mechanism")
    return [f"{mech.name}.q[{k}]" for k in range(1, mech.size + 1)]


# ---------------------------------------------------------------------------------------------- runners

@contextmanager
def _patched(owner, name, make):
    original = getattr(owner, name)
    setattr(owner, name, make(original))
    try:
        yield
    finally:
        setattr(owner, name, original)


# Workaround (a crash seen in these scripts, not fixed here): pythonfmu hands an FMU's messages to a logger
# registered by an earlier instance in the process; once the master has freed its instances and the garbage
# collector has reclaimed their logger callbacks, a host whose inner FMU then logs (libcosim, the container
# on a refused step) calls freed memory: a segfault, or a TypeError in a ctypes callback. The runners keep
# every instance they free alive, and with it its callbacks, until the process exits.
_FREED = []


@contextmanager
def _keeping_freed():
    from hydrocosim.fmi2 import FmuInstance

    def make(original):
        def free(fmu):
            _FREED.append(fmu)
            return original(fmu)
        return free

    with _patched(FmuInstance, "free", make):
        yield


def run_master(sc, progress=None, fmus=None):
    """The master on a pinned scenario: {'wall', 'total', 'load', 'steps', 'stats', 'results', 'status'};
    a failed run keeps its partial results. wall: the master's initialization and steps (its stats)."""
    t0 = time.perf_counter()
    try:
        with _keeping_freed():
            res = co_simulate(sc, fmus=fmus or fmus_of(sc), progress=progress)
        status = "ok"
    except SimulationError as error:
        res = error.args[1] if len(error.args) > 1 else None
        status = f"failed: {error.args[0]}"
    total = time.perf_counter() - t0
    s = res.stats if res is not None else {}
    wall = s.get("wall_time", math.nan)
    return {"wall": wall, "total": total, "load": total - wall, "steps": s.get("steps", 0), "stats": s,
            "results": res, "status": status}


def libcosim_execution(source, step):
    """A libcosim execution of an OSP system structure (OspSystemStructure.xml) or of an .ssp archive
    stepped at `step`; (execution, seconds to load it)."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    log_output_level(CosimLogLevel.ERROR)
    saved = list(sys.path)
    t0 = time.perf_counter()
    try:
        if Path(source).suffix == ".ssp":
            execution = CosimExecution.from_ssp_file(str(source), step_size=int(round(step * 1e9)))
        else:
            execution = CosimExecution.from_osp_config_file(str(source))
        return execution, time.perf_counter() - t0
    finally:
        sys.path[:] = saved  # the FMUs' Python code put their resources first on sys.path


def _observed(execution, names):
    """[(slave index, [value references])] for names ('instance.variable'), and the column order that
    puts the values read slave by slave back in the order of names."""
    plan, cols = {}, []
    for col, n in enumerate(names):
        inst, var = n.split(".", 1)
        i = execution.slave_index_from_instance_name(inst)
        if i not in plan:
            plan[i] = ({v.name.decode(): v.reference for v in execution.slave_variables(i)}, [], [])
        plan[i][1].append(col)
        plan[i][2].append(plan[i][0][var])
    for _, c, _ in plan.values():
        cols += c
    return [(i, vrs) for i, (_, _, vrs) in plan.items()], np.argsort(cols)


def _libcosim_bare(execution, steps, step):
    t0 = time.perf_counter()
    done = 0
    for _ in range(steps):
        if not execution.step():
            break
        done += 1
    wall = time.perf_counter() - t0
    status = "ok" if done == steps else f"failed in step {done + 1} (t = {done * step:.6g} s)"
    return {"wall": wall, "steps": done, "rows": None, "status": status}


def run_libcosim(source, names, steps, step, observe=True):
    """libcosim fixed-step on an OSP or SSP export: load, then `steps` steps; with observe, a last-value
    observer (it samples every variable of every slave after each step) and `names` read after each step:
    'rows' has one row per step done (the values after it, no row for the start), columns as names."""
    from libcosimpy.CosimObserver import CosimObserver
    execution, load = libcosim_execution(source, step)
    if not observe:
        out = _libcosim_bare(execution, steps, step)
        del execution
        return {**out, "load": load}
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    plan, order = _observed(execution, names)
    rows, status = [], "ok"
    t0 = time.perf_counter()
    for k in range(steps):
        if not execution.step():
            status = f"failed in step {k + 1} (t = {k * step:.6g} s)"
            break
        row = []
        for i, vrs in plan:
            row += observer.last_real_values(i, vrs)
        rows.append(row)
    wall = time.perf_counter() - t0
    del observer, execution
    rows = np.array(rows).reshape(len(rows), len(names))[:, order]
    return {"wall": wall, "load": load, "steps": len(rows), "rows": rows, "status": status}


def run_fmpy_ssp(ssp_file, names, stop_time, step):
    """fmpy's SSP runner (simulate_ssp) on an SSP export, with the parameter bindings of the archive."""
    from fmpy.ssp.simulation import simulate_ssp

    from hydrocosim.export import ssp_parameter_set
    saved = list(sys.path)
    t0 = time.perf_counter()
    try:
        res = simulate_ssp(str(ssp_file), stop_time=stop_time, step_size=step,
                           parameter_set=ssp_parameter_set(ssp_file))
        rows, status = np.column_stack([res[n] for n in names]), "ok"
    except Exception as error:  # fmpy raises FMICallException when an inner FMU refuses a step
        rows, status = None, f"failed: {type(error).__name__}: {error}"
    finally:
        sys.path[:] = saved
    steps = len(rows) - 1 if rows is not None else 0
    return {"wall": time.perf_counter() - t0, "load": math.nan, "steps": steps, "rows": rows, "status": status}


def _container_instance(fmu_file):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    unzip = extract(str(fmu_file))
    md = read_model_description(unzip)
    saved = list(sys.path)
    t0 = time.perf_counter()
    try:
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                        instanceName="container")
        fmu.instantiate()
    finally:
        sys.path[:] = saved
    return unzip, md, fmu, time.perf_counter() - t0


def run_container(fmu_file, names, stop_time, step):
    """fmpy simulate_fmu on the container FMU, instantiated beforehand (load timed apart): 'rows' has one
    row per communication point, the start included, columns as names (outputs of the container)."""
    import fmpy
    unzip, md, fmu, load = _container_instance(fmu_file)
    reached = [0.0]

    def step_finished(t, recorder):
        reached[0] = t
        return True

    status, rows = "ok", None
    t0 = time.perf_counter()
    try:
        res = fmpy.simulate_fmu(unzip, model_description=md, fmu_instance=fmu, stop_time=stop_time,
                                output_interval=step, output=names, step_finished=step_finished)
        rows = np.column_stack([res[n] for n in names])
    except Exception as error:  # fmpy raises FMICallException when an inner FMU refuses a step
        status = f"failed after t = {reached[0]:.6g} s: {type(error).__name__}"
    wall = time.perf_counter() - t0
    try:
        fmu.freeInstance()
    except Exception:  # an instance whose inner FMU failed may refuse to be freed
        pass
    shutil.rmtree(unzip, ignore_errors=True)
    steps = len(rows) - 1 if rows is not None else int(round(reached[0] / step))
    return {"wall": wall, "load": load, "steps": steps, "rows": rows, "status": status}


def columns(run, names):
    """{name: column} of a host run's rows."""
    return {n: run["rows"][:, j] for j, n in enumerate(names)}


def per_step(r):
    return r["wall"] / r["steps"] if r["steps"] else math.nan


# ---------------------------------------------------------------------------------------------- the floor

CALLS = ("set_real", "get_real", "set_integer", "do_step", "get_state", "set_state", "free_state")
VALUED = ("set_real", "get_real", "set_integer")


class Probe:
    """Instrumentation of the master's runs while installed: the clock of the stepping phase (from the first
    Execution.advance to Execution.results: wall time and each instance's fmu_time at both ends) and, with
    calls=True, every FMU call made during the steps as (step index, instance, call, number of values,
    seconds inside the FMU by the instance's own clock). The clock alone costs one Python call per step."""

    def __init__(self, calls=False):
        self.calls = [] if calls else None
        self.runs = []  # per run: {'start': (wall, {instance: fmu_time}), 'end': (...), 'steps': advances}
        self._step = None

    @staticmethod
    def _snapshot(system):
        return time.perf_counter(), {n: f.fmu_time for n, f in system.instances.items()}

    def _advance(self, original):
        def advance(execution, t, probe=self):
            run = probe.runs[-1] if probe.runs and "end" not in probe.runs[-1] else None
            if run is None:
                run = {"start": probe._snapshot(execution.system), "steps": 0}
                probe.runs.append(run)
            probe._step = run["steps"]
            try:
                return original(execution, t)
            finally:
                probe._step = None
                run["steps"] += 1
        return advance

    def _results(self, original):
        def results(execution, *args, probe=self):
            if probe.runs and "end" not in probe.runs[-1]:
                probe.runs[-1]["end"] = probe._snapshot(execution.system)
            return original(execution, *args)
        return results

    def _call(self, original, kind):
        valued = kind in VALUED

        def call(fmu, *args, probe=self):
            before = fmu.fmu_time
            try:
                return original(fmu, *args)
            finally:
                if probe._step is not None:
                    probe.calls.append((probe._step, fmu.name, kind, len(args[0]) if valued else 0,
                                        fmu.fmu_time - before))
        return call

    def _group_call(self, original):
        """RealGroup's one call (a get or a set of its n values; a set it skips is no call)."""
        def call(group, name, probe=self):
            before = group.instance.fmu_time
            try:
                return original(group, name)
            finally:
                if probe._step is not None:
                    probe.calls.append((probe._step, group.instance.name,
                                        "get_real" if name == "fmi2GetReal" else "set_real", group.n,
                                        group.instance.fmu_time - before))
        return call

    @contextmanager
    def installed(self):
        from hydrocosim.fmi2 import FmuInstance, RealGroup
        from hydrocosim.master.execution import Execution
        with ExitStack() as stack:
            stack.enter_context(_patched(Execution, "advance", self._advance))
            stack.enter_context(_patched(Execution, "results", self._results))
            if self.calls is not None:
                for kind in CALLS:
                    stack.enter_context(_patched(FmuInstance, kind, lambda f, k=kind: self._call(f, k)))
                stack.enter_context(_patched(RealGroup, "_call", self._group_call))
            yield self

    def stepping(self, run=-1):
        """(wall seconds, {instance: seconds inside its calls}, steps) of a run's stepping phase."""
        r = self.runs[run]
        (w0, f0), (w1, f1) = r["start"], r["end"]
        return w1 - w0, {n: f1[n] - f0[n] for n in f0}, r["steps"]


def call_pattern(calls, steps):
    """Per instance, per call kind: (calls per step, values per step, seconds); and whether every step made
    the same calls."""
    out = {}
    for _, name, kind, n, dt in calls:
        c, v, s = out.setdefault(name, {}).get(kind, (0, 0, 0.0))
        out[name][kind] = (c + 1, v + n, s + dt)
    per = {name: {k: (c / steps, v / steps, s) for k, (c, v, s) in kinds.items()} for name, kinds in out.items()}
    by_step = {}
    for step, name, kind, n, _ in calls:
        by_step.setdefault(step, []).append((name, kind, n))
    same = len({tuple(sorted(seq)) for seq in by_step.values()}) <= 1
    return per, same


def summarize(kinds):
    """'8 set_real (24 values), 5 do_step, ...' from {kind: (calls, values, ...)} per step."""
    order = ("set_real", "do_step", "get_real", "get_state", "set_state", "free_state", "set_integer")
    return ", ".join(f"{kinds[k][0]:.3g} {k}" + (f" ({kinds[k][1]:.3g} values)" if k in ("set_real", "get_real")
                                                 else "") for k in order if k in kinds)


def merged(pattern):
    """The call pattern of all instances together: {kind: (calls, values, seconds)} per step."""
    out = {}
    for kinds in pattern.values():
        for k, (c, v, s) in kinds.items():
            c0, v0, s0 = out.get(k, (0, 0, 0.0))
            out[k] = (c0 + c, v0 + v, s0 + s)
    return out


class NoopUnits:
    """One no-op FMU instance (benchmarks/noop_fmu.py) per instance name, through fmpy's FMU2Slave as the
    master's FmuInstance calls it, initialized; replay() makes a recorded call sequence on them."""

    def __init__(self, noop_fmu, names):
        from fmpy.fmi2 import FMU2Slave

        from hydrocosim.fmi2 import FmuArchive
        self.archive = FmuArchive(noop_fmu)
        md = self.archive.model_description
        n_io = sum(1 for v in md.modelVariables if v.causality == "input")
        self.u = [self.archive.vrs[f"u[{i}]"] for i in range(1, n_io + 1)]
        self.y = [self.archive.vrs[f"y[{i}]"] for i in range(1, n_io + 1)]
        self.fmus = {}
        try:
            for name in names:
                f = FMU2Slave(guid=md.guid, unzipDirectory=self.archive.unzip_dir,
                              modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
                saved = list(sys.path)
                f.instantiate()
                sys.path[:] = saved
                self.fmus[name] = f
                f.setupExperiment(startTime=0.0)
                f.enterInitializationMode()
                f.exitInitializationMode()
        except BaseException:
            self.close()
            raise

    def plan(self, calls):
        """[(kind code, function, value references, values, instance index)] of the recorded calls."""
        names = list(self.fmus)
        plan = []
        for step, name, kind, n, _ in calls:
            f, i = self.fmus[name], names.index(name)
            if kind == "set_real":
                plan.append((0, f.setReal, self.u[:n], [0.0] * n, i, step))
            elif kind == "get_real":
                plan.append((1, f.getReal, self.y[:n], None, i, step))
            elif kind == "do_step":
                plan.append((2, f.doStep, None, None, i, step))
            else:
                raise RuntimeError(f"the no-op replay has no counterpart of {kind}")
        return plan

    def replay(self, plan, h, timed=False):
        """(wall seconds of the loop, {instance: seconds inside its calls}) making the plan's calls in order;
        timed: each call timed by perf_counter, as the master's FmuInstance times its calls."""
        inside = [0.0] * len(self.fmus)
        clock = time.perf_counter
        t0 = clock()
        for kind, func, vrs, vals, i, step in plan:
            c0 = clock() if timed else 0.0
            if kind == 0:
                func(vrs, vals)
            elif kind == 1:
                func(vrs)
            else:
                func(step * h, h)
            if timed:
                inside[i] += clock() - c0
        wall = clock() - t0
        return wall, dict(zip(self.fmus, inside))

    def close(self):
        for f in self.fmus.values():
            f.terminate()
            f.freeInstance()
            _FREED.append(f)  # its callbacks too (see _FREED)
        self.archive.close()


def mirror_toml(noop_fmu, sc, n_io=64):
    """The scenario with every instance replaced by a no-op FMU: the same connections (input and output
    indices by order of appearance), the same number of recorded outputs and of fixed inputs per instance."""
    ins, outs = {n: [] for n in sc.instances}, {n: [] for n in sc.instances}

    def index(table, inst, var):
        if var not in table[inst]:
            table[inst].append(var)
        return table[inst].index(var) + 1

    conns = [(f"{c.src[0]}.y[{index(outs, *c.src)}]", f"{c.dst[0]}.u[{index(ins, *c.dst)}]") for c in sc.connections]
    record = [f"{inst}.y[{index(outs, inst, var)}]" for inst, var in sc.record]
    for inst in sc.instances.values():
        for var in inst.inputs:
            index(ins, inst.name, var)
    if any(len(v) > n_io for v in list(ins.values()) + list(outs.values())):
        raise RuntimeError(f"the no-op FMU has {n_io} inputs and outputs, too few to mirror {sc.path}")
    connected = {d for _, d in conns}
    lines = ["description = \"no-op mirror\"", "connections = ["]
    lines += [f'  ["{s}", "{d}"],' for s, d in conns] + ["]", "", "[simulation]"]
    if sc.settings.order:
        lines.append("order = [" + ", ".join(f'"{n}"' for n in sc.settings.order) + "]")
    lines.append("")
    for name in sc.instances:
        fixed = [f'"u[{i}]" = 0.0' for i in range(1, n_io + 1) if f"{name}.u[{i}]" not in connected]
        lines += [f"[instances.{name}]", f'fmu = "{noop_fmu}"', "inputs = { " + ", ".join(fixed) + " }", ""]
    lines += ["[record]", "variables = [" + ", ".join(f'"{r}"' for r in record) + "]", ""]
    return "\n".join(lines)
