"""libcosim's ECCO on the seed's power bonds against fixed-step libcosim and this project's master: the largest
joint-angle error against the monolithic reference, wall time and steps.

    python benchmarks/bench_ecco.py [--stop 4] [--ecco NAME=VALUE ...] [--fmu-dir DIR] [--out DIR]

Rows: libcosim fixed step (the default OSP export, 1 ms), libcosim ECCO (`--algorithm ecco`, default parameters),
libcosim ECCO with the tuned parameters (--ecco, default TUNED below), and the master (co_simulate on the seed as
loaded: Gauss-Seidel, second-order hold, 1 ms). ECCO runs through hydrocosim.libcosim_ecco (libcosim's own loader
takes one power bond, the seed has three). The error is taken at each run's own output times, the reference
(Radau, rtol 1e-9) solved at those times; wall: the stepping (and observing three angles) only, not loading.
"""
import argparse
import tempfile
import time

import numpy as np
from hosts import SEED, Env, as_files, joints, libcosim_execution, log, machine, markdown, run_master

from hydrocosim.export import ecco_options, export
from hydrocosim.reference import solve_reference
from hydrocosim.scenario import load_scenario

TUNED = ["abs_tolerance=1e-5"]  # the error estimate divides by abs_tolerance + rel_tolerance * (a step's largest
# energy residual): with rel_tolerance 1e-6 abs_tolerance sets it


def error(sc, times, values):
    """max |q - q_ref| over the joints, at the run's times up to the stop time."""
    keep = times <= sc.settings.stop_time + 1e-12
    ref = solve_reference(load_scenario(SEED, stop_time=sc.settings.stop_time), rtol=1e-9, times=times[keep])
    return max(float(np.max(np.abs(np.asarray(values[j])[keep] - ref[j]))) for j in joints(sc))


def run_fixed(sc, tmp):
    from hydrocosim.libcosim_ecco import record
    path, _, _ = export(as_files(sc), "osp", tmp / "fixed")
    execution, _ = libcosim_execution(path, sc.settings.step)
    simulators = {}
    for name in sc.instances:
        i = execution.slave_index_from_instance_name(name)
        simulators[name] = (i, {v.name.decode(): v.reference for v in execution.slave_variables(i)})
    return record(execution, simulators, joints(sc), sc.settings.stop_time)


def run_ecco(sc, tmp, label, given):
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    from hydrocosim.libcosim_ecco import ecco_execution, record
    log_output_level(CosimLogLevel.ERROR)
    path, _, _ = export(as_files(sc), "osp", tmp / label, algorithm="ecco", ecco=given)
    run = ecco_execution(path)
    try:
        return record(run.execution, run.simulators, joints(sc), sc.settings.stop_time), "ok"
    except RuntimeError as failure:
        return None, str(failure)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop", type=float, default=4.0)
    parser.add_argument("--ecco", action="append", metavar="NAME=VALUE", help=f"the tuned set (default {TUNED})")
    parser.add_argument("--fmu-dir", default=None)
    parser.add_argument("--out", default=None, help="also write the table to DIR/bench_ecco.md")
    args = parser.parse_args()
    tuned = args.ecco or TUNED
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        from pathlib import Path
        tmp = Path(tmp)
        env = Env(tmp, systems=["seed"], fmu_dir=args.fmu_dir)
        sc = env.load("seed", stop_time=args.stop)
        log("libcosim, fixed step")
        got = run_fixed(sc, tmp)
        rows.append(("libcosim, fixed step 1 ms (default OSP export)", error(sc, got["time"], got), got["wall"],
                     f"{len(got['time'])}", "ok"))
        for label, given in (("default", []), ("tuned", tuned)):
            log(f"libcosim, ECCO {label} {' '.join(given)}")
            got, status = run_ecco(sc, tmp, label, ecco_options(given))
            what = f"libcosim, ECCO, {'default parameters' if not given else ', '.join(given)}"
            if got is None:
                rows.append((what, np.nan, np.nan, "-", status))
                continue
            h = np.diff(np.concatenate([[0.0], got["time"]]))
            rows.append((what, error(sc, got["time"], got), got["wall"],
                         f"{len(h)} ({h.min() * 1e3:.3g} to {h.max() * 1e3:.3g} ms)", status))
        log("this project's master")
        master = env.load("seed", stop_time=args.stop)
        t0 = time.perf_counter()
        r = run_master(master)
        res = r["results"]
        rows.append(("this master (co_simulate: Gauss-Seidel, extrapolation 2, 1 ms)",
                     error(sc, np.asarray(res.time), res), r["wall"] if r["wall"] == r["wall"] else
                     time.perf_counter() - t0, f"{r['steps']}", r["status"]))
    lines = [f"Seed, 0-{args.stop:g} s, {machine()}", "",
             "| run | max \\|q error\\| rad | wall s | steps | status |", "|---|---|---|---|---|"]
    lines += [f"| {what} | {err:.2g} | {wall:.1f} | {steps} | {status} |" for what, err, wall, steps, status in rows]
    markdown(lines, args.out, "bench_ecco.md")


if __name__ == "__main__":
    main()
