"""The stiff case: the seed with rod friction and leakage (scenarios/seed_three_link_friction.toml) under every
plan, in this master and in libcosim (the OSP export), at two steps, against the monolithic reference (Radau,
rtol 1e-10): max |q - q_ref| over the joints and |p - p_ref| of G1, the observed order between the two steps,
the wall time, and what the stiffness check said. The frictionless seed under the export's plan for scale.

    python benchmarks/verify_friction.py [--steps 1e-3 5e-4] [--stop 4] [--fmu-dir DIR] [--out docs]
"""
import argparse
import dataclasses
import math
import sys
import tempfile
import time
import warnings

import numpy as np
from hosts import SCENARIOS, Env, as_files, columns, log, markdown, provenance, run_libcosim, run_master

from hydrocosim.export import export_osp, plan_export
from hydrocosim.master.stiffness import StiffnessWarning
from hydrocosim.reference import solve_reference

FRICTION = str(SCENARIOS / "seed_three_link_friction.toml")
JOINTS = ["arm.q[1]", "arm.q[2]", "arm.q[3]"]
PRESSURES = ["G1.p1", "G1.p2"]
PLANS = [  # (label, overrides, interface models, host)
    ("the seed's own plan: gauss-seidel, extrapolation 2", dict(algorithm="gauss-seidel", extrapolation=2), False,
     "master"),
    ("gauss-seidel, extrapolation 0", dict(algorithm="gauss-seidel", extrapolation=0), False, "master"),
    ("gauss-seidel, extrapolation 2, interface models", dict(algorithm="gauss-seidel", extrapolation=2), True,
     "master"),
    ("jacobi, extrapolation 2, interface models", dict(algorithm="jacobi", extrapolation=2), True, "master"),
    ("jacobi, extrapolation 0, interface models (the export's plan)", dict(algorithm="jacobi", extrapolation=0),
     True, "master"),
    ("iterative, extrapolation 2", dict(algorithm="iterative", extrapolation=2), False, "master"),
    ("auto", dict(algorithm="auto"), False, "master"),
    ("gauss-seidel, extrapolation 2, --adaptive", dict(algorithm="gauss-seidel", extrapolation=2, adaptive=True),
     False, "master"),
    ("libcosim on the OSP export (jacobi, extrapolation 0, interface models)", {}, True, "libcosim"),
]


def errors(times, got, ref):
    """(q error, G1 p error, complete): on the reference's grid, an adaptive run's results interpolated onto it."""
    times = np.asarray(times)
    n = min(len(times), len(ref.time))
    same = n == len(ref.time) and len(times) == n and np.allclose(times, ref.time)

    def col(j):
        return np.asarray(got[j])[:n] if same else np.interp(ref.time, times, np.asarray(got[j]))
    m = len(ref.time) if not same else n
    q = max(float(np.max(np.abs(col(j) - ref[j][:m]))) for j in JOINTS)
    p = max(float(np.max(np.abs(col(j) - ref[j][:m]))) for j in PRESSURES)
    return q, p, times[-1] >= ref.time[-1] - 1e-9


def run(env, system, label, overrides, imp, host, step, stop, ref, tag):
    """(q error, p error, wall, what the check said, steps) of one plan."""
    if host == "libcosim":
        sc = plan_export(env.load(system, step=step, stop_time=stop), "osp").scenario
        osp = export_osp(as_files(sc), env.tmp / f"osp_{tag}")
        r = run_libcosim(osp, JOINTS + PRESSURES, int(round(stop / step)), step)
        data = columns(r, JOINTS + PRESSURES)
        got = {j: np.concatenate([[ref[j][0]], data[j]]) for j in JOINTS + PRESSURES}
        return (*errors(ref.time, got, ref)[:2], r["wall"], "", r["steps"]) if r["status"] == "ok" else \
            (math.nan, math.nan, r["wall"], r["status"], r["steps"])
    sc = env.load(system, step=step, stop_time=stop, **overrides)
    if imp:
        sc = plan_export(sc, "osp").scenario  # the interface models connected as an export connects them
        sc = dataclasses.replace(sc, settings=dataclasses.replace(sc.settings, propagation="feedthrough", **overrides))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", StiffnessWarning)
        r = run_master(sc)
    said = "warns" if any(issubclass(w.category, StiffnessWarning) for w in caught) else ""
    if r["results"] is None or r["status"] != "ok":
        return math.nan, math.nan, r["wall"], r["status"][:60], r["steps"]
    q, p, _ = errors(r["results"].time, r["results"], ref)
    choices = r["stats"].get("choices") or []
    if choices:
        said = choices[0].split(", hold")[0].replace("auto: ", "")
    return q, p, r["wall"], said, r["steps"]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=float, nargs=2, default=[1e-3, 5e-4])
    parser.add_argument("--stop", type=float, default=4.0)
    parser.add_argument("--fmu-dir", default=None)
    parser.add_argument("--out", default=None, help="write friction_table.md there (docs)")
    args = parser.parse_args()
    started = time.perf_counter()
    table = {}
    with tempfile.TemporaryDirectory() as tmp:
        env = Env(tmp, systems=(FRICTION, "seed"), fmu_dir=args.fmu_dir)
        for step in args.steps:
            ref = solve_reference(env.load(FRICTION, step=step, stop_time=args.stop), rtol=1e-10)
            for k, (label, overrides, imp, host) in enumerate(PLANS):
                table[(label, step)] = run(env, FRICTION, label, overrides, imp, host, step, args.stop, ref,
                                           f"{k}_{step:g}")
                log(label, step, table[(label, step)])
            ref0 = solve_reference(env.load("seed", step=step, stop_time=args.stop), rtol=1e-10)
            for label, host in (("frictionless seed, the export's plan in this master", "master"),
                                ("frictionless seed, libcosim on the OSP export", "libcosim")):
                table[(label, step)] = run(env, "seed", label, dict(algorithm="jacobi", extrapolation=0), True,
                                           host, step, args.stop, ref0, f"seed_{host}_{step:g}")
                log(label, step, table[(label, step)])
    h1, h2 = args.steps
    lines = ["# The seed with rod friction under every plan", "",
             provenance("verify_friction.py", started), "",
             f"Max abs error over 0-{args.stop:g} s against the reference (Radau IIA, rtol 1e-10); order: "
             f"log(e({h1:g}) / e({h2:g})) / log({h1 / h2:g}); wall: the run at {h1:g} s (steps: accepted steps).", "",
             f"| plan | q error, {h1 * 1e3:g} ms | q error, {h2 * 1e3:g} ms | order | G1 p error, {h1 * 1e3:g} ms "
             f"| wall, {h1 * 1e3:g} ms | steps | the check at {h1 * 1e3:g} ms |",
             "|---|---:|---:|---:|---:|---:|---:|---|"]
    labels = [p[0] for p in PLANS] + ["frictionless seed, the export's plan in this master",
                                      "frictionless seed, libcosim on the OSP export"]
    for label in labels:
        (q1, p1, w1, said, n1), (q2, *_) = table[(label, h1)], table[(label, h2)]
        order = math.log(q1 / q2) / math.log(h1 / h2) if q1 > 0 and q2 > 0 else math.nan
        lines.append(f"| {label} | {q1:.2e} rad | {q2:.2e} rad | {order:.2f} | {p1:.2e} Pa | {w1:.2f} s | {n1} "
                     f"| {said} |")
    markdown(lines, args.out, "friction_table.md")


if __name__ == "__main__":
    sys.exit(main())
