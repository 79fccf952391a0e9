"""Verification: convergence order of the co-simulation against the monolithic reference.

    python benchmarks/verify_convergence.py [--fmu-dir build/fmus] [--stop 4.0] [--quick]

On the seed scenario (the paper's three-link arm) runs the matrix
  Gauss-Seidel, cylinders first  (program, G1, G2, G3, arm; the seed's order)
  Gauss-Seidel, mechanism first  (program, arm, G1, G2, G3)
    x extrapolation order 0, 1, 2 x communication steps 4, 2, 1, 0.5, 0.25 ms over --stop seconds,
  Jacobi (the order of stepping plays no part: every instance takes the previous communication
    point's values) x extrapolation 0, 1, 2 x the same steps, and 0.125 and 0.0625 ms, over the
    first --jacobi-stop seconds (Jacobi with held inputs is unstable on this stiff system, so only a
    short window is meaningful).
For each cell: the largest |q_k - q_k,ref| over the grid and the three joints (rad), and the largest
|p - p_ref| of G1's two chambers (Pa). A run an FMU refused (a chamber volume driven through zero), or
one with a non-finite or > 1 rad error or a pressure error above the supply pressure, is "unstable".
Then the observed order between consecutive steps, log2(e(h) / e(h/2)), and a fitted order
(least-squares slope of log e against log h) over the asymptotic range: the longest run of stable
steps ending at the smallest one in which every consecutive order is within 0.5 of the fitted one.

The FMUs are built (or reused) in --fmu-dir once at the start and every run loads a private copy.
The reference (scipy Radau, the scenario's rtol) is solved once per horizon with dense output on a grid
as fine as the smallest step and strided for the coarser ones. Prints Markdown (the command line and
date first) to be pasted into docs/verification.md; progress goes to stderr.
"""
import argparse
import datetime
import math
import shlex
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from hydrocosim.build import build_fmu
from hydrocosim.errors import SimulationError
from hydrocosim.master import co_simulate
from hydrocosim.reference import solve_reference
from hydrocosim.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SEED = ROOT / "scenarios" / "seed_three_link.toml"
JOINTS = ("arm.q[1]", "arm.q[2]", "arm.q[3]")
PRESSURES = ("G1.p1", "G1.p2")
ORDERS = {"cylinders first": ["program", "G1", "G2", "G3", "arm"],
          "mechanism first": ["program", "arm", "G1", "G2", "G3"]}
STEPS_MS = (4.0, 2.0, 1.0, 0.5, 0.25)
JACOBI_EXTRA_MS = (0.125, 0.0625)
QUICK_STEPS_MS = (4.0, 2.0, 1.0)
QUICK_JACOBI_MS = (0.5, 0.25, 0.125)
UNSTABLE_RAD = 1.0
FIT_BAND = 0.5


def reference_on_grid(stop, steps_ms):
    """One dense reference solve on a grid as fine as the smallest step; returns (Results, grid step)."""
    grid = min(steps_ms) * 1e-3
    for h in steps_ms:
        ratio = h * 1e-3 / grid
        if abs(ratio - round(ratio)) > 1e-9:
            raise SystemExit(f"step {h} ms is not a multiple of the reference grid {grid * 1e3} ms")
    n = int(round(stop / grid))
    if abs(n * grid - stop) > 1e-12:
        raise SystemExit(f"the horizon {stop} s is not a multiple of the smallest step {grid * 1e3} ms")
    return solve_reference(load_scenario(SEED, stop_time=stop), times=grid * np.arange(n + 1)), grid


def freeze_fmus(fmu_dir, private):
    """Build (or reuse) the seed's FMUs in fmu_dir once and copy them into private; {instance: path}.
    Every run loads these copies, so FMU sources edited (and FMUs rebuilt) while the matrix runs
    cannot change the FMUs halfway through it."""
    out = {}
    for inst in load_scenario(SEED).instances.values():
        built = build_fmu(inst.model, inst.size, fmu_dir)
        copy = Path(private) / built.name
        if not copy.exists():
            shutil.copy2(built, copy)
        out[inst.name] = copy
    return out


def run_cell(algorithm, order, extrapolation, h, stop, ref, grid, fmus):
    """(dq rad, dp Pa, note, wall s); dq = dp = None when the run is unstable."""
    sc = load_scenario(SEED, step=h, stop_time=stop, algorithm=algorithm, extrapolation=extrapolation)
    p_max = sc.instances["G1"].parameter("p_supply")  # an error larger than the whole pressure range
    if order is not None:
        sc.settings.order = list(order)
    t0 = time.perf_counter()
    try:
        res = co_simulate(sc, fmus=fmus)
    except SimulationError as error:
        partial = error.args[1] if len(error.args) > 1 else None
        t_fail = partial.time[-1] if partial is not None and len(partial.time) else math.nan
        return None, None, f"refused a step at t = {t_fail:.4g} s", time.perf_counter() - t0
    wall = time.perf_counter() - t0
    stride = int(round(h / grid))
    rt = ref.time[::stride]
    if len(rt) != len(res.time) or not np.allclose(rt, res.time, rtol=0, atol=1e-9):
        raise SystemExit(f"time grids differ for h = {h}: {len(res.time)} vs {len(rt)} points")
    dq = max(float(np.max(np.abs(res[n] - ref[n][::stride]))) for n in JOINTS)
    dp = max(float(np.max(np.abs(res[n] - ref[n][::stride]))) for n in PRESSURES)
    if not (math.isfinite(dq) and math.isfinite(dp)) or dq > UNSTABLE_RAD or dp > p_max:
        return None, None, f"error {dq:.3g} rad, {dp:.3g} Pa", wall
    return dq, dp, "", wall


