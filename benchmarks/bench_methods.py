"""Benchmark: error against the monolithic reference vs wall time, per coupling method, on the seed scenario.

    python benchmarks/bench_methods.py [--out docs] [--stop 4] [--quick] [--fmu-dir DIR]

One run, one private FMU set (built once at the start): the seed over --stop seconds with Gauss-Seidel ZOH,
Gauss-Seidel with extrapolation 2, the iterative master (IQN-ILS), the adaptive master, Jacobi ZOH with
interface models (scenarios/seed_three_link_impedance.toml) and the paper's 0.05 s step, each against one
monolithic reference solved at the union of all runs' times; a log-log plot <out>/error_vs_walltime.png.

Tables go to stdout and <out>/bench_methods.md (bench_masters section (b)); progress to stderr.
"""
import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from hosts import GS0, GS2, Env, joints, log, markdown, provenance, run_master

from hydrocosim.reference import solve_reference

UNSTABLE_RAD = 1.0  # an error above this (or non-finite) is an unstable run
PAPER = "paper's step 0.05 s"


def seed_methods(quick=False):
    """(family, label, overrides[, system]) of the error-vs-wall-time runs on the seed."""
    m = []
    for h in (4e-3, 2e-3, 1e-3, 5e-4) if not quick else (4e-3, 2e-3):
        m.append(("Gauss-Seidel ZOH", f"h = {h * 1e3:g} ms", dict(step=h, **GS0)))
    for h in (2e-3, 1e-3, 5e-4) if not quick else (2e-3,):
        m.append(("Gauss-Seidel extrapolation 2", f"h = {h * 1e3:g} ms", dict(step=h, **GS2)))
    for h in (1e-2, 5e-3, 2e-3, 1e-3) if not quick else (1e-2,):
        m.append(("iterative IQN-ILS, extrapolation 1", f"h = {h * 1e3:g} ms",
                  dict(step=h, algorithm="iterative", extrapolation=1, coupling="iqn-ils")))
    for tol in (1e-3, 1e-4) if not quick else (1e-3,):
        m.append(("adaptive Gauss-Seidel extrapolation 2", f"tol = {tol:g}",
                  dict(step=1e-3, adaptive=True, error_tolerance=tol, **GS2)))
    for h in (1e-2, 5e-3, 2e-3, 1e-3) if not quick else (1e-2,):
        m.append(("Jacobi ZOH with interface models", f"h = {h * 1e3:g} ms",
                  dict(step=h, algorithm="jacobi", extrapolation=0), "impedance"))
    if not quick:  # it fails at t = 0.2 s after about a minute
        m.append((PAPER, "iterative IQN-ILS ex1, h = 50 ms",
                  dict(step=0.05, algorithm="iterative", extrapolation=1, coupling="iqn-ils")))
    m.append((PAPER, "iterative IQN-ILS ZOH, h = 50 ms (not asked: for comparison)",
              dict(step=0.05, algorithm="iterative", extrapolation=0, coupling="iqn-ils")))
    m.append((PAPER, "adaptive GS ex2, h0 = max = 50 ms, tol = 1e-3",
              dict(step=0.05, max_step=0.05, adaptive=True, error_tolerance=1e-3, **GS2)))
    return m


def errors(runs, qref, times, names):
    for r in runs:
        r["error"] = math.nan
        if r["status"] == "ok":
            idx = np.searchsorted(times, r["results"].time)
            q = np.column_stack([r["results"][n] for n in names])
            err = float(np.max(np.abs(q - qref[idx])))
            r["error"] = err
            if not math.isfinite(err) or err > UNSTABLE_RAD:
                r["status"] = f"unstable (max abs q error {err:.3g} rad)"


