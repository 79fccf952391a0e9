"""Compare two results files (a run and its reference, or any two runs), on their common columns at their
common time points: per variable the max abs error, the RMS error and the time of the max, the error relative
to the variable's range, an overlay plot of the worst variables, and a tolerance on the relative error.

The relative error of a variable is max |a - b| over its range: max - min of both files' values together
over the compared points (for a variable constant in both, its largest magnitude; zero in both, no error).
A tolerance R is met when every variable's relative error is at most R.
"""
from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import InputError
from .results import Results, read_csv

TIME_MATCH = 1e-9  # time points closer than this (relative to the largest |t|, at least 1 s) are the same point
PLOTTED = 4        # the worst variables in the overlay plot


@dataclass
class Row:
    """The difference of one variable, results minus reference."""
    name: str
    max_abs: float    # max |a - b|
    rms: float        # sqrt(mean((a - b)^2))
    t_max: float      # the time of the max
    scale: float      # the variable's range over both files
    relative: float   # max_abs / scale (inf where a value is not finite)


@dataclass
class Comparison:
    results: Path
    reference: Path
    time: np.ndarray       # the compared (common) time points
    a: dict                # name -> the results' values at them
    b: dict                # name -> the reference's values at them
    rows: list             # [Row], the worst relative error first
    tolerance: float | None = None

    def exceeded(self) -> list:
        """The rows above the tolerance (none without one)."""
        if self.tolerance is None:
            return []
        return [r for r in self.rows if not r.relative <= self.tolerance]


def load(path) -> Results:
    """A results file (results.read_csv), or InputError naming the file and what is wrong with it."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: results file not found")
    what = "not a results file ('time' then one column per variable, as hydrocosim run and reference write)"
    try:
        with open(path, encoding="utf-8") as f:
            header = f.readline().strip().split(",")
            if header[0] != "time" or len(header) < 2 or not all(header[1:]):
                raise InputError(f"{path}: {what}: its first line is {','.join(header)[:80]!r}")
            if not f.readline().strip():
                raise InputError(f"{path}: {what}: it has no rows")
        res = read_csv(path)
    except (ValueError, UnicodeDecodeError, IndexError) as error:
        raise InputError(f"{path}: {what}: {error}") from None
    if res.values.shape != (len(res.time), len(header) - 1):
        raise InputError(f"{path}: {what}: {len(header)} names in the header, rows of another length")
    if len(set(res.names)) != len(res.names):
        raise InputError(f"{path}: {what}: a column name appears twice")
    if not (np.all(np.isfinite(res.time)) and np.all(np.diff(res.time) > 0)):
        raise InputError(f"{path}: {what}: its times do not increase")
    return res


def common_points(ta, tb):
    """(indices into ta, indices into tb) of the time points the two grids share."""
    tol = TIME_MATCH * max(1.0, float(np.max(np.abs(ta))), float(np.max(np.abs(tb))))
    j = np.clip(np.searchsorted(tb, ta), 0, len(tb) - 1)
    below = np.clip(j - 1, 0, len(tb) - 1)
    nearest = np.where(np.abs(tb[below] - ta) < np.abs(tb[j] - ta), below, j)
    match = np.abs(tb[nearest] - ta) <= tol
    return np.nonzero(match)[0], nearest[match]


def difference(name, t, a, b) -> Row:
    """The Row of one variable with values a (results) and b (reference) at times t."""
    both = np.concatenate([a, b])
    if not np.all(np.isfinite(both)):
        bad = int(np.argmax(~(np.isfinite(a) & np.isfinite(b))))
        return Row(name, math.nan, math.nan, float(t[bad]), math.nan, math.inf)
    d = a - b
    i = int(np.argmax(np.abs(d)))
    scale = float(np.ptp(both)) or float(np.max(np.abs(both)))  # 0 only for a variable that is 0 in both
    max_abs = float(abs(d[i]))
    return Row(name, max_abs, float(np.sqrt(np.mean(d * d))), float(t[i]), scale, max_abs / scale if scale else 0.0)


def compare_files(results, reference, tolerance=None) -> Comparison:
    """Compare two results files; InputError (exit 2) if either is not one or they have nothing in common."""
    results, reference = Path(results), Path(reference)
    ra, rb = load(results), load(reference)
    names = [n for n in ra.names if n in set(rb.names)]
    if not names:
        raise InputError(f"{results}: no column in common with {reference}")
    ia, ib = common_points(ra.time, rb.time)
    if len(ia) < 2:
        raise InputError(f"{results}: its time grid ({len(ra.time)} points, {ra.time[0]:g} to {ra.time[-1]:g} s) "
                         f"shares {len(ia)} point(s) with that of {reference} ({len(rb.time)} points, "
                         f"{rb.time[0]:g} to {rb.time[-1]:g} s): they cannot be compared")
    t = ra.time[ia]
    a = {n: ra.column(n)[ia] for n in names}
    b = {n: rb.column(n)[ib] for n in names}
    rows = sorted((difference(n, t, a[n], b[n]) for n in names), key=lambda r: -r.relative)
    return Comparison(results, reference, t, a, b, rows, tolerance)


def table(comp: Comparison) -> str:
    """The comparison as a text table, the worst variable first."""
    t = comp.time
    lines = [f"{comp.results} against {comp.reference}: {len(comp.rows)} common variables at {len(t)} common "
             f"time points, {t[0]:g} to {t[-1]:g} s",
             "relative = max abs error / range (max - min of both files' values together over these points)"]
    if comp.tolerance is not None:
        lines.append(f"tolerance: relative <= {comp.tolerance:g}")
    lines.append(f"{'variable':24s} {'max abs error':>13s} {'RMS error':>11s} {'at t, s':>9s} {'range':>11s} "
                 f"{'relative':>10s}" + ("  verdict" if comp.tolerance is not None else ""))
    bad = {r.name for r in comp.exceeded()}
    for r in comp.rows:
        verdict = ("  EXCEEDS" if r.name in bad else "  ok") if comp.tolerance is not None else ""
        lines.append(f"{r.name:24s} {r.max_abs:13.4g} {r.rms:11.4g} {r.t_max:9.4f} {r.scale:11.4g} {r.relative:10.3g}"
                     + verdict)
    return "\n".join(lines)


def write_table(comp: Comparison, path) -> Path:
    """The rows as CSV: variable, max_abs_error, rms_error, t_at_max, range, relative_error."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", encoding="utf-8") as f:
        f.write("variable,max_abs_error,rms_error,t_at_max,range,relative_error\n")
        for r in comp.rows:
            f.write(f"{r.name},{r.max_abs:.17g},{r.rms:.17g},{r.t_max:.17g},{r.scale:.17g},{r.relative:.17g}\n")
    return path


