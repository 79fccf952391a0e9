"""Benchmark: the hydrocosim master side by side with libcosim and fmpy's container FMU, on the same FMUs.

    python benchmarks/bench_masters.py [--out docs/] [--repeat 3] [--quick]

One run, one private FMU directory (built once at the start, every scenario pinned to those files):

(a) wall time at equal fixed step: fixed-step Jacobi with zero-order hold, the hydrocosim master
    (propagation after-step, what libcosim does; feedthrough, what the container does) against libcosim
    (libcosimpy, OSP export) and fmpy's container FMU (simulate_fmu), plus the master with Gauss-Seidel on
    the same horizon; the seed scenario and a 10-link chain; best of --repeat, runs interleaved;
(b) error against the monolithic reference vs wall time on the seed over 4 s for Gauss-Seidel ZOH,
    Gauss-Seidel with extrapolation 2, the iterative master (IQN-ILS), the adaptive master, and the paper's
    0.05 s step; a log-log plot <out>/error_vs_walltime.png;
(c) the master's own overhead per step (wall time minus the time inside FMU calls) against the floor of
    bare FMU calls: a plain loop over fmpy FMU2Slave instances of a no-op FMU (benchmarks/noop_fmu.py)
    making per step the calls the master makes (counted by instrumenting the master's slaves), and the
    master itself run on the no-op FMUs.

Tables go to stdout and <out>/bench_masters.md; progress to stderr.
"""
import argparse
import datetime
import math
import os
import platform
import shlex
import shutil
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from hydrocosim.build import build_fmu
from hydrocosim.errors import SimulationError
from hydrocosim.master import co_simulate
from hydrocosim.reference import solve_reference
from hydrocosim.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SEED = ROOT / "scenarios" / "seed_three_link.toml"
IMPEDANCE = ROOT / "scenarios" / "seed_three_link_impedance.toml"  # the seed with interface models
NOOP_SCRIPT = Path(__file__).resolve().parent / "noop_fmu.py"
MODELS = [("HydraulicCylinder", None), ("Mechanism", 3), ("ValveProgram", 3), ("Mechanism", 10), ("ValveProgram", 10)]
JACOBI_AFTER = dict(algorithm="jacobi", extrapolation=0, propagation="after-step")
JACOBI_THROUGH = dict(algorithm="jacobi", extrapolation=0, propagation="feedthrough")
GS0 = dict(algorithm="gauss-seidel", extrapolation=0, propagation="feedthrough")
GS2 = dict(algorithm="gauss-seidel", extrapolation=2, propagation="feedthrough")
UNSTABLE_RAD = 1.0  # an error above this (or non-finite) is an unstable run


def log(*args):
    print(*args, file=sys.stderr, flush=True)


# ---------------------------------------------------------------------------------------------- set-up

CYLINDER = dict(d=0.395, F1=3.14e-4, F2=2.34e-4, V1=8.06e-5, V2=7.28e-5, mu=0.7, E=1.3e9, rho=800.0,
                p_supply=1.5e6, p_tank=1.0e5, p1_0=1.0e5, p2_0=1.0e5)


def _vec(values):
    return "[" + ", ".join(repr(float(x)) for x in values) + "]"


def chain_toml(n=10):
    """A planar n-link chain (the Mechanism's default links, q0 = 0), one cylinder per joint.

    Every cylinder has the same hinge geometry relative to its joint, a_{k-1} - L_{k-1} = (-0.25, 0, 0)
    (the seed's G2: a = (0.55, 0, 0), L = (0.8, 0, 0); joint 1, where L_0 = 0: a = (-0.25, 0, 0)), with the
    rod hinge b = (0.25, 0.08, 0) lifted off the link axis: with b = (0.25, 0, 0) the cylinder would lie
    along the link at q = 0, s'(0) = 0, and the chain would never move. At q = 0: s = 0.111 m,
    s' = -0.0395 m/rad, both chamber volumes positive. Valve program: triangular, signs alternating.
    """
    lines = [f'description = "{n}-link planar chain, one valve-controlled cylinder per joint (bench_masters)"',
             "connections = ["]
    for k in range(1, n + 1):
        lines.append(f'  ["arm.q[{k}]", "G{k}.q"], ["arm.qd[{k}]", "G{k}.qd"], ["G{k}.Q", "arm.Q[{k}]"], '
                     f'["program.u[{k}]", "G{k}.u"],')
    lines.append("]")
    order = ", ".join(['"program"'] + [f'"G{k}"' for k in range(1, n + 1)] + ['"arm"'])
    zeros = _vec([0.0] * n)
    lines += ["", "[simulation]", "stop_time = 4.0", "step = 1e-3", 'algorithm = "gauss-seidel"', "extrapolation = 2",
              f"order = [{order}]", "", "[instances.arm]", 'model = "Mechanism"', f"links = {n}",
              f"inputs = {{ K = {zeros}, D = {zeros}, dQdt = {zeros} }}", ""]
    for k in range(1, n + 1):
        a, L = ((-0.25, 0.0, 0.0), (0.0, 0.0, 0.0)) if k == 1 else ((0.55, 0.0, 0.0), (0.8, 0.0, 0.0))
        lines += [f"[instances.G{k}]", 'model = "HydraulicCylinder"', f"[instances.G{k}.parameters]",
                  f"a = {_vec(a)}", f"L = {_vec(L)}", f"b = {_vec((0.25, 0.08, 0.0))}"]
        lines += [f"{key} = {value!r}" for key, value in CYLINDER.items()] + [""]
    signs = [1.0 if k % 2 == 0 else -1.0 for k in range(n)]
    lines += ["[instances.program]", 'model = "ValveProgram"', f"channels = {n}", "[instances.program.parameters]",
              "program = 1", "U = 1.0e-6", "tau = 2.0", f"sign = {_vec(signs)}", "", "[reference]", "rtol = 1e-10", ""]
    return "\n".join(lines)


