"""Cross-host agreement: the exported seed scenario in libcosim (OSP and SSP), fmpy's container FMU and
fmpy's SSP runner, each against this project's master under the same algorithm (fixed-step Jacobi,
zero-order hold, 1e-4 s, first --stop seconds, 0.1 by default). Prints the largest relative difference per host.

    python benchmarks/verify_hosts.py [--fmu-dir build/fmus] [--stop 0.1]

The hosts are run by the runners of benchmarks/hosts.py, the ones bench_hosts.py times.
(The C host, tests/c_host/fmi2_host.c, is compared in tests/test_c_host.py: bit-identical.)
"""
import argparse
import sys
import tempfile

import numpy as np
from hosts import Env, as_files, columns, run_container, run_fmpy_ssp, run_libcosim, run_master

from hydrocosim.export import export_container, export_osp, export_ssp

STEP = 1e-4
JACOBI = dict(step=STEP, algorithm="jacobi", extrapolation=0)
STATES = ["arm.q[1]", "arm.q[2]", "arm.q[3]", "G1.p1", "G1.p2", "G2.p1", "G2.p2", "G3.p1", "G3.p2", "G1.Q"]
BENCH_STATES = ["G.p1", "G.p2", "G.Q"]


def worst(got, ref, names, shift=0):
    """The largest difference over names relative to the largest value of each; shift: got's row k is the
    reference's row k + shift."""
    return max(float(np.max(np.abs(np.asarray(got[n])[: len(ref.time) - shift] - ref[n][shift:]))
                     / np.max(np.abs(ref[n][shift:]))) for n in names)


def ok(run, what):
    if run["status"] != "ok":
        raise RuntimeError(f"{what}: {run['status']}")
    return run


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fmu-dir", default="build/fmus")
    parser.add_argument("--stop", type=float, default=0.1, help="simulated time of the seed runs, s")
    args = parser.parse_args()
    steps = int(round(args.stop / STEP))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        env = Env(tmp, systems=("seed", "bench"), fmu_dir=args.fmu_dir)
        after = env.load("seed", propagation="after-step", stop_time=args.stop, **JACOBI)
        through = env.load("seed", stop_time=args.stop, **JACOBI)
        bench = env.load("bench", propagation="after-step")
        m_after, m_through, m_bench = (ok(run_master(sc), f"master, {sc.path.name}")["results"]
                                       for sc in (after, through, bench))
        osp = export_osp(as_files(after), env.tmp / "osp")
        got = ok(run_libcosim(osp, STATES, steps, STEP), "libcosim, OSP")
        rows.append(("libcosim, OSP export", "after-step", worst(columns(got, STATES), m_after, STATES, shift=1)))
        ssp = export_ssp(as_files(after), env.tmp / "seed.ssp")
        got = ok(run_libcosim(ssp, STATES, steps, STEP), "libcosim, SSP")
        rows.append(("libcosim, SSP export", "after-step", worst(columns(got, STATES), m_after, STATES, shift=1)))
        fmu = export_container(as_files(through), env.tmp / "arm.fmu")
        got = ok(run_container(fmu, STATES, args.stop, STEP), "container")
        rows.append(("fmpy simulate_fmu, container export", "feedthrough", worst(columns(got, STATES), m_through,
                                                                                 STATES)))
        bssp = export_ssp(as_files(bench), env.tmp / "bench.ssp")
        got = ok(run_fmpy_ssp(bssp, BENCH_STATES, bench.settings.stop_time, bench.settings.step), "simulate_ssp")
        rows.append(("fmpy simulate_ssp, SSP export of cylinder_bench", "after-step",
                     worst(columns(got, BENCH_STATES), m_bench, BENCH_STATES, shift=1)))
    print("| host | master's propagation | max relative difference |")
    print("|---|---|---:|")
    for host, prop, err in rows:
        print(f"| {host} | {prop} | {err:.1e} |")


if __name__ == "__main__":
    sys.exit(main())
