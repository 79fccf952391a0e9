"""Command line: hydrocosim run | reference | export | build | sweep."""
import argparse
import os
import sys
from pathlib import Path

from .build import DEFAULT_FMU_DIR, PACKAGE_DIR, build_fmu, writable_folder
from .errors import BuildError, InputError, SimulationError

SEED = "seed_three_link.toml"
RUN_OPTIONS = ("coupling", "coupling_tolerance", "max_iterations", "adaptive", "error_tolerance", "min_step",
               "max_step", "energy_correction")


def default_scenario():
    for base in (PACKAGE_DIR / "scenarios", PACKAGE_DIR.parents[1] / "scenarios"):
        if (base / SEED).is_file():
            return base / SEED
    raise InputError(f"the seed scenario {SEED} was not found; give a scenario file")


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
    run.add_argument("scenario", nargs="?", help="scenario TOML file (default: the seed scenario)")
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
    run.add_argument("--fmu-dir", default=str(DEFAULT_FMU_DIR), help="where FMUs are built (default: build/fmus)")
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    run.add_argument("--no-plots", action="store_true", help="write results.csv only")
    run.add_argument("--compare", action="store_true", help="also solve the reference (reference.csv) and compare "
                                                            "the run with it (compare.csv, compare.png)")
    run.add_argument("--tolerance", type=_positive, help="with --compare: exit 1 if a variable's error exceeds R "
                                                         "of its range")


def _compare_parser(sub):
    cmp = sub.add_parser("compare", help="compare two results files: the error of every common variable")
    cmp.add_argument("results", help="results file (results.csv)")
    cmp.add_argument("reference", help="the file to compare it with (reference.csv)")
    cmp.add_argument("--tolerance", type=_positive, help="exit 1 if a variable's max abs error exceeds R of its "
                                                         "range (max - min)")
    cmp.add_argument("--out", help="where compare.csv and compare.png go (default: the folder of RESULTS)")
    cmp.add_argument("--no-plots", action="store_true", help="write compare.csv only")


def _parser():
    p = argparse.ArgumentParser(prog="hydrocosim", description="Hydraulic cylinders and multi-link mechanisms "
                                "as FMI 2.0 co-simulation units")
    sub = p.add_subparsers(dest="command", required=True)
    _run_parser(sub)
    _compare_parser(sub)
    ref = sub.add_parser("reference", help="solve a scenario as one stiff ODE system (the yardstick)")
    ref.add_argument("scenario", nargs="?", help="scenario TOML file (default: the seed scenario)")
    ref.add_argument("--out", help="output folder (default: results/<scenario name>)")
    ref.add_argument("--stop", type=_positive, help="stop time, s")
    ref.add_argument("--step", type=_positive, help="output interval, s (default: the scenario's step)")
    ref.add_argument("--rtol", type=_positive, help="relative tolerance (default: the scenario's, else 1e-10)")
    ref.add_argument("--no-progress", action="store_true", help="no progress bar")
    exp = sub.add_parser("export", help="write the scenario for another FMI host: osp, ssp or container")
    exp.add_argument("target", choices=["osp", "ssp", "container"],
                     help="osp: OspSystemStructure.xml + FMUs in --out DIR (libcosim); ssp: an SSP 1.0 archive "
                          "--out FILE.ssp; container: one FMU --out FILE.fmu (fmpy's container)")
    exp.add_argument("scenario", help="scenario TOML file")
    exp.add_argument("--out", required=True, help="output folder (osp) or file (ssp, container)")
    exp.add_argument("--step", type=_positive, help="communication step, s")
    exp.add_argument("--stop", type=_positive, help="stop time, s")
    exp.add_argument("--no-interface-models", action="store_true",
                     help="do not connect the interface models across cylinder-joint bonds")
    exp.add_argument("--fmu-dir", default=str(DEFAULT_FMU_DIR))
    swp = sub.add_parser("sweep", help="run the parameter study declared in a scenario's [study] table on Dask")
    swp.add_argument("scenario", help="scenario TOML file with a [study] table")
    swp.add_argument("--scheduler", help="address of a running Dask scheduler (default: an embedded LocalCluster)")
    swp.add_argument("--workers", type=int, default=2, help="worker processes of the embedded cluster (default 2)")
    swp.add_argument("--out", help="output folder (default: results/<name>_study, results/<name> if it ends so)")
    swp.add_argument("--fmu-dir", default=str(DEFAULT_FMU_DIR), help="where FMUs are built (default: build/fmus)")
    swp.add_argument("--no-progress", action="store_true", help="no progress bar")
    swp.add_argument("--no-plots", action="store_true", help="write study.parquet only")
    swp.add_argument("--dashboard", action="store_true", help="serve the embedded cluster's Dask dashboard (bokeh)")
    bld = sub.add_parser("build", help="build the FMUs a scenario needs and print their paths")
    bld.add_argument("scenario", nargs="?", help="scenario TOML file (default: the seed scenario)")
    bld.add_argument("--fmu-dir", default=str(DEFAULT_FMU_DIR))
    bld.add_argument("--force", action="store_true", help="rebuild even when up to date")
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
    from . import plugins
    from .scenario import load_scenario
    if args.algorithm is not None:
        try:
            plugins.algorithm_class(args.algorithm)
        except InputError as error:
            raise InputError(f"--algorithm: {error.args[0]}") from None
    options = {k: getattr(args, k) for k in RUN_OPTIONS if getattr(args, k) is not None}
    if options.get("max_iterations", 1) < 1:
        raise InputError("--max-iterations: must be a positive integer")
    if args.algorithm_option:
        options["algorithm_options"] = dict(args.algorithm_option)
    return load_scenario(args.scenario or default_scenario(), step=args.step, stop_time=args.stop,
                         algorithm=args.algorithm, extrapolation=args.extrapolation, propagation=args.propagation,
                         **options)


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
    from .plots import FIGURES, scenario_figures
    scenario = _run_scenario(args)
    _check_compare(args, scenario)
    out = _out_dir(args, scenario)
    stale = [out / "results.csv", out / "results.partial.csv", out / "compare.csv", out / "compare.png"]
    stale += [p for pattern in FIGURES for p in out.glob(pattern)]
    for path in stale:  # nothing of an earlier run may pass for this run's output
        path.unlink(missing_ok=True)
    fmus = fmu_paths(scenario, args.fmu_dir)
    st = scenario.settings
    print(f"running {scenario.path.name}: {st.stop_time - st.start_time:g} s at {st.step:g} s ({st.algorithm})",
          flush=True)
    update, close = _progress(not args.no_progress)
    try:
        results = co_simulate(scenario, fmus, progress=update, notify=_warn)
    except SimulationError as error:
        close()
        partial = error.args[1].write_csv(out / "results.csv") if len(error.args) > 1 else None
        if len(error.args) > 1 and error.args[1].stats.get("interrupted"):
            print(f"hydrocosim: {error.args[0]}; results up to then in {partial}", file=sys.stderr)
            return 130
        where = f"; results up to the failure in {partial}" if partial else ""
        raise SimulationError(f"{scenario.path}: {error.args[0]}{where}") from None
    close()
    print(f"wrote {results.write_csv(out / 'results.csv')}")
    if not args.no_plots:
        for fig in scenario_figures(results, scenario, out):
            print(f"wrote {fig}")
    _print_stats(results.stats)
    from .energy import supply_report
    for line in supply_report(results, scenario):
        print(line)
    return _compare_run(args, scenario, out) if args.compare else 0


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
    print(f"wrote {reference.write_csv(out / 'reference.csv')}")
    return report(out / "results.csv", out / "reference.csv", out, args.tolerance, plots=not args.no_plots)