def _label(path, other):
    """A file's name in the legend: with its folder when both files have the same name."""
    return f"{path.parent.name}/{path.name}" if path.name == other.name else path.name


def overlay_figure(comp: Comparison, path, count=PLOTTED) -> Path:
    """The worst variables, each against its reference (left) and the difference (right)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = comp.rows[:count]
    fig, axes = plt.subplots(len(rows), 2, figsize=(11, 1.2 + 2.1 * len(rows)), sharex=True, squeeze=False)
    la, lb = _label(comp.results, comp.reference), _label(comp.reference, comp.results)
    for (left, right), r in zip(axes, rows):
        a, b = comp.a[r.name], comp.b[r.name]
        left.plot(comp.time, a, color="tab:red", lw=1.2, label=la)
        left.plot(comp.time, b, "--", color="k", lw=1.0, label=lb)
        left.set_ylabel(r.name, fontsize=8)
        left.legend(fontsize=7, loc="best")
        right.plot(comp.time, a - b, color="tab:blue", lw=1.0)
        right.set_title(f"{r.name}: difference, max {r.max_abs:.3g} at t = {r.t_max:.3g} s "
                        f"({r.relative:.2g} of its range)", fontsize=8)
        for ax in (left, right):
            ax.grid(True, alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t, s")
    axes[0, 0].set_title(f"The {len(rows)} variables with the largest error relative to their range", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def report(results, reference, out=None, tolerance=None, plots=True, stream=None) -> int:
    """Compare, print the table, write compare.csv (and compare.png) into out (default: the results' folder);
    0, or 1 if a variable exceeds the tolerance (said on stderr)."""
    stream = stream or sys.stdout
    comp = compare_files(results, reference, tolerance)
    out = Path(out) if out is not None else Path(results).parent
    print(table(comp), file=stream)
    written = [write_table(comp, out / "compare.csv")]
    if plots:
        written.append(overlay_figure(comp, out / "compare.png"))
    for path in written:
        print(f"wrote {path}", file=stream)
    bad = comp.exceeded()
    if bad:
        names = ", ".join(f"{r.name} ({r.relative:.3g})" for r in bad[:5]) + (", ..." if len(bad) > 5 else "")
        print(f"hydrocosim: {len(bad)} of {len(comp.rows)} variables exceed the tolerance {tolerance:g} of their "
              f"range: {names}", file=sys.stderr)
        return 1
    return 0
