"""Benchmark: wall time per step of the hydrocosim master against libcosim and fmpy's container FMU.

    python benchmarks/bench_hosts.py [--out docs] [--repeat 3] [--quick] [--fmu-dir DIR]

One run, one private FMU set (built once at the start, every scenario pinned to those files): wall time at
equal fixed step, fixed-step Jacobi with zero-order hold: the hydrocosim master (propagation after-step,
what libcosim does; feedthrough, what the container does) against libcosim (libcosimpy, OSP export) and
fmpy's container FMU (simulate_fmu), plus the master with Gauss-Seidel on the same horizon; the seed
scenario, a 10-link chain and the seed with interface models; best of --repeat, runs interleaved. Each host's
trajectory is checked against the master's with the same propagation.

Tables go to stdout and <out>/bench_hosts.md (bench_masters section (a)); progress to stderr.
"""
import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from hosts import (
    GS0,
    GS2,
    JACOBI_AFTER,
    JACOBI_THROUGH,
    Env,
    as_files,
    joints,
    log,
    markdown,
    per_step,
    provenance,
    run_container,
    run_libcosim,
    run_master,
)

from hydrocosim.export import export_container, export_osp

CONFIGS = {"after": JACOBI_AFTER, "after_q": JACOBI_AFTER, "through": JACOBI_THROUGH, "through_q": JACOBI_THROUGH,
           "gs0": GS0, "gs2": GS2}
LABELS = {"after": ("hydrocosim master, Jacobi ZOH", "after-step", "every output"),
          "after_q": ("hydrocosim master, Jacobi ZOH", "after-step", "joint angles"),
          "libcosim": ("libcosim (libcosimpy), OSP export, fixedStep", "after-step",
                       "every variable (last-value observer); joint angles read"),
          "libcosim_bare": ("libcosim (libcosimpy), OSP export, fixedStep", "after-step", "nothing (no observer)"),
          "through": ("hydrocosim master, Jacobi ZOH", "feedthrough", "every output"),
          "through_q": ("hydrocosim master, Jacobi ZOH", "feedthrough", "joint angles"),
          "container": ("fmpy container FMU, simulate_fmu", "feedthrough", "joint angles"),
          "gs0": ("hydrocosim master, Gauss-Seidel ZOH", "feedthrough", "every output"),
          "gs2": ("hydrocosim master, Gauss-Seidel extrapolation 2", "feedthrough", "every output")}
# (host, master run) pairs: the master doing the same, or as near as it gets
PAIRS = {"libcosim": [("after", "every output / observer")],
         "libcosim_bare": [("after_q", "joint angles / nothing")],
         "container": [("through_q", "joint angles / joint angles"), ("through", "every output / joint angles")]}


def runners(env, system, stop, step):
    """{run: (function, arguments)} of one system and horizon, in the order they run."""
    names = joints(env.load(system))
    sc = {key: env.load(system, stop_time=stop, step=step, **kw) for key, kw in CONFIGS.items()}
    for key in ("after_q", "through_q"):  # record the joint angles only, as the container does
        sc[key].record = [tuple(n.split(".", 1)) for n in names]
    tag = f"{system}_{stop:g}_{step:g}"
    osp = export_osp(as_files(sc["after"]), env.tmp / f"osp_{tag}")
    container = export_container(as_files(sc["through_q"]), env.tmp / f"container_{tag}.fmu")
    n_steps = int(round(stop / step))
    out = {key: (run_master, (sc[key],)) for key in ("after", "after_q")}
    out["libcosim"] = (run_libcosim, (osp, names, n_steps, step))
    out["libcosim_bare"] = (run_libcosim, (osp, names, n_steps, step, False))
    out.update({key: (run_master, (sc[key],)) for key in ("through", "through_q")})
    out["container"] = (run_container, (container, names, stop, step))
    out.update({key: (run_master, (sc[key],)) for key in ("gs0", "gs2")})
    return out, names


def agreement(best, names):
    """libcosim against the master after-step (its row k is the master's row k + 1), the container against
    the master with feedthrough: the largest difference in the joint angles."""
    for key, ref, shift in (("libcosim", "after", 1), ("container", "through", 0)):
        got, mres = best[key]["rows"], best[ref]["results"]
        if got is not None and len(got) and mres is not None:
            m = np.column_stack([mres[n] for n in names])[shift:]
            k = min(len(got), len(m))
            best[key]["diff"] = float(np.max(np.abs(got[:k] - m[:k])))