def check_chain(path):
    """The chain's cylinder geometry at q = 0: hinges apart, s' nonzero (load_scenario checks the volumes)."""
    from hydrocosim.physics import kinematics as kin
    sc = load_scenario(path)
    for inst in sc.instances.values():
        if inst.model == "HydraulicCylinder":
            p = inst.parameter
            vec = lambda name: tuple(p(f"{name}[{i}]") for i in (1, 2, 3))  # noqa: E731
            s, sp = kin.cylinder_kinematics(0.0, vec("a"), vec("L"), vec("b"), p("d"))
            if abs(sp) < 1e-3:
                raise RuntimeError(f"{path}: {inst.name}: s'(0) = {sp}: no moment arm")
    return sc


class Env:
    """The private FMU directory, the pinned FMU files and the scenario files."""

    def __init__(self, tmp):
        self.tmp = Path(tmp)
        self.fmu_dir = self.tmp / "fmus"
        log(f"building the FMUs into {self.fmu_dir}")
        # all before any host loads an FMU in this process (see hydrocosim.build)
        self.paths = {(m, s): Path(build_fmu(m, s, self.fmu_dir)) for m, s in MODELS}
        from pythonfmu.builder import FmuBuilder
        saved = list(sys.path)
        try:
            self.noop = Path(FmuBuilder.build_FMU(NOOP_SCRIPT, dest=self.tmp / "noop"))
        finally:
            sys.path[:] = saved
        self.chain = self.tmp / "chain10.toml"
        self.chain.write_text(chain_toml(10))
        check_chain(self.chain)
        self.systems = {"seed": SEED, "chain10": self.chain, "impedance": IMPEDANCE}

    def load(self, system, **overrides):
        """load_scenario with every built-in instance pinned to the FMU built at the start."""
        path = self.systems[system] if system in self.systems else system
        sc = load_scenario(path, **overrides)
        for inst in sc.instances.values():
            if inst.model:
                inst.fmu_path = self.paths[(inst.model, inst.size)]
        return sc


def joints(sc):
    mech = next(i for i in sc.instances.values() if i.model == "Mechanism")
    return [f"{mech.name}.q[{k}]" for k in range(1, mech.size + 1)]


# ---------------------------------------------------------------------------------------------- runners

def run_master(env, sc, progress=None):
    """{'wall', 'total', 'steps', 'stats', 'results', 'status'}; a failed run keeps its partial results."""
    t0 = time.perf_counter()
    try:
        res = co_simulate(sc, fmu_dir=env.fmu_dir, progress=progress)
        status = "ok"
    except SimulationError as error:
        res = error.args[1] if len(error.args) > 1 else None
        status = f"failed: {error.args[0]}"
    total = time.perf_counter() - t0
    s = res.stats if res is not None else {}
    return {"wall": s.get("wall_time", math.nan), "total": total, "steps": s.get("steps", 0), "stats": s,
            "results": res, "status": status}


