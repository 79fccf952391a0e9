"""Energy balance after the valves close (t > tau): kinetic + locked-fluid energy is conserved by the
paper's model. Prints the drift of the total over 10 s after tau, over the largest kinetic energy
after tau, for the monolithic reference and for the co-simulation at each step and algorithm.

    python benchmarks/verify_energy.py [--fmu-dir build/fmus] [--steps 4e-3 2e-3 1e-3 5e-4] [--stop 12] [--quick]
"""
import argparse
import math
import time
from pathlib import Path

from hydrocosim.energy import energy_drift
from hydrocosim.errors import SimulationError
from hydrocosim.master import co_simulate
from hydrocosim.reference import solve_reference
from hydrocosim.scenario import load_scenario

SEED = Path(__file__).resolve().parents[1] / "scenarios" / "seed_three_link.toml"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fmu-dir", default="build/fmus")
    parser.add_argument("--steps", type=float, nargs="+", default=[4e-3, 2e-3, 1e-3, 5e-4])
    parser.add_argument("--rtols", type=float, nargs="+", default=[1e-6, 1e-8, 1e-10])
    parser.add_argument("--stop", type=float, default=12.0, help="simulated time, s (after tau = 2 s)")
    parser.add_argument("--quick", action="store_true", help="3 s, h = 2 ms, rtol 1e-6 only (a smoke test)")
    args = parser.parse_args()
    if args.quick:
        args.stop, args.steps, args.rtols = 3.0, [2e-3], [1e-6]
    stop = args.stop
    base = load_scenario(SEED, stop_time=stop)
    tau = base.instances["program"].parameter("tau")
    print(f"Seed scenario, 0-{stop:g} s; drift of the total energy over t in [{tau:g}, {stop:g}] s / max kinetic "
          f"energy there\n")
    print("| run | energy drift / max E_kin | wall time, s |")
    print("|---|---:|---:|")
    for rtol in args.rtols:
        t0 = time.perf_counter()
        ref = solve_reference(base, rtol=rtol)
        print(f"| monolithic reference, Radau, rtol {rtol:g} | {energy_drift(ref, base, tau):.2e} | "
              f"{time.perf_counter() - t0:.1f} |", flush=True)
    for algorithm, extrapolations in (("gauss-seidel", (0, 1, 2)), ("jacobi", (0, 1)), ("iterative", (1,))):
        for extrapolation in extrapolations:
            for h in args.steps:
                sc = load_scenario(SEED, stop_time=stop, step=h, algorithm=algorithm, extrapolation=extrapolation)
                t0 = time.perf_counter()
                try:
                    res = co_simulate(sc, fmu_dir=args.fmu_dir)
                    drift = energy_drift(res, sc, tau)
                    text = f"{drift:.2e}" if math.isfinite(drift) else "unstable"
                except SimulationError as error:
                    text = f"unstable (stopped at t = {error.args[1].time[-1]:.3g} s)"
                print(f"| {algorithm}, extrapolation {extrapolation}, h = {h * 1e3:g} ms | {text} | "
                      f"{time.perf_counter() - t0:.1f} |", flush=True)


if __name__ == "__main__":
    main()