def section_a(env, horizons, full, repeat):
    """Per system and horizon: best-of-repeat wall times of the master and the two hosts."""
    out = []
    for system, cases in horizons.items():
        for stop, step in cases + ([full] if full else []):
            once = (stop, step) == full
            table, names = runners(env, system, stop, step)
            best = {}
            for r in range(1 if once else repeat):
                for key, (func, args) in table.items():
                    log(f"(a) {system} {stop:g} s at {step:g} s: {key}, repeat {r + 1}")
                    res = func(*args)
                    if key not in best or (res["status"] == "ok" and res["wall"] < best[key]["wall"]):
                        best[key] = res
            agreement(best, names)
            out.append({"system": system, "stop": stop, "step": step, "steps": int(round(stop / step)), "once": once,
                        "best": best})
    return out


def ratio_text(b, key, r):
    if key in PAIRS:
        return "; ".join(f"{per_step(b[m]) / per_step(r):.2f} ({what})" for m, what in PAIRS[key])
    if key in ("gs0", "gs2") and b["libcosim"]["status"] == "ok":
        return f"{per_step(r) / per_step(b['libcosim']):.2f} (vs libcosim with observer)"
    return ""


def table_a(rows_a, repeat):
    lines = ["| system | horizon, step | run | propagation | recorded each step | steps done | wall time, s | us/step "
             "| load, s | ratio master/host (per step) | max abs dq vs master, rad | status |",
             "|---|---|---|---|---|---:|---:|---:|---:|---|---:|---|"]
    for row in rows_a:
        b, once = row["best"], " (once)" if row["once"] else ""
        for key, (label, prop, rec) in LABELS.items():
            r = b[key]
            diff = f"{r['diff']:.1e}" if "diff" in r else ("(reference)" if key in ("after", "through") else "")
            status = r["status"] if len(r["status"]) < 90 else r["status"][:87] + "..."
            lines.append(f"| {row['system']} | {row['stop']:g} s at {row['step']:g} s{once} "
                         f"| {label} | {prop} | {rec} | {r['steps']} | {r['wall']:.3f} | {1e6 * per_step(r):.0f} "
                         f"| {r.get('load', math.nan):.2f} | {ratio_text(b, key, r)} | {diff} | {status} |")
    lines.append("")
    lines.append(f"Wall time: initialization and the steps with what each records (the master: every output by "
                 f"default, or the joint angles only; libcosim's last-value observer samples every variable of every "
                 f"slave after each step and the joint angles are read from it; the container records the joint "
                 f"angles); loading and instantiating the FMUs is the 'load' column. Ratios per step (rows that failed "
                 f"stopped early). Best of {repeat} interleaved repeats (rows marked 'once': one run). The last column "
                 f"checks that the hosts computed the same trajectory as the master with the same propagation.")
    return lines


def q(row, master, host):
    return per_step(row["best"][master]) / per_step(row["best"][host])


def seed_target(rows_a):
    seed_full = next((r for r in rows_a if r["system"] == "seed" and r["once"]), None)
    seed_rows = [r for r in rows_a if r["system"] == "seed" and not r["once"]]
    if not seed_rows:
        return []
    parts = [f"{r['stop']:g} s at {r['step']:g} s: {q(r, 'after', 'libcosim'):.2f} (every output / observer), "
             f"{q(r, 'after_q', 'libcosim_bare'):.2f} (joint angles / nothing)" for r in seed_rows]
    faster = all(q(r, "after", "libcosim") < 1 and q(r, "after_q", "libcosim_bare") < 1 for r in seed_rows)
    gs = ", ".join(f"{q(r, 'gs2', 'libcosim'):.2f}" for r in seed_rows)
    full = ""
    if seed_full:
        fb = seed_full["best"]
        done = {k: "completes" if fb[k]["status"] == "ok" else "stops" for k in ("after", "libcosim", "container")}
        full = (f" The literal run, Jacobi over {seed_full['stop']:g} s at {seed_full['step']:g} s (zero-order-hold "
                f"Jacobi is unstable on the plain seed at 1 ms): the master {done['after']} after "
                f"{fb['after']['steps']} steps, libcosim {done['libcosim']} after {fb['libcosim']['steps']}, the "
                f"container {done['container']} after {fb['container']['steps']}; up to there master/libcosim per "
                f"step = {q(seed_full, 'after', 'libcosim'):.2f}. At equal step ({seed_rows[0]['step']:g} s) "
                f"Gauss-Seidel extrapolation 2 costs {gs} x libcosim's Jacobi per step (its extra get_real calls: "
                f"benchmarks/bench_floor.py).")
    return [f"- Seed, faster than libcosim's fixed-step run of the same FMUs; master/libcosim per step, Jacobi ZOH "
            f"after-step: {'; '.join(parts)}: **{'met' if faster else 'not met'}** at equal algorithm and step on "
            f"the stable horizons.{full}"]


