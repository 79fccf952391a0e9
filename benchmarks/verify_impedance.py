"""Coupling that is stable in any master: the seed scenario at a 1 ms step under plain fixed-step Jacobi
with zero-order hold, in this project's master, in libcosim (OSP export) and in fmpy's container FMU,
with plain force/position coupling and with interface models across a step
(scenarios/seed_three_link_impedance.toml). Prints max |dq error| against the
monolithic reference, or where a run failed.

    python benchmarks/verify_impedance.py [--step 1e-3] [--stop 4]
"""
import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from hydrocosim.build import build_fmu
from hydrocosim.errors import SimulationError
from hydrocosim.export import export_container, export_osp
from hydrocosim.master import co_simulate
from hydrocosim.reference import solve_reference
from hydrocosim.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
PLAIN = ROOT / "scenarios" / "seed_three_link.toml"
IMPEDANCE = ROOT / "scenarios" / "seed_three_link_impedance.toml"
JOINTS = ["arm.q[1]", "arm.q[2]", "arm.q[3]"]


def error(times, got, ref):
    n = min(len(times), len(ref.time))
    return max(float(np.max(np.abs(np.asarray(got[j])[:n] - ref[j][:n]))) for j in JOINTS), times[n - 1]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--step", type=float, default=1e-3)
    parser.add_argument("--stop", type=float, default=4.0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        fmus = tmp / "fmus"
        for model, size in (("HydraulicCylinder", None), ("Mechanism", 3), ("ValveProgram", 3)):
            build_fmu(model, size, fmus)
        kw = dict(stop_time=args.stop, step=args.step, algorithm="jacobi", extrapolation=0)
        ref = solve_reference(load_scenario(PLAIN, **kw), rtol=1e-9)
        motion = max(float(np.max(np.abs(ref[j] - ref[j][0]))) for j in JOINTS)
        rows = []
        for label, path in (("plain Q", PLAIN), ("with interface models", IMPEDANCE)):
            for host in ("hydrocosim master", "libcosim (OSP)", "fmpy container"):
                prop = "after-step" if host.startswith("libcosim") else "feedthrough"
                sc = load_scenario(path, propagation=prop, **kw)
                try:
                    if host == "hydrocosim master":
                        res = co_simulate(sc, fmu_dir=fmus)
                        got, times = res, res.time
                    elif host.startswith("libcosim"):
                        sys.path.insert(0, str(ROOT / "benchmarks"))
                        from libcosimpy.CosimExecution import CosimExecution
                        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
                        from verify_hosts import libcosim_run
                        log_output_level(CosimLogLevel.ERROR)
                        osp = export_osp(sc, tmp / f"osp_{label[:5]}", fmu_dir=fmus)
                        steps = int(round(args.stop / args.step))
                        saved = list(sys.path)
                        data = libcosim_run(CosimExecution.from_osp_config_file(str(osp)), JOINTS, steps)
                        sys.path[:] = saved
                        got = {j: np.concatenate([[ref[j][0]], data[j]]) for j in JOINTS}
                        times = ref.time
                    else:
                        import fmpy
                        fmu = export_container(sc, tmp / f"c_{label[:5]}.fmu", fmu_dir=fmus)
                        out = fmpy.simulate_fmu(str(fmu), stop_time=args.stop, output_interval=args.step,
                                                output=JOINTS)
                        got, times = out, out["time"]
                    err, until = error(times, got, ref)
                    text = (f"{err:.2e} rad ({100 * err / motion:.2f} % of the motion)" if np.isfinite(err) and
                            err < 10 else "diverged")
                except (SimulationError, Exception) as exc:  # a host reports a refused step its own way
                    text = f"failed ({type(exc).__name__}: {str(exc.args[0] if exc.args else exc)[:80]})"
                rows.append((label, host, text))
                print(rows[-1], file=sys.stderr, flush=True)
    print(f"Seed scenario, {args.stop:g} s, fixed-step Jacobi, zero-order hold, h = {args.step * 1e3:g} ms; "
          f"motion max |q(t) - q(0)| = {motion:.3f} rad\n")
    print("| coupling | host | max abs error in q over the run |")
    print("|---|---|---|")
    for row in rows:
        print("| " + " | ".join(row) + " |")


if __name__ == "__main__":
    main()
