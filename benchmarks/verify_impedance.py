"""Coupling that is stable in any master: the seed scenario at a 1 ms step under plain fixed-step Jacobi
with zero-order hold, in this project's master, in libcosim (OSP export) and in fmpy's container FMU,
with plain force/position coupling and with interface models across a step
(scenarios/seed_three_link_impedance.toml). Prints max |dq error| against the
monolithic reference, or where a run failed.

    python benchmarks/verify_impedance.py [--step 1e-3] [--stop 4] [--fmu-dir DIR]

The hosts are run by the runners of benchmarks/hosts.py.
"""
import argparse
import sys
import tempfile

import numpy as np
from hosts import Env, as_files, columns, log, run_container, run_libcosim, run_master

from hydrocosim.export import export_container, export_osp
from hydrocosim.reference import solve_reference

JOINTS = ["arm.q[1]", "arm.q[2]", "arm.q[3]"]
HOSTS = ("hydrocosim master", "libcosim (OSP)", "fmpy container")


def error(times, got, ref):
    n = min(len(times), len(ref.time))
    return max(float(np.max(np.abs(np.asarray(got[j])[:n] - ref[j][:n]))) for j in JOINTS), times[n - 1]


def host_run(env, host, sc, ref, tag):
    """(status, {joint: values at the reference's times from 0}, times) of one host on one scenario."""
    st = sc.settings
    if host == "hydrocosim master":
        r = run_master(sc)
        return r["status"], r["results"], (r["results"].time if r["results"] is not None else [])
    if host.startswith("libcosim"):
        osp = export_osp(as_files(sc), env.tmp / f"osp_{tag}")
        r = run_libcosim(osp, JOINTS, int(round(st.stop_time / st.step)), st.step)
        data = columns(r, JOINTS)
        return r["status"], {j: np.concatenate([[ref[j][0]], data[j]]) for j in JOINTS}, ref.time
    fmu = export_container(as_files(sc), env.tmp / f"c_{tag}.fmu")
    r = run_container(fmu, JOINTS, st.stop_time, st.step)
    if r["rows"] is None:
        return r["status"], None, []
    return r["status"], columns(r, JOINTS), st.step * np.arange(len(r["rows"]))


def cell(env, host, sc, ref, motion, tag):
    status, got, times = host_run(env, host, sc, ref, tag)
    if status != "ok":
        return status[:110] if status.startswith("failed") else f"failed ({status[:100]})"
    err, _ = error(times, got, ref)
    return f"{err:.2e} rad ({100 * err / motion:.2f} % of the motion)" if np.isfinite(err) and err < 10 else "diverged"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--step", type=float, default=1e-3)
    parser.add_argument("--stop", type=float, default=4.0)
    parser.add_argument("--fmu-dir", default=None, help="where the FMUs are built (default: a private folder)")
    args = parser.parse_args()
    kw = dict(stop_time=args.stop, step=args.step, algorithm="jacobi", extrapolation=0)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        env = Env(tmp, systems=("seed", "impedance"), fmu_dir=args.fmu_dir)
        ref = solve_reference(env.load("seed", **kw), rtol=1e-9)
        motion = max(float(np.max(np.abs(ref[j] - ref[j][0]))) for j in JOINTS)
        for label, system in (("plain Q", "seed"), ("with interface models", "impedance")):
            for host in HOSTS:
                prop = "after-step" if host.startswith("libcosim") else "feedthrough"
                sc = env.load(system, propagation=prop, **kw)
                rows.append((label, host, cell(env, host, sc, ref, motion, system)))
                log(rows[-1])
    print(f"Seed scenario, {args.stop:g} s, fixed-step Jacobi, zero-order hold, h = {args.step * 1e3:g} ms; "
          f"motion max |q(t) - q(0)| = {motion:.3f} rad\n")
    print("| coupling | host | max abs error in q over the run |")
    print("|---|---|---|")
    for row in rows:
        print("| " + " | ".join(row) + " |")


if __name__ == "__main__":
    sys.exit(main())