def impedance_target(rows_a):
    imp = next((r for r in rows_a if r["system"] == "impedance" and r["once"]), None)
    seed = next((r for r in rows_a if r["system"] == "seed" and r["once"]), None)
    if not imp:
        return []
    b = imp["best"]
    done = all(b[k]["status"] == "ok" for k in ("after", "libcosim", "container"))
    gs = f"{per_step(seed['best']['gs2']) / per_step(b['libcosim']):.2f}" if seed else "-"
    return [f"- Seed with interface models, {imp['stop']:g} s at {imp['step']:g} s, Jacobi ZOH in every host (the "
            f"whole run completes in each: {'yes' if done else 'no'}): master/libcosim per step "
            f"{q(imp, 'after', 'libcosim'):.2f} (every output / observer), {q(imp, 'after_q', 'libcosim_bare'):.2f} "
            f"(joint angles / nothing); master/container {q(imp, 'through_q', 'container'):.2f}; the default "
            f"Gauss-Seidel ex2 on the plain seed against libcosim here: {gs}: "
            f"**{'met' if done and q(imp, 'after', 'libcosim') < 1 else 'not met'}**."]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs", help="where bench_hosts.md goes")
    parser.add_argument("--repeat", type=int, default=3, help="repeats of the timed runs, best kept")
    parser.add_argument("--quick", action="store_true", help="short horizons (a smoke test)")
    parser.add_argument("--fmu-dir", default=None, help="where the FMUs are built (default: a private folder)")
    args = parser.parse_args()
    started = time.perf_counter()
    if args.quick:
        horizons = {"seed": [(0.02, 1e-4)], "chain10": [(0.01, 1e-4)], "impedance": []}
        full = (0.3, 1e-3)
    else:
        horizons = {"seed": [(0.1, 1e-4), (0.5, 1e-4)], "chain10": [(0.1, 1e-4), (0.5, 1e-4)], "impedance": []}
        full = (4.0, 1e-3)
    with tempfile.TemporaryDirectory(prefix="bench_hosts_") as tmp:
        env = Env(tmp, systems=list(horizons), fmu_dir=args.fmu_dir)
        rows_a = section_a(env, horizons, full, args.repeat)
    import libcosimpy.__about__ as lc
    md = ["# Master benchmarks: hydrocosim vs libcosim vs fmpy container", "",
          provenance("bench_hosts.py", started, f", libcosimpy {getattr(lc, '__version__', '?')}"), "",
          "Systems: `seed` = scenarios/seed_three_link.toml (3 links, 3 cylinders, valve program: 5 FMU instances); "
          "`chain10` = a generated 10-link planar chain with one cylinder per joint (12 instances; see chain_toml() "
          "in benchmarks/hosts.py); `impedance` = scenarios/seed_three_link_impedance.toml (the seed with interface "
          "models, for plain Jacobi masters).", "",
          "## (a) Wall time at equal fixed step: fixed-step Jacobi, zero-order hold", ""]
    md += table_a(rows_a, args.repeat)
    md += ["", "## Targets (reported, not asserted)", ""] + seed_target(rows_a) + impedance_target(rows_a)
    markdown(md, Path(args.out), "bench_hosts.md")


if __name__ == "__main__":
    sys.exit(main())
