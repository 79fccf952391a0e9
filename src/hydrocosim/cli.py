"""Command line: hydrocosim run | reference | compare | export | build | sweep | scenarios."""
import argparse
import os
import signal
import sys
import threading
from contextlib import contextmanager
from pathlib import Path

from .build import DEFAULT_FMU_DIR, PACKAGE_DIR, build_fmu, writable_folder
from .errors import BuildError, InputError, SimulationError

SEED = "seed_three_link.toml"
SCENARIO_HELP = "scenario TOML file, or a shipped scenario's name (`hydrocosim scenarios`); default: the seed"
RUN_OPTIONS = ("coupling", "coupling_tolerance", "max_iterations", "adaptive", "error_tolerance", "min_step",
               "max_step", "energy_correction", "processes")


def scenarios_dir():
    """scenarios/: inside the installed package (wheel) or at the top of the source tree."""
    for base in (PACKAGE_DIR / "scenarios", PACKAGE_DIR.parents[1] / "scenarios"):
        if (base / SEED).is_file():
            return base
    raise InputError(f"the shipped scenarios (scenarios/{SEED}, ...) were not found: install hydrocosim from its "
                     f"source tree, or give a scenario file")


def shipped_scenarios():
    """{name: path} of the shipped scenarios, by name."""
    return {p.stem: p for p in sorted(scenarios_dir().glob("*.toml"))}


def default_scenario():
    """The seed scenario, the default of run, reference and build."""
    return scenarios_dir() / SEED


def shipped_scenario(name, what="not a shipped scenario"):
    """The shipped scenario NAME (or NAME.toml); else InputError naming it and listing the shipped names."""
    shipped = shipped_scenarios()
    stem = name.removesuffix(".toml")
    if stem in shipped and "/" not in name and os.sep not in name:
        return shipped[stem]
    raise InputError(f"{name}: {what}; the shipped scenarios are {', '.join(shipped)} (`hydrocosim scenarios` "
                     f"lists them)")


def scenario_path(text):
    """The scenario a command names: a path that exists wins, else a shipped name; None: the seed."""
    if text is None:
        return default_scenario()
    if Path(text).exists():
        return Path(text)
    return shipped_scenario(text, "no such scenario file, nor a shipped scenario")


def _positive(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}")
    return value


def _option(text):
    """KEY=VALUE of --algorithm-option: the value as a TOML value would read (number, true/false, text)."""
    import tomllib
    key, sep, value = text.partition("=")
    if not sep or not key.isidentifier():
        raise argparse.ArgumentTypeError(f"must be KEY=VALUE, got {text!r}")
    try:
        return key, tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        return key, value


def _run_parser(sub):
    run = sub.add_parser("run", help="co-simulate a scenario (default: the paper's example)")
    run.add_argument("scenario", nargs="?", help=SCENARIO_HELP)
    run.add_argument("--out", help="output folder (default: results/<scenario name>)")
    run.add_argument("--step", type=_positive, help="communication step, s")
    run.add_argument("--stop", type=_positive, help="stop time, s")
    run.add_argument("--algorithm", help="a registered algorithm (jacobi, gauss-seidel, iterative, auto, or a "
                                         "plug-in's), or module:Class for an experiment")
    run.add_argument("--algorithm-option", type=_option, action="append", default=[], metavar="KEY=VALUE",
                     help="a keyword argument of the algorithm (repeatable)")
    run.add_argument("--extrapolation", type=int, choices=[0, 1, 2], help="input extrapolation order")
    run.add_argument("--propagation", choices=["feedthrough", "after-step"],
                     help="outputs at a communication point: resolved through feedthrough (default) or as read "
                          "right after the step (libcosim, fmpy's SSP runner)")
    run.add_argument("--coupling", choices=["iqn-ils", "aitken"], help="interface solver of --algorithm iterative")
    run.add_argument("--coupling-tolerance", type=_positive, help="relative tolerance of the coupling iteration")
    run.add_argument("--max-iterations", type=int, help="iterations per step of --algorithm iterative")
    run.add_argument("--adaptive", action="store_true", default=None, help="error-controlled communication step")
    run.add_argument("--error-tolerance", type=_positive, help="relative local error per step (with --adaptive)")
    run.add_argument("--min-step", type=_positive, help="smallest communication step, s (with --adaptive)")
    run.add_argument("--max-step", type=_positive, help="largest communication step, s (with --adaptive)")
    run.add_argument("--energy-correction", action="store_true", default=None,
                     help="NEPCE-style energy correction at the power bonds (explicit schemes)")
    run.add_argument("--processes", type=int, help="processes the units are spread over, stepped at once (default 1)")
    run.add_argument("--fmu-dir", default=str(DEFAULT_FMU_DIR), help="where FMUs are built (default: build/fmus)")
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    run.add_argument("--no-plots", action="store_true", help="write results.csv only")
    run.add_argument("--compare", action="store_true", help="also solve the reference (reference.csv) and compare "
                                                            "the run with it (compare.csv, compare.png)")
    run.add_argument("--tolerance", type=_positive, help="with --compare: exit 1 if a variable's error exceeds R "
                                                         "of its range")
    run.add_argument("--force", action="store_true", help="run even above the limit of 1e8 communication steps")


