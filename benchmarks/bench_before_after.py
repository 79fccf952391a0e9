"""The seed per FMU instance, an old revision's FMUs against this tree's: microseconds per communication step
inside each instance's calls, side by side in one run.

    python benchmarks/bench_before_after.py [--old b0347a8] [--repeat 3] [--stop 4] [--scenario FILE]

The old FMUs are built by the old revision itself, in a temporary git worktree (bench_cylinder.old_fmus);
both sets are driven by this tree's master at the seed's defaults (or another scenario's of the same FMUs,
--scenario), each run in a process of its own
(pythonfmu FMUs of one process share their Python modules by name), old and new alternating, the best of
--repeat kept per instance. Prints a Markdown table: us per step inside each instance's calls (FmuInstance's
clock over the whole run, initialization included), the ratio, and the whole run's wall time; then the
largest difference of the joint angles between the two.
"""
import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from bench_cylinder import ROOT, old_fmus

from hydrocosim.build import fmu_paths
from hydrocosim.scenario import load_scenario

SEED = ROOT / "scenarios" / "seed_three_link.toml"
WORKER = """import json, sys
import numpy as np
from hydrocosim import fmi2
from hydrocosim.master import co_simulate
from hydrocosim.scenario import load_scenario
made = []
init = fmi2.FmuInstance.__init__
def keep(self, *args, **kwargs):  # every instance the master makes, to read its clock after the run
    init(self, *args, **kwargs)
    made.append(self)
fmi2.FmuInstance.__init__ = keep
job = json.loads(sys.argv[1])
sc = load_scenario(job["scenario"], stop_time=job["stop"])
res = co_simulate(sc, job["fmus"])
np.save(job["q"], np.column_stack([res[f"arm.q[{k}]"] for k in (1, 2, 3)]))
steps = res.stats["steps"]
print(json.dumps({"fmu": {i.name: i.fmu_time / steps for i in made},
                  "wall": res.stats["wall_time"] / steps, "steps": steps}))
"""


def run_elsewhere(fmus, stop, q_file, scenario=SEED):
    job = json.dumps({"scenario": str(scenario), "stop": stop, "fmus": {k: str(v) for k, v in fmus.items()},
                      "q": str(q_file)})
    done = subprocess.run([sys.executable, "-c", WORKER, job], check=True, capture_output=True, text=True)
    return json.loads(done.stdout.splitlines()[-1])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--old", default="b0347a8", help="git revision of the old FMUs")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--stop", type=float, default=4.0, help="simulated time, s")
    parser.add_argument("--scenario", type=Path, default=SEED, help="a scenario of the seed's instances")
    args = parser.parse_args()
    sc = load_scenario(args.scenario)
    with tempfile.TemporaryDirectory(prefix="bench_before_after_") as tmp:
        tmp = Path(tmp)
        new = fmu_paths(sc, tmp / "fmus_new")
        old_dir = old_fmus(args.old, tmp)
        sets = {"old": {k: old_dir / v.name for k, v in new.items()}, "new": new}
        best = {}
        for _ in range(args.repeat):
            for which, fmus in sets.items():
                r = run_elsewhere(fmus, args.stop, tmp / f"q_{which}.npy", args.scenario)
                prev = best.get(which)
                best[which] = r if prev is None else {
                    "fmu": {n: min(t, prev["fmu"][n]) for n, t in r["fmu"].items()},
                    "wall": min(r["wall"], prev["wall"]), "steps": r["steps"]}
        dq = float(np.max(np.abs(np.load(tmp / "q_old.npy") - np.load(tmp / "q_new.npy"))))
    print(f"{args.scenario.stem} ({args.stop:g} s at {sc.settings.step:g} s, {sc.settings.algorithm}, extrapolation "
          f"{sc.settings.extrapolation}), FMUs of {args.old} (old) and of this tree (new), best of {args.repeat}\n")
    print("| FMU instance | FMU | old, us/step | new, us/step | old / new |\n|---|---|---:|---:|---:|")
    for name in sc.instances:
        o, n = 1e6 * best["old"]["fmu"][name], 1e6 * best["new"]["fmu"][name]
        print(f"| {name} | {new[name].stem} | {o:.0f} | {n:.0f} | {o / n:.1f} |")
    o, n = 1e6 * best["old"]["wall"], 1e6 * best["new"]["wall"]
    print(f"| the whole run (wall) | | {o:.0f} | {n:.0f} | {o / n:.1f} |")
    print(f"\nLargest difference of the joint angles, old against new: {dq:.3g} rad.")


if __name__ == "__main__":
    main()
