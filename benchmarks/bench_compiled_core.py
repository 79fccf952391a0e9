"""Benchmark and check: the compiled build of the FMUs' physics core against the pure one.

    python benchmarks/bench_compiled_core.py [--repeat 3] [--stop 4] [--skip-agreement] [--fmu-dir DIR]

Builds both FMU sets (hydrocosim.build.fmu_paths, pure=True / pure=False) into DIR/pure and DIR/compiled
(default: a temporary folder), then
- the agreement: every shipped scenario without a [study] table run to its end with each set, the largest
  relative difference over every recorded value (|a - b| / max(|a|, |b|), 0 where both are 0), and whether the
  results are bit for bit the same;
- the speed: the seed (scenarios/seed_three_link.toml, --stop s) with each set, interleaved, best of --repeat:
  wall time of the run (co_simulate: unpacking, instantiation, the steps), the process's CPU time over it, the
  time inside the FMU calls, per FMU instance;
- the size of each FMU file of the seed in both sets.
Each run is a process of its own (the FMUs' core package is cached by name for the whole process).
"""
import argparse
import json
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

import numpy as np

from hydrocosim.build import fmu_paths
from hydrocosim.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SEED = ROOT / "scenarios" / "seed_three_link.toml"

RUN = r"""
import json, sys, time
import numpy as np
from hydrocosim.master import co_simulate, system
from hydrocosim.scenario import load_scenario
path, stop, fmus, out = sys.argv[1], sys.argv[2], json.loads(sys.argv[3]), sys.argv[4]
per_fmu = {}
close = system.CoupledSystem.close
def closing(self):
    per_fmu.update({name: inst.fmu_time for name, inst in self.instances.items()})
    close(self)
system.CoupledSystem.close = closing
scenario = load_scenario(path, stop_time=float(stop)) if stop != "-" else load_scenario(path)
t0, c0 = time.perf_counter(), time.process_time()
results = co_simulate(scenario, fmus=fmus, notify=lambda message: None)
wall, cpu = time.perf_counter() - t0, time.process_time() - c0
np.save(out, np.column_stack([results.time, results.values]))
core = sys.modules["hydrocosim_fmu_core"]
print(json.dumps({"wall": wall, "cpu": cpu, "fmu_time": results.stats["fmu_time"], "per_fmu": per_fmu,
                  "core": core.core}))
"""


def run(path, fmus, out, stop="-"):
    done = subprocess.run([sys.executable, "-c", RUN, str(path), str(stop),
                           json.dumps({k: str(v) for k, v in fmus.items()}), str(out)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"{path.name}: {done.stderr[-1500:]}")
    return np.load(out), json.loads(done.stdout.strip().splitlines()[-1])


def max_relative(a, b):
    scale = np.maximum(np.abs(a), np.abs(b))
    diff = np.abs(a - b)
    rel = np.divide(diff, scale, out=np.zeros_like(diff), where=scale > 0)
    return float(np.max(rel)) if rel.size else 0.0


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--stop", type=float, default=4.0)
    parser.add_argument("--skip-agreement", action="store_true")
    parser.add_argument("--fmu-dir", type=Path)
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="bench_compiled_"))
    base = args.fmu_dir or work
    sets = {}
    for kind in ("pure", "compiled"):
        sets[kind] = lambda sc, kind=kind: fmu_paths(sc, base / kind, pure=kind == "pure")

    if not args.skip_agreement:
        print("scenario | max relative difference | bit-identical")
        print("---|---|---")
        for path in sorted((ROOT / "scenarios").glob("*.toml")):
            if "study" in tomllib.loads(path.read_text()):
                continue
            scenario = load_scenario(path)
            values = {}
            for kind in ("pure", "compiled"):
                values[kind], said = run(path, sets[kind](scenario), work / f"{path.stem}-{kind}.npy")
                assert said["core"] == kind, (path.name, kind, said["core"])
            a, b = values["pure"], values["compiled"]
            same = a.shape == b.shape and bool(np.array_equal(a, b))
            print(f"{path.stem} | {max_relative(a, b) if a.shape == b.shape else 'shapes differ'} | {same}")

    seed = load_scenario(SEED)
    files = {kind: sets[kind](seed) for kind in sets}
    print("\nFMU | pure (bytes) | compiled (bytes) | ratio")
    print("---|---|---|---")
    for name in sorted({p.name for p in files["pure"].values()}):
        pure, compiled = ((base / kind / name).stat().st_size for kind in ("pure", "compiled"))
        print(f"{name} | {pure} | {compiled} | {compiled / pure:.2f}")

    best = {}
    for _ in range(args.repeat):
        for kind in ("pure", "compiled"):
            _, said = run(SEED, files[kind], work / f"seed-{kind}.npy", args.stop)
            old = best.get(kind)
            if old is None or said["wall"] < old["wall"]:
                best[kind] = said
            else:  # per FMU and in the FMUs: the best of each too
                old["fmu_time"] = min(old["fmu_time"], said["fmu_time"])
                old["cpu"] = min(old["cpu"], said["cpu"])
                old["per_fmu"] = {k: min(v, said["per_fmu"][k]) for k, v in old["per_fmu"].items()}
    print(f"\nseed, {args.stop:g} s at 1 ms, best of {args.repeat} | pure (s) | compiled (s) | compiled / pure")
    print("---|---|---|---")
    rows = [("wall", "wall"), ("CPU time of the process", "cpu"), ("in the FMUs", "fmu_time")]
    for label, key in rows:
        p, c = best["pure"][key], best["compiled"][key]
        print(f"{label} | {p:.3f} | {c:.3f} | {c / p:.2f}")
    for name in best["pure"]["per_fmu"]:
        p, c = best["pure"]["per_fmu"][name], best["compiled"]["per_fmu"][name]
        print(f"FMU {name} | {p:.3f} | {c:.3f} | {c / p:.2f}")


if __name__ == "__main__":
    main()