def _compare_parser(sub):
    cmp = sub.add_parser("compare", help="compare two results files: the error of every common variable")
    cmp.add_argument("results", help="results file (results.csv)")
    cmp.add_argument("reference", help="the file to compare it with (reference.csv)")
    cmp.add_argument("--tolerance", type=_positive, help="exit 1 if a variable's max abs error exceeds R of its "
                                                         "range (max - min)")
    cmp.add_argument("--out", help="where compare.csv and compare.png go (default: the folder of RESULTS)")
    cmp.add_argument("--no-plots", action="store_true", help="write compare.csv only")


def _scenarios_parser(sub):
    """hydrocosim scenarios [NAME [--copy [DEST]] [--force]]."""
    sc = sub.add_parser("scenarios", help="list the shipped scenarios; NAME --copy [DEST]: copy one out to edit")
    sc.add_argument("name", nargs="?", help="a shipped scenario (NAME or NAME.toml): print its path, or with --copy "
                                            "copy it")
    sc.add_argument("--copy", nargs="?", const=".", metavar="DEST",
                    help="copy NAME to DEST, a file or a folder (default: NAME.toml in the current folder)")
    sc.add_argument("--force", action="store_true", help="with --copy: overwrite an existing file")


def _parser():
    p = argparse.ArgumentParser(prog="hydrocosim", description="Hydraulic cylinders and multi-link mechanisms "
                                "as FMI 2.0 co-simulation units")
    sub = p.add_subparsers(dest="command", required=True)
    _run_parser(sub)
    _compare_parser(sub)
    _scenarios_parser(sub)
    ref = sub.add_parser("reference", help="solve a scenario as one stiff ODE system (the yardstick)")
    ref.add_argument("scenario", nargs="?", help=SCENARIO_HELP)
    ref.add_argument("--out", help="output folder (default: results/<scenario name>)")
    ref.add_argument("--stop", type=_positive, help="stop time, s")
    ref.add_argument("--step", type=_positive, help="output interval, s (default: the scenario's step)")
    ref.add_argument("--rtol", type=_positive, help="relative tolerance (default: the scenario's, else 1e-10)")
    ref.add_argument("--no-progress", action="store_true", help="no progress bar")
    exp = sub.add_parser("export", help="write the scenario for another FMI host: osp, ssp or container")
    exp.add_argument("target", choices=["osp", "ssp", "container"],
                     help="osp: OspSystemStructure.xml + FMUs in --out DIR (libcosim); ssp: an SSP 1.0 archive "
                          "--out FILE.ssp; container: one FMU --out FILE.fmu (fmpy's container)")
    exp.add_argument("scenario", help="scenario TOML file, or a shipped scenario's name")
    exp.add_argument("--out", required=True, help="output folder (osp) or file (ssp, container)")
    exp.add_argument("--step", type=_positive, help="communication step, s")
    exp.add_argument("--stop", type=_positive, help="stop time, s")
    exp.add_argument("--no-interface-models", action="store_true",
                     help="do not connect the interface models across cylinder-joint bonds")
    exp.add_argument("--algorithm", choices=["fixedStep", "ecco"], default="fixedStep",
                     help="osp: libcosim's algorithm: fixedStep (default), or ecco, its adaptive energy-conservation "
                          "algorithm on the power bonds (run it with hydrocosim.libcosim_ecco; docs/exports.md)")
    exp.add_argument("--ecco", action="append", metavar="NAME=VALUE",
                     help="osp with --algorithm ecco: an ECCO parameter (repeatable): safety_factor, step_size, "
                          "min_step_size, max_step_size (s), min_change_rate, max_change_rate, p_gain, i_gain, "
                          "rel_tolerance, abs_tolerance")
    exp.add_argument("--variable-connections", action="store_true",
                     help="osp: connect variable by variable, not by the OSP-IS variable groups")
    exp.add_argument("--fmu-dir", default=str(DEFAULT_FMU_DIR))
    swp = sub.add_parser("sweep", help="run the parameter study declared in a scenario's [study] table on Dask")
    swp.add_argument("scenario", help="scenario TOML file with a [study] table, or a shipped one's name")
    swp.add_argument("--scheduler", help="address of a running Dask scheduler (default: an embedded LocalCluster)")
    swp.add_argument("--workers", type=int, default=2, help="worker processes of the embedded cluster (default 2)")
    swp.add_argument("--out", help="output folder (default: results/<name>_study, results/<name> if it ends so)")
    swp.add_argument("--fmu-dir", default=str(DEFAULT_FMU_DIR), help="where FMUs are built (default: build/fmus)")
    swp.add_argument("--no-progress", action="store_true", help="no progress bar")
    swp.add_argument("--no-plots", action="store_true", help="write study.parquet only")
    swp.add_argument("--restart", action="store_true",
                     help="run every case again, replacing study.parquet (default: resume, skipping finished cases)")
    swp.add_argument("--dashboard", action="store_true", help="serve the embedded cluster's Dask dashboard (bokeh)")
    bld = sub.add_parser("build", help="build the FMUs a scenario needs and print their paths")
    bld.add_argument("scenario", nargs="?", help=SCENARIO_HELP)
    bld.add_argument("--fmu-dir", default=str(DEFAULT_FMU_DIR))
    bld.add_argument("--force", action="store_true", help="rebuild even when up to date")
    bld.add_argument("--pure", action="store_true", default=None,
                     help="the physics core as Python alone, not compiled (default: compiled where a C compiler and "
                          "Cython are; HYDROCOSIM_PURE=1 makes every build pure)")
    return p