def run_libcosim(env, osp_file, names, steps, step, observe=True):
    """libcosim fixed-step on an OSP export: load, then `steps` steps; with observe, a last-value observer
    (it samples every variable of every slave after each step) and `names` read after each step."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver
    saved = list(sys.path)
    t0 = time.perf_counter()
    execution = CosimExecution.from_osp_config_file(str(osp_file))
    load = time.perf_counter() - t0
    sys.path[:] = saved
    if not observe:
        t0 = time.perf_counter()
        done = 0
        for k in range(steps):
            if not execution.step():
                break
            done += 1
        wall = time.perf_counter() - t0
        status = "ok" if done == steps else f"failed in step {done + 1} (t = {done * step:.6g} s)"
        del execution
        return {"wall": wall, "load": load, "steps": done, "rows": None, "status": status}
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    slaves = {}
    for n in names:
        inst, var = n.split(".", 1)
        i = execution.slave_index_from_instance_name(inst)
        if i not in slaves:
            slaves[i] = ({v.name.decode(): v.reference for v in execution.slave_variables(i)}, [])
        slaves[i][1].append(slaves[i][0][var])
    rows, status = [], "ok"
    t0 = time.perf_counter()
    for k in range(steps):
        if not execution.step():
            status = f"failed in step {k + 1} (t = {k * step:.6g} s)"
            break
        row = []
        for i, (_, vrs) in slaves.items():
            row += observer.last_real_values(i, vrs)
        rows.append(row)
    wall = time.perf_counter() - t0
    del observer, execution
    return {"wall": wall, "load": load, "steps": len(rows), "rows": np.array(rows), "status": status}


def run_container(env, fmu_file, names, stop_time, step):
    """fmpy simulate_fmu on the container FMU, instantiated beforehand (load timed apart)."""
    import fmpy
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    unzip = extract(str(fmu_file))
    md = read_model_description(unzip)
    saved = list(sys.path)
    t0 = time.perf_counter()
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="container")
    fmu.instantiate()
    load = time.perf_counter() - t0
    sys.path[:] = saved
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
    except Exception:
        pass
    shutil.rmtree(unzip, ignore_errors=True)
    steps = len(rows) - 1 if rows is not None else int(round(reached[0] / step))
    return {"wall": wall, "load": load, "steps": steps, "rows": rows, "status": status}


# ---------------------------------------------------------------------------------------------- (a)

def section_a(env, horizons, full, repeat):
    """Per system and horizon: best-of-repeat wall times of the master and the two hosts."""
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    from hydrocosim.export import export_container, export_osp
    log_output_level(CosimLogLevel.ERROR)
    out = []
    for system, cases in horizons.items():
        for stop, step in cases + ([full] if full else []):
            once = (stop, step) == full
            tag = f"{system}_{stop:g}_{step:g}"
            names = joints(env.load(system))
            sc = {"after": env.load(system, stop_time=stop, step=step, **JACOBI_AFTER),
                  "after_q": env.load(system, stop_time=stop, step=step, **JACOBI_AFTER),
                  "through": env.load(system, stop_time=stop, step=step, **JACOBI_THROUGH),
                  "through_q": env.load(system, stop_time=stop, step=step, **JACOBI_THROUGH),
                  "gs0": env.load(system, stop_time=stop, step=step, **GS0),
                  "gs2": env.load(system, stop_time=stop, step=step, **GS2)}
            for key in ("after_q", "through_q"):  # record the joint angles only, as the container does
                sc[key].record = [tuple(n.split(".", 1)) for n in names]
            osp = export_osp(sc["after"], env.tmp / f"osp_{tag}", fmu_dir=env.fmu_dir)
            container = export_container(sc["through_q"], env.tmp / f"container_{tag}.fmu", fmu_dir=env.fmu_dir)
            n_steps = int(round(stop / step))
            runners = {
                "after": lambda: run_master(env, sc["after"]),
                "after_q": lambda: run_master(env, sc["after_q"]),
                "libcosim": lambda: run_libcosim(env, osp, names, n_steps, step),
                "libcosim_bare": lambda: run_libcosim(env, osp, names, n_steps, step, observe=False),
                "through": lambda: run_master(env, sc["through"]),
                "through_q": lambda: run_master(env, sc["through_q"]),
                "container": lambda: run_container(env, container, names, stop, step),
                "gs0": lambda: run_master(env, sc["gs0"]),
                "gs2": lambda: run_master(env, sc["gs2"]),
            }
            best = {}
            for r in range(1 if once else repeat):
                for key, runner in runners.items():
                    log(f"(a) {system} {stop:g} s at {step:g} s: {key}, repeat {r + 1}")
                    res = runner()
                    if key not in best or (res["status"] == "ok" and res["wall"] < best[key]["wall"]):
                        best[key] = res
            # agreement: libcosim against the master after-step (its row k is the master's row k + 1),
            # the container against the master with feedthrough
            for key, ref, shift in (("libcosim", "after", 1), ("container", "through", 0)):
                got, mres = best[key]["rows"], best[ref]["results"]
                if got is not None and len(got) and mres is not None:
                    m = np.column_stack([mres[n] for n in names])[shift:]
                    k = min(len(got), len(m))
                    best[key]["diff"] = float(np.max(np.abs(got[:k] - m[:k])))
            out.append({"system": system, "stop": stop, "step": step, "steps": n_steps, "once": once,
                        "best": best, "sc": sc})
    return out


def per_step(r):
    return r["wall"] / r["steps"] if r["steps"] else math.nan


def table_a(rows_a, repeat):
    lines = ["| system | horizon, step | run | propagation | recorded each step | steps done | wall time, s | us/step "
             "| load, s | ratio master/host (per step) | max abs dq vs master, rad | status |",
             "|---|---|---|---|---|---:|---:|---:|---:|---|---:|---|"]
    labels = {"after": ("hydrocosim master, Jacobi ZOH", "after-step", "every output"),
              "after_q": ("hydrocosim master, Jacobi ZOH", "after-step", "joint angles"),
              "libcosim": ("libcosim (libcosimpy), OSP export, fixedStep", "after-step",
                           "every variable (last-value observer); joint angles read"),
              "libcosim_bare": ("libcosim (libcosimpy), OSP export, fixedStep", "after-step", "nothing (no observer)"),
              "through": ("hydrocosim master, Jacobi ZOH", "feedthrough", "every output"),
              "through_q": ("hydrocosim master, Jacobi ZOH", "feedthrough", "joint angles"),
              "container": ("fmpy container FMU, simulate_fmu", "feedthrough", "joint angles"),
              "gs0": ("hydrocosim master, Gauss-Seidel ZOH", "feedthrough", "every output"),
              "gs2": ("hydrocosim master, Gauss-Seidel extrapolation 2", "feedthrough", "every output")}
    # (host, master run) pairs: the master doing the same, or as near as it gets
    pairs = {"libcosim": [("after", "every output / observer")],
             "libcosim_bare": [("after_q", "joint angles / nothing")],
             "container": [("through_q", "joint angles / joint angles"), ("through", "every output / joint angles")]}
    ratios = []
    for row in rows_a:
        b = row["best"]
        for key, (label, prop, rec) in labels.items():
            r = b[key]
            load = r.get("load", r.get("total", math.nan) - r["wall"])
            if key in pairs:
                ratio = "; ".join(f"{per_step(b[m]) / per_step(r):.2f} ({what})" for m, what in pairs[key])
            elif key in ("gs0", "gs2") and b["libcosim"]["status"] == "ok":
                ratio = f"{per_step(r) / per_step(b['libcosim']):.2f} (vs libcosim with observer)"
            else:
                ratio = ""
            diff = f"{r['diff']:.1e}" if "diff" in r else ("(reference)" if key in ("after", "through") else "")
            status = r["status"] if len(r["status"]) < 90 else r["status"][:87] + "..."
            lines.append(f"| {row['system']} | {row['stop']:g} s at {row['step']:g} s{' (once)' if row['once'] else ''} "
                         f"| {label} | {prop} | {rec} | {r['steps']} | {r['wall']:.3f} | {1e6 * per_step(r):.0f} "
                         f"| {load:.2f} | {ratio} | {diff} | {status} |")
        if not row["once"]:
            ratios.append(row)
    lines.append("")
    lines.append(f"Wall time: initialization and the steps with what each records (the master: every output by default, "
                 f"or the joint angles only; libcosim's last-value observer samples every variable of every slave after "
                 f"each step and the joint angles are read from it; the container records the joint angles); loading "
                 f"and instantiating the FMUs is the 'load' column. Ratios per step (rows that failed stopped early). "
                 f"Best of {repeat} interleaved repeats (rows marked 'once': one run). The last column checks that the "
                 f"hosts computed the same trajectory as the master with the same propagation.")
    return lines, ratios


# ---------------------------------------------------------------------------------------------- (b)

def seed_methods(quick=False):
    """(family, label, overrides) of the error-vs-wall-time runs on the seed."""
    m = []
    steps0 = (4e-3, 2e-3, 1e-3, 5e-4) if not quick else (4e-3, 2e-3)
    for h in steps0:
        m.append(("Gauss-Seidel ZOH", f"h = {h * 1e3:g} ms", dict(step=h, **GS0)))
    for h in ((2e-3, 1e-3, 5e-4) if not quick else (2e-3,)):
        m.append(("Gauss-Seidel extrapolation 2", f"h = {h * 1e3:g} ms", dict(step=h, **GS2)))
    for h in ((1e-2, 5e-3, 2e-3, 1e-3) if not quick else (1e-2,)):
        m.append(("iterative IQN-ILS, extrapolation 1", f"h = {h * 1e3:g} ms",
                  dict(step=h, algorithm="iterative", extrapolation=1, coupling="iqn-ils")))
    for tol in ((1e-3, 1e-4) if not quick else (1e-3,)):
        m.append(("adaptive Gauss-Seidel extrapolation 2", f"tol = {tol:g}",
                  dict(step=1e-3, adaptive=True, error_tolerance=tol, **GS2)))
    for h in ((1e-2, 5e-3, 2e-3, 1e-3) if not quick else (1e-2,)):
        m.append(("Jacobi ZOH with interface models", f"h = {h * 1e3:g} ms",
                  dict(step=h, algorithm="jacobi", extrapolation=0), "impedance"))
    m.append(("paper's step 0.05 s", "iterative IQN-ILS ex1, h = 50 ms",
              dict(step=0.05, algorithm="iterative", extrapolation=1, coupling="iqn-ils")))
    m.append(("paper's step 0.05 s", "iterative IQN-ILS ZOH, h = 50 ms (not asked: for comparison)",
              dict(step=0.05, algorithm="iterative", extrapolation=0, coupling="iqn-ils")))
    m.append(("paper's step 0.05 s", "adaptive GS ex2, h0 = max = 50 ms, tol = 1e-3",
              dict(step=0.05, max_step=0.05, adaptive=True, error_tolerance=1e-3, **GS2)))
    return m


def section_b(env, stop, quick=False):
    runs = []
    for family, label, kw, *system in seed_methods(quick):
        log(f"(b) seed {stop:g} s: {family}, {label}")
        sc = env.load(system[0] if system else "seed", stop_time=stop, **kw)
        r = run_master(env, sc)
        r.update(family=family, label=label, kw=kw)
        runs.append(r)
    sc = env.load("seed", stop_time=stop)
    names = joints(sc)
    times = np.unique(np.concatenate([r["results"].time for r in runs if r["status"] == "ok"]))
    log(f"(b) monolithic reference at {len(times)} times")
    t0 = time.perf_counter()
    ref = solve_reference(sc, times=times)
    ref_wall = time.perf_counter() - t0
    qref = np.column_stack([ref[n] for n in names])
    motion = float(np.max(np.abs(qref - qref[0])))
    for r in runs:
        r["error"] = math.nan
        if r["status"] == "ok":
            idx = np.searchsorted(times, r["results"].time)
            q = np.column_stack([r["results"][n] for n in names])
            err = float(np.max(np.abs(q - qref[idx])))
            r["error"] = err
            if not math.isfinite(err) or err > UNSTABLE_RAD:
                r["status"] = f"unstable (max abs q error {err:.3g} rad)"
    return runs, {"motion": motion, "ref_wall": ref_wall, "n_times": len(times), "nfev": ref.stats.get("nfev"),
                  "rtol": ref.stats.get("rtol")}


def equal_wall_ratio(runs, run):
    """err_GS-ZOH(wall of run) / err(run), log-log interpolation along the GS ZOH points
    (extrapolated along the end segment outside their range); (ratio, extrapolated?)."""
    pts = sorted((r["wall"], r["error"]) for r in runs
                 if r["family"] == "Gauss-Seidel ZOH" and r["status"] == "ok" and r["error"] > 0)
    if len(pts) < 2 or not (run["status"] == "ok" and run["error"] > 0):
        return math.nan, False
    lw, le = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    x = math.log(run["wall"])
    if lw[0] <= x <= lw[-1]:
        y, extra = float(np.interp(x, lw, le)), False
    else:
        i = 0 if x < lw[0] else len(lw) - 2
        y = le[i] + (le[i + 1] - le[i]) / (lw[i + 1] - lw[i]) * (x - lw[i])
        extra = True
    return math.exp(y) / run["error"], extra


def table_b(runs, info):
    lines = ["| method | setting | steps | iterations | rejected steps | wall time, s "
             "| master's own time (wall - inside FMU calls), us/step | max abs q error, rad "
             "| error / motion | GS ZOH error at equal wall time / error | status |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    for r in runs:
        s = r["stats"]
        ratio, extra = equal_wall_ratio(runs, r) if r["family"] != "Gauss-Seidel ZOH" else (math.nan, False)
        ratio_text = "" if math.isnan(ratio) else f"{ratio:.3g}{' (extrapolated)' if extra else ''}"
        err = "" if math.isnan(r["error"]) else f"{r['error']:.2e}"
        rel = "" if math.isnan(r["error"]) else f"{100 * r['error'] / info['motion']:.3g} %"
        status = r["status"] if len(r["status"]) < 100 else r["status"][:97] + "..."
        unconv = s.get("unconverged_steps", 0)
        if unconv:
            status += f"; {unconv} steps not converged"
        lines.append(f"| {r['family']} | {r['label']} | {s.get('steps', 0)} | {s.get('iterations', 0)} "
                     f"| {s.get('rejected_steps', 0)} | {r['wall']:.2f} "
                     f"| {1e6 * s.get('master_time', math.nan) / max(s.get('steps', 0), 1):.0f} "
                     f"| {err} | {rel} | {ratio_text} | {status} |")
    lines.append("")
    lines.append(f"Error: the largest |q_k - q_k,ref| over the run's communication points and the three joints, "
                 f"against one monolithic reference (scipy Radau, rtol {info['rtol']:g}) solved at the union of all "
                 f"runs' times ({info['n_times']} points, {info['nfev']} RHS evaluations, {info['ref_wall']:.1f} s). "
                 f"Motion: max |q_k(t) - q_k(0)| = {info['motion']:.4f} rad. Wall time: the master's initialization "
                 f"and steps (FMU loading excluded). A run is unstable if an FMU refused a step or its error is "
                 f"non-finite or above {UNSTABLE_RAD:g} rad.")
    return lines


def plot_b(runs, path, stop):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(8, 5.5))
    markers = {"Gauss-Seidel ZOH": "o", "Gauss-Seidel extrapolation 2": "s", "iterative IQN-ILS, extrapolation 1": "^",
               "adaptive Gauss-Seidel extrapolation 2": "D", "Jacobi ZOH with interface models": "v",
               "paper's step 0.05 s": "*"}
    for family, marker in markers.items():
        pts = [(r["wall"], r["error"], r["label"]) for r in runs
               if r["family"] == family and r["status"] == "ok" and r["error"] > 0]
        if not pts:
            continue
        pts.sort()
        ax.loglog([p[0] for p in pts], [p[1] for p in pts], marker=marker, ms=9 if marker == "*" else 6,
                  ls="-" if family != "paper's step 0.05 s" else "none", label=family)
        for w, e, label in pts:
            short = label.split(",")[0] + ", 50 ms" if marker == "*" else \
                label.replace("h = ", "").replace("tol = ", "tol ")
            ax.annotate(short, (w, e), textcoords="offset points",
                        xytext=(4, -11) if marker == "*" else (4, 4), fontsize=7)
    failed = [r for r in runs if r["status"] != "ok"]
    if failed:
        ax.text(0.02, 0.02, "unstable / failed: " + "; ".join(f"{r['family']} {r['label']}" for r in failed),
                transform=ax.transAxes, fontsize=7, va="bottom")
    ax.set_xlabel(f"wall time, s (seed scenario, {stop:g} s simulated)")
    ax.set_ylabel("max |q - q_ref| over 3 joints, rad")
    ax.set_title("Error against the monolithic reference vs wall time")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---------------------------------------------------------------------------------------------- (c)

@contextmanager
def counting_calls():
    """Count the FMU calls of every hydrocosim Slave: a list of (instance, call, number of values),
    with a ('-', 'step', 0) marker after each accepted step (the progress callback)."""
    from hydrocosim import fmi2
    calls = []
    patched = {}
    for name in ("set_real", "get_real", "set_integer", "do_step", "get_state", "set_state", "free_state"):
        orig = getattr(fmi2.Slave, name)
        patched[name] = orig

        def wrapper(self, *args, _orig=orig, _name=name):
            n = len(args[0]) if _name in ("set_real", "get_real", "set_integer") else 0
            calls.append((self.name, _name, n))
            return _orig(self, *args)
        setattr(fmi2.Slave, name, wrapper)
    try:
        yield calls
    finally:
        for name, orig in patched.items():
            setattr(fmi2.Slave, name, orig)


def calls_per_step(env, system, overrides, probe_steps=12, pick=6):
    """The call sequence of one steady step (the pick-th) of the master on this system and settings."""
    step = overrides.get("step", 1e-3)
    sc = env.load(system, **{**overrides, "stop_time": probe_steps * step})
    with counting_calls() as calls:
        run_master(env, sc, progress=lambda done, total: calls.append(("-", "step", 0)))
    marks = [i for i, c in enumerate(calls) if c[1] == "step"]
    seq = calls[marks[pick - 1] + 1: marks[pick]]
    for a, b in zip(marks[pick:-1], marks[pick + 1:]):
        if sorted(calls[a + 1:b]) != sorted(seq):
            raise RuntimeError(f"{system} {overrides}: the master's calls differ from step to step")
    return seq, list(sc.instances)


def summarize(seq):
    kinds = {}
    for _, kind, n in seq:
        c, v = kinds.get(kind, (0, 0))
        kinds[kind] = (c + 1, v + n)
    order = ("set_real", "do_step", "get_real", "get_state", "set_state", "free_state", "set_integer")
    return ", ".join(f"{kinds[k][0]} {k}" + (f" ({kinds[k][1]} values)" if k in ("set_real", "get_real") else "")
                     for k in order if k in kinds)


def floor_loop(env, instances, seq, steps, h, repeat):
    """Best wall time of a plain loop making `seq` per step on no-op instances (one per instance)."""
    from fmpy.fmi2 import FMU2Slave

    from hydrocosim.fmi2 import FmuArchive
    archive = FmuArchive(env.noop)
    md = archive.model_description
    vr = {v.name: v.valueReference for v in md.modelVariables}
    n_io = sum(1 for v in md.modelVariables if v.causality == "input")
    u = [vr[f"u[{i}]"] for i in range(1, n_io + 1)]
    y = [vr[f"y[{i}]"] for i in range(1, n_io + 1)]
    fmus = {}
    try:
        for name in instances:
            f = FMU2Slave(guid=md.guid, unzipDirectory=archive.unzip_dir, modelIdentifier=md.coSimulation.modelIdentifier,
                          instanceName=name)
            saved = list(sys.path)
            f.instantiate()
            sys.path[:] = saved
            f.setupExperiment(startTime=0.0)
            f.enterInitializationMode()
            f.exitInitializationMode()
            fmus[name] = f
        plan = []
        for name, kind, n in seq:
            f = fmus[name]
            if kind == "set_real":
                plan.append((0, f.setReal, u[:n], [0.0] * n))
            elif kind == "get_real":
                plan.append((1, f.getReal, y[:n], None))
            elif kind == "do_step":
                plan.append((2, f.doStep, None, None))
            else:
                raise RuntimeError(f"the floor loop has no no-op counterpart of {kind}")
        best = math.inf
        for _ in range(repeat):
            t = 0.0
            t0 = time.perf_counter()
            for k in range(steps):
                for kind, func, vrs, vals in plan:
                    if kind == 0:
                        func(vrs, vals)
                    elif kind == 1:
                        func(vrs)
                    else:
                        func(t, h)
                t = (k + 1) * h
            best = min(best, time.perf_counter() - t0)
        return best
    finally:
        for f in fmus.values():
            f.terminate()
            f.freeInstance()
        archive.close()


def mirror_toml(env, sc):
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
    n_io = 64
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
        lines += [f"[instances.{name}]", f'fmu = "{env.noop}"',
                  "inputs = { " + ", ".join(fixed) + " }", ""]
    lines += ["[record]", "variables = [" + ", ".join(f'"{r}"' for r in record) + "]", ""]
    return "\n".join(lines)


def section_c(env, configs, repeat):
    """configs: (system, label, overrides, master run dict from (a)/(b) or None)."""
    rows = []
    for system, label, overrides, master in configs:
        log(f"(c) {system}, {label}: counting calls, floor loop, master on no-op FMUs")
        seq, instances = calls_per_step(env, system, overrides)
        if master is None:
            master = run_master(env, env.load(system, **overrides))
        steps = master["steps"]
        h = overrides.get("step", 1e-3)
        floor = floor_loop(env, instances, seq, steps, h, repeat)
        sc = env.load(system, **overrides)
        mirror = env.tmp / f"mirror_{system}_{len(rows)}.toml"
        mirror.write_text(mirror_toml(env, sc))
        msc = load_scenario(mirror, **overrides)
        mseq, _ = calls_per_step(env, mirror, overrides)
        same = sorted((k, n) for _, k, n in mseq) == sorted((k, n) for _, k, n in seq)
        noop = min((run_master(env, msc) for _ in range(repeat)), key=lambda r: r["wall"])
        s = master["stats"]
        rows.append({"system": system, "label": label, "steps": steps, "calls": summarize(seq), "n_calls": len(seq),
                     "floor": floor / steps, "master_time": s["master_time"] / steps, "fmu_time": s["fmu_time"] / steps,
                     "wall": s["wall_time"] / steps, "noop_wall": noop["wall"] / noop["steps"],
                     "noop_master": noop["stats"]["master_time"] / noop["steps"], "same_calls": same,
                     "status": master["status"]})
    return rows


def table_c(rows):
    us = lambda x: f"{1e6 * x:.0f}"  # noqa: E731
    lines = ["| system, run | steps | FMU calls per step (the master's, counted) | floor: bare calls, us/step "
             "| master's own overhead (wall - inside FMU calls), us/step | overhead / floor "
             "| (overhead + floor) / floor | master on no-op FMUs, us/step (/ floor) "
             "| inside FMU calls, us/step | FMUs' own compute (inside calls - floor), us/step | master wall, us/step "
             "| wall / (floor + compute) |",
             "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        compute = r["fmu_time"] - r["floor"]
        lines.append(f"| {r['system']}, {r['label']} | {r['steps']} | {r['n_calls']}: {r['calls']} "
                     f"| {us(r['floor'])} | {us(r['master_time'])} | {r['master_time'] / r['floor']:.2f} "
                     f"| {(r['master_time'] + r['floor']) / r['floor']:.2f} "
                     f"| {us(r['noop_wall'])} ({r['noop_wall'] / r['floor']:.2f}) | {us(r['fmu_time'])} "
                     f"| {us(compute)} | {us(r['wall'])} | {r['wall'] / r['fmu_time']:.2f} |")
    lines.append("")
    lines.append("Floor: a plain Python loop over fmpy FMU2Slave instances of the no-op FMU (benchmarks/noop_fmu.py, "
                 "one instance per unit) making, per step, exactly the calls the master makes (the sequence of one "
                 "step, counted by instrumenting the master's slaves, with the same number of values per call), best "
                 "of the repeats. 'Master on no-op FMUs': the master itself on a mirror of the scenario in which every "
                 "unit is a no-op FMU (same connections, recorded outputs, fixed inputs"
                 + ("" if all(r["same_calls"] for r in rows) else "; NOTE: its call sequence differed") +
                 "). FMU compute = time inside FMU calls in the real run minus the floor, so floor + compute is the "
                 "time inside FMU calls and wall / (floor + compute) = 1 + overhead / (inside FMU calls).")
    return lines


# ---------------------------------------------------------------------------------------------- targets

def targets(rows_a, ratios, runs_b, info_b, rows_c):
    lines = []
    seed_c = next((r for r in rows_c if r["system"] == "seed" and "4 s" in r["label"]), None)
    if seed_c:
        x = (seed_c["master_time"] + seed_c["floor"]) / seed_c["floor"]
        y = seed_c["noop_wall"] / seed_c["floor"]
        lines.append(f"- Seed, 4 s at 1 ms (Gauss-Seidel, extrapolation 2), within 3x the bare FMU-call floor: the "
                     f"master's cost without the FMUs' compute is {x:.2f}x the floor "
                     f"(overhead {1e6 * seed_c['master_time']:.0f} us/step on a floor of {1e6 * seed_c['floor']:.0f} "
                     f"us/step); the master on no-op FMUs takes {y:.2f}x the floor: "
                     f"**{'met' if max(x, y) <= 3 else 'not met'}**.")
    seed_full = next((r for r in rows_a if r["system"] == "seed" and r["once"]), None)
    seed_rows = [r for r in rows_a if r["system"] == "seed" and not r["once"]]
    if seed_rows:
        q = lambda r, m, h: per_step(r["best"][m]) / per_step(r["best"][h])  # noqa: E731
        parts = [f"{r['stop']:g} s at {r['step']:g} s: {q(r, 'after', 'libcosim'):.2f} (every output / observer), "
                 f"{q(r, 'after_q', 'libcosim_bare'):.2f} (joint angles / nothing)" for r in seed_rows]
        faster = all(q(r, "after", "libcosim") < 1 and q(r, "after_q", "libcosim_bare") < 1 for r in seed_rows)
        gs = ", ".join(f"{q(r, 'gs2', 'libcosim'):.2f}" for r in seed_rows)
        full = ""
        if seed_full:
            fb = seed_full["best"]
            full = (f" The literal run, Jacobi over 4 s at 1 ms, completes in no host (zero-order-hold Jacobi is "
                    f"unstable there): the master stops after {fb['after']['steps']} steps, libcosim after "
                    f"{fb['libcosim']['steps']} (same trajectory), the container after {fb['container']['steps']}; up to "
                    f"there master/libcosim per step = {q(seed_full, 'after', 'libcosim'):.2f}. The stable 4 s run at "
                    f"1 ms is the master's Gauss-Seidel; at equal step (1e-4 s) Gauss-Seidel extrapolation 2 costs "
                    f"{gs} x libcosim's Jacobi per step (it makes 5 more get_real calls per step, see (c)).")
        lines.append(f"- Seed, faster than libcosim's fixed-step run of the same FMUs; master/libcosim per step, "
                     f"Jacobi ZOH after-step: {'; '.join(parts)}: **{'met' if faster else 'not met'}** at equal "
                     f"algorithm and step on the stable horizons.{full}")
    imp = next((r for r in rows_a if r["system"] == "impedance" and r["once"]), None)
    if imp:
        b = imp["best"]
        q = lambda m, h: per_step(b[m]) / per_step(b[h])  # noqa: E731
        done = all(b[k]["status"] == "ok" for k in ("after", "libcosim", "container"))
        lines.append(f"- Seed with interface models, 4 s at 1 ms, Jacobi ZOH in every host (the whole run completes "
                     f"in each: {'yes' if done else 'no'}): master/libcosim per step {q('after', 'libcosim'):.2f} "
                     f"(every output / observer), {q('after_q', 'libcosim_bare'):.2f} (joint angles / nothing); "
                     f"master/container {q('through_q', 'container'):.2f}; the default Gauss-Seidel ex2 on the plain "
                     f"seed against libcosim here: {per_step(next(r for r in rows_a if r['system'] == 'seed' and r['once'])['best']['gs2']) / per_step(b['libcosim']):.2f}: "
                     f"**{'met' if done and q('after', 'libcosim') < 1 else 'not met'}**.")
    gs2 = [r for r in runs_b if r["status"] == "ok" and r["family"] != "Gauss-Seidel ZOH"]
    best = max(((equal_wall_ratio(runs_b, r), r) for r in gs2), key=lambda x: x[0][0] if not math.isnan(x[0][0]) else -1,
               default=None)
    if best:
        (ratio, extra), r = best
        lines.append(f"- At equal wall time an error at least 10x lower than fixed-step Gauss-Seidel ZOH: best "
                     f"{ratio:.3g}x ({r['family']}, {r['label']}{', extrapolated' if extra else ''}): "
                     f"**{'met' if ratio >= 10 else 'not met'}**.")
    for r in runs_b:
        if r["family"] == "paper's step 0.05 s":
            ok = r["status"] == "ok"
            rel = r["error"] / info_b["motion"] if ok else math.nan
            lines.append(f"- Paper's 0.05 s step, {r['label']}: "
                         + (f"stable, max abs dq error {r['error']:.2e} rad = {100 * rel:.3g} % of the motion "
                            f"({info_b['motion']:.3f} rad), {r['stats']['steps']} steps, "
                            f"{r['stats'].get('iterations', 0)} iterations, {r['stats'].get('rejected_steps', 0)} "
                            f"rejected, {r['wall']:.1f} s: **{'met' if rel <= 0.01 else 'not met'}**."
                            if ok else f"{r['status']}: **not met**."))
    return lines


# ---------------------------------------------------------------------------------------------- main

def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs", help="where bench_masters.md and error_vs_walltime.png go")
    parser.add_argument("--repeat", type=int, default=3, help="repeats of the timed runs of (a) and (c), best kept")
    parser.add_argument("--quick", action="store_true", help="short horizons and fewer runs (a smoke test)")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="bench_masters_") as tmp:
        env = Env(tmp)
        if args.quick:
            horizons = {"seed": [(0.02, 1e-4)], "chain10": [(0.01, 1e-4)], "impedance": []}
            full, stop_b, c_stop = (0.3, 1e-3), 0.5, 0.05
        else:
            horizons = {"seed": [(0.1, 1e-4), (0.5, 1e-4)], "chain10": [(0.1, 1e-4), (0.5, 1e-4)], "impedance": []}
            full, stop_b, c_stop = (4.0, 1e-3), 4.0, 4.0
        # (b) first: the fmpy-hosted master only, before libcosim shares the process
        runs_b, info_b = section_b(env, stop_b, args.quick)
        rows_a = section_a(env, horizons, full, args.repeat)
        # (c): the target run (seed, 4 s at 1 ms, GS ex2) is (b)'s; the Jacobi and GS ex2 runs of (a) at 0.5 s
        gs2_1ms = next(r for r in runs_b if r["family"] == "Gauss-Seidel extrapolation 2" and r["kw"]["step"] == 1e-3) \
            if not args.quick else None
        configs = [("seed", f"Gauss-Seidel ex2, {c_stop:g} s at 1 ms", dict(stop_time=c_stop, step=1e-3, **GS2), gs2_1ms)]
        for row in rows_a:
            if row["once"] or row["stop"] != max(s for s, _ in horizons[row["system"]]):
                continue
            for key, kw, name in (("after", JACOBI_AFTER, "Jacobi ZOH after-step"), ("gs2", GS2, "Gauss-Seidel ex2")):
                configs.append((row["system"], f"{name}, {row['stop']:g} s at {row['step']:g} s",
                                dict(stop_time=row["stop"], step=row["step"], **kw), row["best"][key]))
        configs.append(("chain10", f"Gauss-Seidel ex2, {c_stop:g} s at 1 ms", dict(stop_time=c_stop, step=1e-3, **GS2),
                        None))
        rows_c = section_c(env, configs, args.repeat)

    import fmpy
    import libcosimpy.__about__ as lc
    md = ["# Master benchmarks: hydrocosim vs libcosim vs fmpy container", "",
          f"`{' '.join(['python', 'benchmarks/bench_masters.py'] + [shlex.quote(a) for a in sys.argv[1:]])}`, "
          f"{datetime.datetime.now().isoformat(timespec='seconds')}, "
          f"{platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, fmpy {fmpy.__version__}, "
          f"libcosimpy {getattr(lc, '__version__', '?')}; {time.perf_counter() - started:.0f} s in all. "
          f"Every run in one process on the same FMU files, built once at the start into a private directory.", "",
          "Systems: `seed` = scenarios/seed_three_link.toml (3 links, 3 cylinders, valve program: 5 FMU instances); "
          "`chain10` = a generated 10-link planar chain with one cylinder per joint (12 instances; see chain_toml() "
          "in the script); `impedance` = scenarios/seed_three_link_impedance.toml (the seed with interface models, "
          "for plain Jacobi masters).", "",
          "## (a) Wall time at equal fixed step: fixed-step Jacobi, zero-order hold", ""]
    lines_a, ratios = table_a(rows_a, args.repeat)
    md += lines_a
    md += ["", "## (b) Error against the monolithic reference vs wall time (seed, "
           f"{stop_b:g} s)", "", "![error vs wall time](error_vs_walltime.png)", ""]
    md += table_b(runs_b, info_b)
    md += ["", "## (c) The master's own overhead against the floor of bare FMU calls", ""]
    md += table_c(rows_c)
    md += ["", "## Targets (reported, not asserted)", ""]
    md += targets(rows_a, ratios, runs_b, info_b, rows_c)
    text = "\n".join(md) + "\n"
    plot_b(runs_b, out / "error_vs_walltime.png", stop_b)
    (out / "bench_masters.md").write_text(text, encoding="utf-8")
    print(text)
    log(f"wrote {out / 'bench_masters.md'} and {out / 'error_vs_walltime.png'}")


if __name__ == "__main__":
    main()