def cmd_reference(args):
    from .reference import solve_reference
    from .scenario import load_scenario
    scenario = load_scenario(args.scenario or default_scenario(), step=args.step, stop_time=args.stop)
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
    scenario = load_scenario(args.scenario, step=args.step, stop_time=args.stop)
    out = Path(args.out)
    if args.target == "osp":
        writable_folder(out, "--out")
    elif out.is_dir():
        raise InputError(f"--out {out}: is a folder; {args.target} writes one file (e.g. --out {out / 'x'}."
                         f"{'ssp' if args.target == 'ssp' else 'fmu'})")
    else:
        writable_folder(out.parent, "--out")
    path, note, warnings = export.export(scenario, args.target, args.out, fmu_dir=args.fmu_dir,
                                         interface_models=not args.no_interface_models)
    print(note)
    for message in warnings:
        print(f"hydrocosim: warning: {message} (at the start; the host runs the plan)", file=sys.stderr)
    print(f"wrote {path}")
    return 0


def cmd_sweep(args):
    from .scenario import load_scenario
    from .study import load_study
    from .sweep import default_out_dir, summary_figure, summary_line, sweep
    if args.workers < 1:
        raise InputError(f"--workers: must be a positive integer, got {args.workers}")
    scenario = load_scenario(args.scenario)
    study = load_study(scenario)
    out = writable_folder(Path(args.out) if args.out else default_out_dir(scenario.path), "--out")
    rows, new = sweep(scenario, study, out, scheduler=args.scheduler, workers=args.workers, fmu_dir=args.fmu_dir,
                      progress=not args.no_progress, dashboard=args.dashboard)
    bad = [r for r in rows if r["status"] != "ok"]
    print(f"wrote {out / 'study.parquet'}: {summary_line(rows, new)}")
    for r in bad[:5]:
        print(f"  case {r['case']}: {r['status']}: {r['error']}", file=sys.stderr)
    if not args.no_plots:
        print(f"wrote {summary_figure(rows, study, out / 'summary.png')}")
    return 1 if bad else 0


def cmd_build(args):
    from .scenario import load_scenario, required_fmus
    scenario = load_scenario(args.scenario or default_scenario())
    for model, size in required_fmus(scenario):
        print(build_fmu(model, size, args.fmu_dir, force=args.force))
    return 0


def main(argv=None):
    args = _parser().parse_args(argv)
    commands = {"run": cmd_run, "reference": cmd_reference, "export": cmd_export, "build": cmd_build,
                "sweep": cmd_sweep, "compare": cmd_compare}
    try:
        return commands[args.command](args)
    except (InputError, SimulationError, BuildError) as error:
        print(f"hydrocosim: error: {error.args[0]}", file=sys.stderr)
        return error.exit_code
    except KeyboardInterrupt:
        print("hydrocosim: interrupted; no results written", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader of stdout went away (| head): nothing more can be said there
        sys.stdout = open(os.devnull, "w")  # so that the interpreter's flush at exit is quiet
        return 1
    except OSError as error:  # a file that cannot be read or written after the checks (a full disk, ...)
        print(f"hydrocosim: error: {error.filename or ''}: {error.strerror or error}", file=sys.stderr)
        return 1
    except Exception as error:
        if os.environ.get("HYDROCOSIM_DEBUG"):
            raise
        print(f"hydrocosim: internal error: {type(error).__name__}: {error} (a bug of hydrocosim: please report "
              f"it; HYDROCOSIM_DEBUG=1 shows the traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