def _out_dir(args, scenario):
    """The output folder, checked writable before anything is computed."""
    return writable_folder(Path(args.out) if args.out else Path("results") / scenario.path.stem, "--out")


def _progress(enabled, desc="co-simulation"):
    if not enabled:
        return None, lambda: None
    from tqdm import tqdm
    bar = tqdm(total=100, unit="%", desc=desc, file=sys.stderr, disable=None,
               bar_format="{desc}: {percentage:3.0f}%|{bar}| [{elapsed}<{remaining}]")
    last = [0]

    def update(done, total):
        pct = int(100 * done / total)
        if pct > last[0]:
            bar.update(pct - last[0])
            last[0] = pct
    return update, bar.close


def _run_scenario(args):
    import math

    from . import plugins
    from .scenario import MAX_STEPS, StepLimitError, load_scenario
    if args.algorithm is not None:
        try:
            plugins.algorithm_class(args.algorithm)
        except InputError as error:
            raise InputError(f"--algorithm: {error.args[0]}") from None
    options = {k: getattr(args, k) for k in RUN_OPTIONS if getattr(args, k) is not None}
    for key in ("max_iterations", "processes"):
        if options.get(key, 1) < 1:
            raise InputError(f"--{key.replace('_', '-')}: must be a positive integer")
    if args.algorithm_option:
        options["algorithm_options"] = dict(args.algorithm_option)
    try:
        return load_scenario(scenario_path(args.scenario), step=args.step, stop_time=args.stop,
                             algorithm=args.algorithm, extrapolation=args.extrapolation, propagation=args.propagation,
                             max_steps=math.inf if args.force else MAX_STEPS, **options)
    except StepLimitError as error:
        raise InputError(f"{error.args[0]}; --force runs it anyway") from None


def _steps_line(s):
    if s.get("adaptive"):
        return (f"{s['steps']} accepted steps of {s['step_min']:.3g} to {s['step_max']:.3g} s, {s['rejected_steps']} "
                f"rejected")
    return f"{s['steps']} steps of {s['step']:g} s"