def observed_orders(errors):
    """log2(e(h)/e(h/2)) between consecutive steps (None where either run is unstable)."""
    return [math.log2(a / b) if a and b else None for a, b in zip(errors[:-1], errors[1:])]


def slope(steps_ms, errors):
    return float(np.polyfit(np.log(steps_ms), np.log(errors), 1)[0])


def asymptotic_range(steps_ms, errors):
    """(first, last) indices of the asymptotic range, or None: the longest run of stable steps ending at
    the smallest step in which every consecutive order is within FIT_BAND of the slope fitted over
    the run (two steps at least)."""
    last = len(errors) - 1
    if last < 1 or errors[last] is None:
        return None
    first = last
    while first > 0 and errors[first - 1] is not None:
        first -= 1
    for start in range(first, last):
        fit = slope(steps_ms[start:], errors[start:])
        if all(abs(p - fit) <= FIT_BAND for p in observed_orders(errors[start:])):
            return start, last
    return None


def fitted_order(steps_ms, errors, span):
    """The least-squares slope of log e against log h over span (indices), or None."""
    if span is None or any(e is None for e in errors[span[0]:span[1] + 1]):
        return None
    return slope(steps_ms[span[0]:span[1] + 1], errors[span[0]:span[1] + 1])


def fmt_ms(h):
    return f"{h:g}"


def fmt_err(dq, dp):
    return "unstable" if dq is None else f"{dq:.2e} / {dp:.2e}"


def fmt_order(x):
    return "–" if x is None else f"{x:.2f}"


def provenance():
    """The code measured: the git commit of this checkout, and whether tracked files differ from it."""
    import subprocess

    import hydrocosim

    def git(*cmd):
        return subprocess.run(["git", "-C", str(ROOT), *cmd], capture_output=True, text=True).stdout.strip()

    try:
        commit = git("rev-parse", "--short", "HEAD")
        dirty = git("status", "--porcelain", "--untracked-files=no")
    except OSError:
        commit, dirty = "", ""
    package = Path(hydrocosim.__file__).resolve().parent
    inside = package.is_relative_to(ROOT.resolve())  # no path of the machine in a page that is committed
    where = f"hydrocosim from {package.relative_to(ROOT.resolve()) if inside else 'an installed copy'}"
    if not commit:
        return f"{where}, not a git checkout"
    return f"{where}, git commit {commit}" + (" with uncommitted changes to tracked files" if dirty else "")


def log(msg):
    print(msg, file=sys.stderr, flush=True)


def parse_args():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fmu-dir", default="build/fmus")
    parser.add_argument("--stop", type=float, default=None, help="horizon of the Gauss-Seidel runs, s "
                        "(default 4.0; 1.0 with --quick)")
    parser.add_argument("--jacobi-stop", type=float, default=0.2, help="horizon of the Jacobi runs, s")
    parser.add_argument("--quick", action="store_true",
                        help=f"smoke run: steps {QUICK_STEPS_MS} ms (Jacobi {QUICK_JACOBI_MS}), default --stop 1.0")
    args = parser.parse_args()
    args.stop = args.stop if args.stop is not None else (1.0 if args.quick else 4.0)
    return args


def plans(args):
    """(label, algorithm, order, extrapolation, horizon, steps) of every row of the matrix."""
    gs_steps = QUICK_STEPS_MS if args.quick else STEPS_MS
    jac_steps = QUICK_JACOBI_MS if args.quick else STEPS_MS + JACOBI_EXTRA_MS
    out = []
    for name, order in ORDERS.items():
        for ex in (0, 1, 2):
            out.append((f"Gauss-Seidel, {name}", "gauss-seidel", order, ex, args.stop, gs_steps))
    for ex in (0, 1, 2):
        out.append(("Jacobi", "jacobi", None, ex, args.jacobi_stop, jac_steps))
    return out


def references(matrix, stop, gs_steps):
    """{(horizon, steps): (reference, grid)}, and the yardstick's own error (dq, dp): the rtol 1e-10 reference
    against one 10x looser (an upper estimate)."""
    refs = {}
    for horizon, steps in {(p[4], p[5]) for p in matrix}:
        t0 = time.perf_counter()
        refs[horizon, steps] = reference_on_grid(horizon, steps)
        log(f"reference over {horizon:g} s on a {refs[horizon, steps][1] * 1e3:g} ms grid: "
            f"{time.perf_counter() - t0:.1f} s")
    tight = refs[stop, gs_steps][0]
    loose = solve_reference(load_scenario(SEED, stop_time=stop), rtol=1e-9, times=tight.time)
    ref_dq = max(float(np.max(np.abs(loose[n] - tight[n]))) for n in JOINTS)
    ref_dp = max(float(np.max(np.abs(loose[n] - tight[n]))) for n in PRESSURES)
    return refs, (ref_dq, ref_dp)


