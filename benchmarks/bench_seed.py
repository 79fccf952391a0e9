"""Benchmark: the seed scenario co-simulated at its default settings against the monolithic reference.

    python benchmarks/bench_seed.py [--repeat 3] [--stop 4] [--fmu-dir build/fmus]

Prints one Markdown table: wall time (best of the repeats), the share spent inside FMU calls, and the
accuracy of the co-simulation against the reference at rtol 1e-10.
"""
import argparse
import time
from pathlib import Path

import numpy as np

from hydrocosim.master import co_simulate
from hydrocosim.reference import solve_reference
from hydrocosim.scenario import load_scenario

SEED = Path(__file__).resolve().parents[1] / "scenarios" / "seed_three_link.toml"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--fmu-dir", default="build/fmus")
    parser.add_argument("--stop", type=float, default=None, help="simulated time, s (default: the scenario's, 4)")
    args = parser.parse_args()
    sc = load_scenario(SEED, stop_time=args.stop)
    rows = []
    best = None
    for _ in range(args.repeat):
        res = co_simulate(sc, fmu_dir=args.fmu_dir)
        if best is None or res.stats["wall_time"] < best.stats["wall_time"]:
            best = res
    ref_runs = {}
    for rtol in (1e-8, 1e-10):
        t0 = time.perf_counter()
        ref_runs[rtol] = solve_reference(sc, rtol=rtol)
        ref_runs[rtol].stats["total"] = time.perf_counter() - t0
    ref = ref_runs[1e-10]
    s = best.stats
    dq = max(np.max(np.abs(best[f"arm.q[{k}]"] - ref[f"arm.q[{k}]"])) for k in (1, 2, 3))
    dp = max(np.max(np.abs(best[f"G1.{p}"] - ref[f"G1.{p}"])) for p in ("p1", "p2"))
    rows.append((f"co-simulation, {s['algorithm']}, h = {s['step']:g} s, extrapolation {s['extrapolation']}",
                 s["wall_time"], f"{100 * s['fmu_time'] / s['wall_time']:.1f} %",
                 f"{1e6 * s['wall_time'] / s['steps']:.0f} us/step", f"{dq:.2e} rad, {dp:.3g} Pa"))
    for rtol, r in ref_runs.items():
        rq = max(np.max(np.abs(r[f"arm.q[{k}]"] - ref[f"arm.q[{k}]"])) for k in (1, 2, 3)) if rtol != 1e-10 else 0.0
        rows.append((f"monolithic reference, Radau, rtol {rtol:g}", r.stats["total"], "-",
                     f"{r.stats['nfev']} RHS evaluations", f"{rq:.1e} rad" if rtol != 1e-10 else "(yardstick)"))
    print(f"Seed scenario, {sc.settings.stop_time:g} s simulated, best of {args.repeat} co-simulation runs\n")
    print("| run | wall time, s | inside FMU calls | cost | max error vs reference (q; G1 p1, p2) |")
    print("|---|---:|---:|---:|---|")
    for name, wall, share, cost, err in rows:
        print(f"| {name} | {wall:.2f} | {share} | {cost} | {err} |")
    print(f"\nco-simulation / reference (rtol 1e-10) wall-time ratio: {rows[0][1] / rows[2][1]:.2f}")


if __name__ == "__main__":
    main()