def _print_stats(s):
    print(f"{_steps_line(s)} ({s['algorithm']}, extrapolation {s['extrapolation']}): "
          f"wall {s['wall_time']:.2f} s, in FMUs {s['fmu_time']:.2f} s, in the master {s['master_time']:.2f} s")
    reduced = f", {s['reduced_order_steps']} with a lower-order hold" if s.get("reduced_order_steps") else ""
    print(f"coupling iterations {s['iterations']} (unconverged steps {s['unconverged_steps']}{reduced}), rejected "
          f"steps {s['rejected_steps']}, energy residual at the power bonds {s['energy_residual']:.3g} J")
    if "supply_energy_residual" in s:
        carried = s["supply_energy_carried"]
        print(f"of which at the supply-consumer bonds {s['supply_energy_residual']:.3g} J, of {carried:.4g} J they "
              f"carried ({100 * s['supply_energy_residual'] / carried if carried else 0.0:.2g} %)")
    for line in s.get("choices", []):
        print(line)
    _print_stiffness(s.get("stiffness"))


def _print_stiffness(stiffness):
    """Each bond's largest numbers, and the check's verdict where the scenario accepts it."""
    if not stiffness or not stiffness["bonds"]:
        return
    parts = [f"{bond}: " + ", ".join(f"{n} {x:.2g} (t = {t:.3g} s)" for n, (x, t) in numbers.items())
             for bond, numbers in stiffness["bonds"].items()]
    print("stiffness at the bonds, largest: " + "; ".join(parts))
    if stiffness["warnings"] and stiffness["accepted"]:
        print(f"{stiffness['warnings'][0]} (accepted by the scenario: {stiffness['accepted']})")


def _warn(message):
    """A warning of the run on stderr, between the progress bar's updates."""
    from tqdm import tqdm
    tqdm.write(f"hydrocosim: warning: {message}", file=sys.stderr)


def cmd_run(args):
    from .build import fmu_paths
    from .master import co_simulate
    scenario = _run_scenario(args)
    _check_compare(args, scenario)
    out = _out_dir(args, scenario)
    fmus = fmu_paths(scenario, args.fmu_dir)
    st = scenario.settings
    print(f"running {scenario.path.name}: {st.stop_time - st.start_time:g} s at {st.step:g} s ({st.algorithm})",
          flush=True)
    update, close = _progress(not args.no_progress)
    try:
        results = co_simulate(scenario, fmus, progress=update, notify=_warn)
    except SimulationError as error:
        close()
        stats = error.args[1].stats if len(error.args) > 1 else {}
        # beside the earlier results, which stay: only a complete run replaces them
        partial = error.args[1].write_csv(out / "results.csv") if len(error.args) > 1 else None
        if stats.get("interrupted"):
            print(f"hydrocosim: {error.args[0]}; results up to then in {partial}", file=sys.stderr)
            return 128 + (stats.get("signal") or signal.SIGINT)
        where = f"; results up to the failure in {partial}" if partial else ""
        raise SimulationError(f"{scenario.path}: {error.args[0]}{where}") from None
    close()
    return _write_outputs(args, scenario, results, out)


# what a run writes into its output folder; an earlier run's files of these names that this run does not
# write are removed once the new ones are in place (nothing of an earlier run may pass for this run's output)
RUN_OUTPUTS = ("results.csv", "results.partial.csv", "compare.csv", "compare.png")


def _staging_dir(out):
    """A fresh folder inside out where the run's outputs are written before they are moved into place (same
    file system: each move is an atomic rename). Named after the process, not made by mkdtemp (mode 0700)."""
    import shutil
    staging = out / f"partial-{os.getpid()}"
    shutil.rmtree(staging, ignore_errors=True)  # a folder of a dead process of the same number
    staging.mkdir(parents=True)
    return staging