def section_b(env, stop, quick=False):
    runs = []
    for family, label, kw, *system in seed_methods(quick):
        log(f"(b) seed {stop:g} s: {family}, {label}")
        r = run_master(env.load(system[0] if system else "seed", stop_time=stop, **kw))
        r.update(family=family, label=label, kw=kw)
        runs.append(r)
    sc = env.load("seed", stop_time=stop)
    names = joints(sc)
    times = np.unique(np.concatenate([r["results"].time for r in runs if r["status"] == "ok"]))
    log(f"(b) monolithic reference at {len(times)} times")
    t0 = time.perf_counter()
    ref = solve_reference(sc, times=times)
    ref_wall = time.perf_counter() - t0
    qref = np.column_stack([ref[n] for n in names])
    errors(runs, qref, times, names)
    return runs, {"motion": float(np.max(np.abs(qref - qref[0]))), "ref_wall": ref_wall, "n_times": len(times),
                  "nfev": ref.stats.get("nfev"), "rtol": ref.stats.get("rtol")}


def equal_wall_ratio(runs, run):
    """err_GS-ZOH(wall of run) / err(run), log-log interpolation along the GS ZOH points
    (extrapolated along the end segment outside their range); (ratio, extrapolated?)."""
    pts = sorted((r["wall"], r["error"]) for r in runs
                 if r["family"] == "Gauss-Seidel ZOH" and r["status"] == "ok" and r["error"] > 0)
    if len(pts) < 2 or not (run["status"] == "ok" and run["error"] > 0):
        return math.nan, False
    lw, le = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    x = math.log(run["wall"])
    if lw[0] <= x <= lw[-1]:
        y, extra = float(np.interp(x, lw, le)), False
    else:
        i = 0 if x < lw[0] else len(lw) - 2
        y = le[i] + (le[i + 1] - le[i]) / (lw[i + 1] - lw[i]) * (x - lw[i])
        extra = True
    return math.exp(y) / run["error"], extra


def row_b(runs, r, info):
    s = r["stats"]
    ratio, extra = equal_wall_ratio(runs, r) if r["family"] != "Gauss-Seidel ZOH" else (math.nan, False)
    ratio_text = "" if math.isnan(ratio) else f"{ratio:.3g}{' (extrapolated)' if extra else ''}"
    err = "" if math.isnan(r["error"]) else f"{r['error']:.2e}"
    rel = "" if math.isnan(r["error"]) else f"{100 * r['error'] / info['motion']:.3g} %"
    status = r["status"] if len(r["status"]) < 100 else r["status"][:97] + "..."
    if s.get("unconverged_steps", 0):
        status += f"; {s['unconverged_steps']} steps not converged"
    return (f"| {r['family']} | {r['label']} | {s.get('steps', 0)} | {s.get('iterations', 0)} "
            f"| {s.get('rejected_steps', 0)} | {r['wall']:.2f} "
            f"| {1e6 * s.get('master_time', math.nan) / max(s.get('steps', 0), 1):.0f} "
            f"| {err} | {rel} | {ratio_text} | {status} |")


