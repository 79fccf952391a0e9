"""What an accepted step costs with --adaptive against the fixed-step run of the same plan, in one process on the
same FMUs: steps, wall time per step, and its split into the FMU calls and the master itself.

    python benchmarks/bench_adaptive.py [--stop 0.5] [--fmu-dir DIR]

The seed (frictionless) and the friction seed under Gauss-Seidel with a second-order hold, error_tolerance 1e-4.
"""
import argparse
import sys
import tempfile
import time
import warnings

from hosts import SCENARIOS, Env, log, run_master

CASES = [("seed", SCENARIOS / "seed_three_link.toml"), ("friction seed", SCENARIOS / "seed_three_link_friction.toml")]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop", type=float, default=0.5)
    parser.add_argument("--fmu-dir", default=None)
    args = parser.parse_args()
    warnings.simplefilter("ignore")  # the stiffness check's warning for the friction seed's fixed step
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        env = Env(tmp, systems=[str(p) for _, p in CASES], fmu_dir=args.fmu_dir)
        for label, path in CASES:
            per = {}
            for adaptive in (False, True):
                sc = env.load(str(path), stop_time=args.stop, algorithm="gauss-seidel", extrapolation=2,
                              adaptive=adaptive)
                t0 = time.perf_counter()
                r = run_master(sc)
                s = r["stats"]
                n = s["steps"]
                per[adaptive] = s["wall_time"] / n
                rows.append(f"| {label} | {'adaptive' if adaptive else 'fixed 1 ms'} | {n} | {s['rejected_steps']} | "
                            f"{s['step_min']:.2g} to {s['step_max']:.2g} s | {1e6 * s['wall_time'] / n:.0f} | "
                            f"{1e6 * s['fmu_time'] / n:.0f} | {1e6 * s['master_time'] / n:.0f} | "
                            f"{per[adaptive] / per[False]:.2f} |")
                log(rows[-1], f"{time.perf_counter() - t0:.1f} s")
    print(f"Gauss-Seidel, extrapolation 2, 0-{args.stop:g} s; us per accepted step\n")
    print("| scenario | step | accepted steps | rejected | step range | wall / step | in FMUs | in the master "
          "| per step against fixed |")
    print("|---|---|---:|---:|---|---:|---:|---:|---:|")
    print("\n".join(rows))


if __name__ == "__main__":
    sys.exit(main())