def _write_outputs(args, scenario, results, out):
    """results.csv, the figures and (--compare) the comparison, written into a staging folder and moved into
    out only once all are complete: a write failure or a signal leaves the earlier results as they were."""
    import contextlib
    import io
    import shutil

    from .energy import supply_report
    staging = _staging_dir(out)
    printed, code, done = io.StringIO(), 0, set()  # done: the files written completely
    try:
        with _naming(out, staging, done):
            done.add(results.write_csv(staging / "results.csv").name)
            if not args.no_plots:
                from .plots import scenario_figures
                done.update(Path(p).name for p in scenario_figures(results, scenario, staging))
            _print_stats(results.stats)
            for line in supply_report(results, scenario):
                print(line)
            if args.compare:
                with contextlib.redirect_stdout(printed):
                    code = _compare_run(args, scenario, staging)
        written = _install(staging, out)
    except OSError as error:
        raise _write_failed(error, out, staging, results) from None
    except KeyboardInterrupt as interrupt:  # Ctrl-C or SIGTERM while plotting or comparing: keep the run
        if "results.csv" not in done:
            shutil.rmtree(staging, ignore_errors=True)
            raise
        for path in staging.iterdir():
            if path.name not in done:
                path.unlink()
        how = "terminated (SIGTERM)" if isinstance(interrupt, Terminated) else "interrupted"
        print(f"hydrocosim: {how} while writing the outputs; the finished run's results are in "
              f"{staging / 'results.csv'} (the earlier results in {out} are as they were)", file=sys.stderr)
        return 128 + signal.SIGTERM if isinstance(interrupt, Terminated) else 130
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    for name in written:
        print(f"wrote {out / name}")
    for line in printed.getvalue().splitlines():  # the comparison's table (its files are named above)
        if not line.startswith("wrote "):
            print(line.replace(str(staging), str(out)))
    return code


@contextmanager
def _naming(out, staging, done):
    """An OSError of a file in the staging folder named as the file it stands for in out. A write that fails
    after its file was opened (a full disk, a file too large) often says no name: the file being written
    then is the one written last of those not done."""
    try:
        yield
    except OSError as error:
        if not error.filename:
            files = sorted((p for p in staging.iterdir() if p.name not in done), key=lambda p: p.stat().st_mtime_ns)
            error.filename = str(files[-1]) if files else None
        error.staged = Path(error.filename) if error.filename else None
        if error.filename and str(error.filename).startswith(str(staging)):
            error.filename = str(out) + str(error.filename)[len(str(staging)):]
        raise


def _install(staging, out):
    """Move every file of staging into out (each an atomic replace), remove what an earlier run wrote that
    this one did not, then the staging folder; the names moved, in the order written."""
    from .plots import FIGURES
    names = [p.name for p in sorted(staging.iterdir(), key=lambda p: p.stat().st_mtime_ns)]
    stale = [out / n for n in RUN_OUTPUTS] + [p for pattern in FIGURES for p in out.glob(pattern)]
    for name in names:
        os.replace(staging / name, out / name)
    for path in stale:
        if path.name not in names:
            path.unlink(missing_ok=True)
    staging.rmdir()
    return names


def _write_failed(error, out, staging, results):
    """The OSError of a write as an error naming the file. The finished run is kept in the staging folder, which
    the message names: its results.csv, else (a full disk, a file too large) a compressed copy if that can be
    written; the earlier results are untouched."""
    import shutil
    what = f"could not write {error.filename or out}: {error.strerror or error}"
    untouched = f"(the earlier results in {out} are as they were)"
    kept, staged = staging / "results.csv", getattr(error, "staged", None)
    if staged is not None and staged != kept and staged.parent == staging:
        staged.unlink(missing_ok=True)  # the half-written file of the failed write
    if not kept.is_file():
        kept = _compressed(results, staging / "results.csv.bz2")
    if kept is None:
        shutil.rmtree(staging, ignore_errors=True)
        return SimulationError(f"{what}; the run finished, but its results could not be saved there either "
                               f"compressed {untouched}")
    how = " (bzip2-compressed: bunzip2 it)" if kept.suffix == ".bz2" else ""
    return SimulationError(f"{what}; the finished run's results are in {kept}{how} {untouched}")


def _compressed(results, path):
    """results as bzip2-compressed CSV (about a third of the size), or None if that cannot be written either."""
    import bz2
    try:
        with bz2.open(path, "wt", encoding="utf-8", newline="") as f:
            results.write_rows(f)
    except OSError:
        path.unlink(missing_ok=True)
        return None
    return path


def _check_compare(args, scenario):
    """--compare: the scenario must have a monolithic reference, known before anything is simulated."""
    if args.tolerance is not None and not args.compare:
        raise InputError("--tolerance: applies to --compare only")
    if args.compare:
        from .reference import MonolithicModel
        MonolithicModel(scenario)