def run_matrix(matrix, refs, fmus):
    rows = []  # (label, ex, horizon, steps, errors dq, errors dp)
    for label, algorithm, order, ex, horizon, steps in matrix:
        ref, grid = refs[horizon, steps]
        dqs, dps = [], []
        for h in steps:
            dq, dp, note, wall = run_cell(algorithm, order, ex, h * 1e-3, horizon, ref, grid, fmus)
            dqs.append(dq)
            dps.append(dp)
            log(f"{label}, ex {ex}, h {h:g} ms: {fmt_err(dq, dp)} {note} ({wall:.1f} s)")
        rows.append((label, ex, horizon, steps, dqs, dps))
    return rows


def print_errors(args, rows, all_steps, ref_err, wall0):
    cmd = " ".join(["python", "benchmarks/verify_convergence.py"] + [shlex.quote(a) for a in sys.argv[1:]])
    rtol = load_scenario(SEED).reference.get("rtol", 1e-10)
    print(f"<!-- generated by: {cmd} -->")
    print(f"<!-- on {datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC, "
          f"{time.perf_counter() - wall0:.0f} s of wall time -->")
    print()
    print(f"Command: `{cmd}`  ")
    print(f"Code: {provenance()}.")
    print()
    print(f"Seed scenario (three-link arm), error against the monolithic reference (Radau, rtol {rtol:g}) "
          f"over the whole communication grid: Gauss-Seidel over 0-{args.stop:g} s, Jacobi over "
          f"0-{args.jacobi_stop:g} s. Cell: max |dq| over the three joints, rad / max |dp| of G1 (p1, p2), Pa. "
          f"\"unstable\": an FMU refused a step (a chamber volume went through zero) or the error was "
          f"non-finite, > {UNSTABLE_RAD:g} rad or, in pressure, above the supply pressure; \"·\": not run. "
          f"Jacobi ignores the order of stepping (every instance takes the previous communication point's "
          f"values). The reference's own error, estimated against rtol 1e-9: {ref_err[0]:.1e} rad, "
          f"{ref_err[1]:.1e} Pa.")
    print()
    head = "| method | extrapolation | horizon, s | " + " | ".join(f"h = {fmt_ms(h)} ms" for h in all_steps) + " |"
    print(head)
    print("|---|---:|---:|" + "---:|" * len(all_steps))
    for label, ex, horizon, steps, dqs, dps in rows:
        cells = {h: fmt_err(dq, dp) for h, dq, dp in zip(steps, dqs, dps)}
        print(f"| {label} | {ex} | {horizon:g} | " + " | ".join(cells.get(h, "·") for h in all_steps) + " |")


def print_orders(rows, all_steps):
    print()
    print(f"Observed order log2(e(h) / e(h/2)) between consecutive steps; cell: order of the q error / of the "
          f"G1 pressure error; \"–\": a run of the pair is unstable. Fitted: least-squares slope of log e against "
          f"log h over the asymptotic range, the longest run of stable steps ending at the smallest one in which "
          f"every consecutive order of the q error is within {FIT_BAND:g} of the slope (both fits over that "
          f"range of the q error).")
    print()
    pairs = list(zip(all_steps[:-1], all_steps[1:]))
    print("| method | extrapolation | " + " | ".join(f"{fmt_ms(a)} → {fmt_ms(b)} ms" for a, b in pairs)
          + " | fitted (q / p) | fit range |")
    print("|---|---:|" + "---:|" * len(pairs) + "---:|---|")
    for label, ex, _, steps, dqs, dps in rows:
        oq, op = observed_orders(dqs), observed_orders(dps)
        cells = {(a, b): f"{fmt_order(x)} / {fmt_order(y)}" for a, b, x, y in zip(steps[:-1], steps[1:], oq, op)}
        span = asymptotic_range(steps, dqs)
        fq, fp = fitted_order(steps, dqs, span), fitted_order(steps, dps, span)
        where = "none" if span is None else f"{fmt_ms(steps[span[0]])}-{fmt_ms(steps[span[1]])} ms"
        print(f"| {label} | {ex} | " + " | ".join(cells.get(p, "·") for p in pairs)
              + f" | {fmt_order(fq)} / {fmt_order(fp)} | {where} |")


def main():
    args = parse_args()
    wall0 = time.perf_counter()
    matrix = plans(args)
    all_steps = sorted({h for p in matrix for h in p[5]}, reverse=True)
    with tempfile.TemporaryDirectory(prefix="verify_convergence_") as private:
        fmus = freeze_fmus(args.fmu_dir, private)
        refs, ref_err = references(matrix, args.stop, matrix[0][5])
        rows = run_matrix(matrix, refs, fmus)
    print_errors(args, rows, all_steps, ref_err, wall0)
    print_orders(rows, all_steps)


if __name__ == "__main__":
    main()