def table_b(runs, info):
    lines = ["| method | setting | steps | iterations | rejected steps | wall time, s "
             "| master's own time (wall - inside FMU calls), us/step | max abs q error, rad "
             "| error / motion | GS ZOH error at equal wall time / error | status |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    lines += [row_b(runs, r, info) for r in runs]
    lines.append("")
    lines.append(f"Error: the largest |q_k - q_k,ref| over the run's communication points and the three joints, "
                 f"against one monolithic reference (scipy Radau, rtol {info['rtol']:g}) solved at the union of all "
                 f"runs' times ({info['n_times']} points, {info['nfev']} RHS evaluations, {info['ref_wall']:.1f} s). "
                 f"Motion: max |q_k(t) - q_k(0)| = {info['motion']:.4f} rad. Wall time: the master's initialization "
                 f"and steps (FMU loading excluded). A run is unstable if an FMU refused a step or its error is "
                 f"non-finite or above {UNSTABLE_RAD:g} rad.")
    return lines


MARKERS = {"Gauss-Seidel ZOH": "o", "Gauss-Seidel extrapolation 2": "s", "iterative IQN-ILS, extrapolation 1": "^",
           "adaptive Gauss-Seidel extrapolation 2": "D", "Jacobi ZOH with interface models": "v", PAPER: "*"}


def plot_family(ax, runs, family, marker):
    pts = sorted((r["wall"], r["error"], r["label"]) for r in runs
                 if r["family"] == family and r["status"] == "ok" and r["error"] > 0)
    if not pts:
        return
    ax.loglog([p[0] for p in pts], [p[1] for p in pts], marker=marker, ms=9 if marker == "*" else 6,
              ls="-" if family != PAPER else "none", label=family)
    for w, e, label in pts:
        short = (label.split(",")[0] + ", 50 ms" if marker == "*"
                 else label.replace("h = ", "").replace("tol = ", "tol "))
        ax.annotate(short, (w, e), textcoords="offset points", xytext=(4, -11) if marker == "*" else (4, 4), fontsize=7)


def plot_b(runs, path, stop):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(8, 5.5))
    for family, marker in MARKERS.items():
        plot_family(ax, runs, family, marker)
    failed = [r for r in runs if r["status"] != "ok"]
    if failed:
        ax.text(0.02, 0.02, "unstable / failed: " + "; ".join(f"{r['family']} {r['label']}" for r in failed),
                transform=ax.transAxes, fontsize=7, va="bottom")
    ax.set_xlabel(f"wall time, s (seed scenario, {stop:g} s simulated)")
    ax.set_ylabel("max |q - q_ref| over 3 joints, rad")
    ax.set_title("Error against the monolithic reference vs wall time")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def paper_target(r, info):
    if r["status"] != "ok":
        return f"- Paper's 0.05 s step, {r['label']}: {r['status']}: **not met**."
    rel = r["error"] / info["motion"]
    return (f"- Paper's 0.05 s step, {r['label']}: stable, max abs dq error {r['error']:.2e} rad = {100 * rel:.3g} % "
            f"of the motion ({info['motion']:.3f} rad), {r['stats']['steps']} steps, "
            f"{r['stats'].get('iterations', 0)} iterations, {r['stats'].get('rejected_steps', 0)} rejected, "
            f"{r['wall']:.1f} s: **{'met' if rel <= 0.01 else 'not met'}**.")


def targets(runs, info):
    lines = []
    candidates = [r for r in runs if r["status"] == "ok" and r["family"] != "Gauss-Seidel ZOH"]
    best = max(((equal_wall_ratio(runs, r), r) for r in candidates),
               key=lambda x: x[0][0] if not math.isnan(x[0][0]) else -1, default=None)
    if best:
        (ratio, extra), r = best
        lines.append(f"- At equal wall time an error at least 10x lower than fixed-step Gauss-Seidel ZOH: best "
                     f"{ratio:.3g}x ({r['family']}, {r['label']}{', extrapolated' if extra else ''}): "
                     f"**{'met' if ratio >= 10 else 'not met'}**.")
    lines += [paper_target(r, info) for r in runs if r["family"] == PAPER]
    return lines


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs", help="where bench_methods.md and error_vs_walltime.png go")
    parser.add_argument("--stop", type=float, default=None, help="simulated time, s (default 4; 0.5 with --quick)")
    parser.add_argument("--quick", action="store_true", help="fewer runs and a short horizon (a smoke test)")
    parser.add_argument("--fmu-dir", default=None, help="where the FMUs are built (default: a private folder)")
    args = parser.parse_args()
    stop = args.stop if args.stop is not None else (0.5 if args.quick else 4.0)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="bench_methods_") as tmp:
        env = Env(tmp, systems=("seed", "impedance"), fmu_dir=args.fmu_dir)
        runs, info = section_b(env, stop, args.quick)
    plot_b(runs, out / "error_vs_walltime.png", stop)
    md = ["# Master benchmarks: error against the monolithic reference vs wall time", "",
          provenance("bench_methods.py", started), "",
          f"## (b) Error against the monolithic reference vs wall time (seed, {stop:g} s)", "",
          "![error vs wall time](error_vs_walltime.png)", ""]
    md += table_b(runs, info) + ["", "## Targets (reported, not asserted)", ""] + targets(runs, info)
    markdown(md, out, "bench_methods.md")
    log(f"wrote {out / 'error_vs_walltime.png'}")


if __name__ == "__main__":
    sys.exit(main())