def _compare_run(args, scenario, out):
    """run --compare: the reference of the same scenario beside results.csv, then the comparison."""
    from .compare import report
    from .reference import solve_reference
    update, close = _progress(not args.no_progress, "reference")
    try:
        reference = solve_reference(scenario, progress=update)
    finally:
        close()
    reference.write_csv(out / "reference.csv")
    return report(out / "results.csv", out / "reference.csv", out, args.tolerance, plots=not args.no_plots)


def cmd_reference(args):
    from .reference import solve_reference
    from .scenario import load_scenario
    scenario = load_scenario(scenario_path(args.scenario), step=args.step, stop_time=args.stop)
    out = _out_dir(args, scenario)
    update, close = _progress(not args.no_progress, "reference")
    try:
        results = solve_reference(scenario, rtol=args.rtol, progress=update)
    finally:
        close()
    path = results.write_csv(out / "reference.csv")
    s = results.stats
    print(f"wrote {path}")
    print(f"{s['method']} at rtol {s['rtol']:g}: {s['nfev']} right-hand-side evaluations, wall {s['wall_time']:.2f} s")
    return 0


def cmd_compare(args):
    from .compare import report
    return report(args.results, args.reference, args.out, args.tolerance, plots=not args.no_plots)


def cmd_export(args):
    from . import export
    from .scenario import load_scenario
    ecco = export.ecco_options(args.ecco)
    scenario = load_scenario(scenario_path(args.scenario), step=args.step, stop_time=args.stop)
    out = Path(args.out)
    if args.target == "osp":
        writable_folder(out, "--out")
    elif out.is_dir():
        raise InputError(f"--out {out}: is a folder; {args.target} writes one file (e.g. --out {out / 'x'}."
                         f"{'ssp' if args.target == 'ssp' else 'fmu'})")
    else:
        writable_folder(out.parent, "--out")
    path, note, warnings = export.export(scenario, args.target, args.out, fmu_dir=args.fmu_dir,
                                         interface_models=not args.no_interface_models, algorithm=args.algorithm,
                                         ecco=ecco, groups=not args.variable_connections)
    print(note)
    for message in warnings:
        print(f"hydrocosim: warning: {message} (at the start; the host runs the plan)", file=sys.stderr)
    print(f"wrote {path}")
    return 0


def cmd_sweep(args):
    """The sweep; SIGINT and SIGTERM (rc 130, 143) end it with how many cases are saved, without a traceback."""
    import signal

    from .scenario import load_scenario
    from .study import load_study
    from .sweep import Interrupted, default_out_dir, signals_as_interrupt, summary_figure, summary_line, sweep
    if args.workers < 1:
        raise InputError(f"--workers: must be a positive integer, got {args.workers}")
    rows = None
    with signals_as_interrupt() as received:
        try:
            scenario = load_scenario(scenario_path(args.scenario))
            study = load_study(scenario)
            out = writable_folder(Path(args.out) if args.out else default_out_dir(scenario.path), "--out")
            rows, new = sweep(scenario, study, out, scheduler=args.scheduler, workers=args.workers,
                              fmu_dir=args.fmu_dir, progress=not args.no_progress, dashboard=args.dashboard,
                              restart=args.restart)
            bad = [r for r in rows if r["status"] != "ok"]
            print(f"wrote {out / 'study.parquet'}: {summary_line(rows, new)}")
            for r in bad[:5]:
                print(f"  case {r['case']}: {r['status']}: {r['error']}", file=sys.stderr)
            if not args.no_plots:
                print(f"wrote {summary_figure(rows, study, out / 'summary.png')}")
            return 1 if bad else 0
        except KeyboardInterrupt as error:
            if isinstance(error, Interrupted):
                message = str(error)
            elif rows is not None:
                message = f"interrupted: {len(rows)} of {len(rows)} cases saved in {out / 'study.parquet'}"
            else:
                message = "interrupted before any case ran; nothing written"
            print(f"hydrocosim: {message}", file=sys.stderr)
            return 143 if signal.SIGTERM in received else 130


def cmd_scenarios(args):
    """The shipped scenarios: their list, one's path, or a copy of one to edit."""
    if args.force and args.copy is None:
        raise InputError("--force: applies to --copy only")
    if args.name is None:
        if args.copy is not None:
            raise InputError(f"--copy {args.copy}: name the scenario first: hydrocosim scenarios NAME --copy [DEST]")
        return _list_scenarios()
    source = shipped_scenario(args.name)
    print(source if args.copy is None else f"wrote {_copy_scenario(source, args.copy, args.force)}")
    return 0


