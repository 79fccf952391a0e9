"""Sweep throughput: the same cases serially in one process against an embedded Dask LocalCluster of
2 worker processes, side by side in one run, plus the scheduler's overhead per task.

    python benchmarks/bench_sweep.py [--cases 8] [--stop 1.0] [--quick]

Prints a Markdown table: cases per minute, the ratio, per-case cost (also the median case's own wall time per
simulated second) and the cost model for N machines.
"""
import argparse
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

from hydrocosim.scenario import load_scenario
from hydrocosim.study import load_study
from hydrocosim.sweep import connect, fmu_bundle, run_case, sweep

ROOT = Path(__file__).resolve().parents[1]


def noop(x):
    return x


def scheduler_costs(workers=2, tasks=500):
    """(the scheduler's overhead per task, s; a LocalCluster's start, s)."""
    client, cluster = connect(workers=workers)
    try:
        client.submit(noop, 0).result()  # warm
        t0 = time.perf_counter()
        client.gather(client.map(noop, range(tasks), pure=False))
        per_task = (time.perf_counter() - t0) / tasks
    finally:
        client.close()
        cluster.close()
    t0 = time.perf_counter()
    client, cluster = connect(workers=workers)
    startup = time.perf_counter() - t0
    client.close()
    cluster.close()
    return per_task, startup


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=8)
    parser.add_argument("--stop", type=float, default=1.0, help="simulated time per case, s")
    parser.add_argument("--quick", action="store_true", help="2 cases of 0.1 s (a smoke test)")
    args = parser.parse_args()
    if args.quick:
        args.cases, args.stop = 2, 0.1
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        fmus = tmp / "fmus"  # fmu_bundle builds what the scenario needs
        values = ", ".join(f"{0.6e-6 + 0.8e-6 * i / max(args.cases - 1, 1):.6g}" for i in range(args.cases))
        text = (ROOT / "scenarios" / "seed_three_link.toml").read_text().replace(
            "stop_time = 4.0", f"stop_time = {args.stop}")
        text += f"""
[study]
[study.parameters]
"program.U" = {{ values = [{values}] }}
[study.metrics]
dq1 = {{ variable = "arm.q[1]", reduce = "change" }}
"""
        path = tmp / "bench.toml"
        path.write_text(text)
        sc = load_scenario(path)
        st = load_study(sc)
        bundle = fmu_bundle(sc, fmus)
        t0 = time.perf_counter()
        serial = [run_case(sc, i, v, st.metrics, bundle) for i, v in enumerate(st.cases)]
        t_serial = time.perf_counter() - t0
        t0 = time.perf_counter()
        rows, _ = sweep(sc, st, tmp / "out", workers=2, fmu_dir=fmus, progress=False)
        t_cluster = time.perf_counter() - t0
        assert all(r["status"] == "ok" for r in rows + serial)
        assert sorted(r["dq1"] for r in rows) == sorted(r["dq1"] for r in serial)
        per_task, startup = scheduler_costs()
    per_case = t_serial / args.cases
    median = statistics.median(r["wall_time"] for r in serial)
    print(f"Sweep throughput, {args.cases} cases of the seed scenario ({args.stop:g} s simulated, 1 ms, Gauss-Seidel "
          f"extrapolation 2), {platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}\n")
    print("| run | wall time, s | cases per minute | ratio |")
    print("|---|---:|---:|---:|")
    print(f"| serial, one process, FMUs loaded once | {t_serial:.1f} | {60 * args.cases / t_serial:.1f} | 1.00 |")
    print(f"| LocalCluster, 2 worker processes (cluster start included) | {t_cluster:.1f} | "
          f"{60 * args.cases / t_cluster:.1f} | {t_serial / t_cluster:.2f} |")
    print(f"\nPer-case cost {per_case:.2f} s (the serial wall time / cases, the first case's FMU loading included); "
          f"the median case's own wall time {median:.3f} s, **{median / args.stop:.3f} s per simulated second**; "
          f"scheduler overhead {1e3 * per_task:.2f} ms per task; LocalCluster start "
          f"{startup:.1f} s. Cost model for W worker processes on N machines: wall ~ start + ceil(cases / (N W)) x "
          f"per-case cost + cases x overhead per task.")


if __name__ == "__main__":
    main()