def _list_scenarios():
    """Each shipped scenario's name and its file's description line."""
    import tomllib
    shipped = shipped_scenarios()
    width = max(map(len, shipped))
    for name, path in shipped.items():
        description = tomllib.loads(path.read_text(encoding="utf-8")).get("description", "")
        print(f"{name:<{width}}  {description}")
    return 0


def _copy_scenario(source, dest, force):
    """Copy a shipped file to DEST (a folder: DEST/NAME.toml); an existing file only with force."""
    import shutil
    target = Path(dest)
    if target.is_dir() or dest.endswith(("/", os.sep)):
        target = target / source.name
    if target.is_dir():
        raise InputError(f"--copy {target}: is a folder")
    if target.exists() and target.resolve() == source.resolve():
        raise InputError(f"--copy {target}: is the shipped file itself; copy it elsewhere")
    if target.exists() and not force:
        raise InputError(f"--copy {target}: exists; --force overwrites it")
    writable_folder(target.parent, "--copy")
    target.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(source, target)
    return target


def cmd_build(args):
    from .scenario import load_scenario, required_fmus
    scenario = load_scenario(scenario_path(args.scenario))
    for model, size in required_fmus(scenario):
        print(build_fmu(model, size, args.fmu_dir, force=args.force, pure=args.pure))
    return 0


class Terminated(KeyboardInterrupt):
    """SIGTERM (kill, timeout) taken like Ctrl-C where it comes outside a run's stepping loop (which takes both
    between steps): raised, so that every cleanup runs (temporary folders, FMU instances); exit 128 + 15."""


@contextmanager
def _signals(command, caught):
    """SIGTERM raised as Terminated while the command runs (the sweep handles its own), and appended to caught;
    its handler restored after; a run's temporary files (the unpacked FMUs, ...) in a private folder removed
    on every exit path."""
    import shutil
    import tempfile
    if command == "sweep" or threading.current_thread() is not threading.main_thread():
        yield
        return

    def terminate(signum, frame):
        caught.append(signum)
        raise Terminated()
    previous, saved_tempdir, private = signal.signal(signal.SIGTERM, terminate), tempfile.tempdir, None
    try:
        if command == "run":
            private = tempfile.tempdir = tempfile.mkdtemp(prefix="hydrocosim_run_")
        yield
    finally:
        signal.signal(signal.SIGTERM, previous if previous is not None else signal.SIG_DFL)
        tempfile.tempdir = saved_tempdir
        if private:
            shutil.rmtree(private, ignore_errors=True)


def main(argv=None):
    args = _parser().parse_args(argv)
    commands = {"run": cmd_run, "reference": cmd_reference, "export": cmd_export, "build": cmd_build,
                "sweep": cmd_sweep, "compare": cmd_compare, "scenarios": cmd_scenarios}
    caught = []  # the SIGTERM of the command, if one came
    try:
        with _signals(args.command, caught):
            return commands[args.command](args)
    except (InputError, SimulationError, BuildError) as error:
        print(f"hydrocosim: error: {error.args[0]}", file=sys.stderr)
        return error.exit_code
    except KeyboardInterrupt as interrupt:
        if isinstance(interrupt, Terminated) or caught:
            print("hydrocosim: terminated (SIGTERM); no results written", file=sys.stderr)
            return 128 + signal.SIGTERM
        print("hydrocosim: interrupted; no results written", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader of stdout went away (| head): nothing more can be said there
        sys.stdout = open(os.devnull, "w")  # so that the interpreter's flush at exit is quiet
        return 1
    except OSError as error:  # a file that cannot be read or written after the checks (a full disk, ...)
        names = " -> ".join(str(n) for n in (error.filename, error.filename2) if n) or "a file"
        print(f"hydrocosim: error: {names}: {error.strerror or error}", file=sys.stderr)
        return 1
    except Exception as error:
        if caught:  # SIGTERM came inside code that turned it into its own error (an FMU's call)
            print("hydrocosim: terminated (SIGTERM); no results written", file=sys.stderr)
            return 128 + signal.SIGTERM
        if os.environ.get("HYDROCOSIM_DEBUG"):
            raise
        print(f"hydrocosim: internal error: {type(error).__name__}: {error} (a bug of hydrocosim: please report "
              f"it; HYDROCOSIM_DEBUG=1 shows the traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
