"""Cost of one HydraulicCylinder doStep, an old revision's FMU against this tree's, side by side in one process.

    python benchmarks/bench_cylinder.py [--old b0347a8] [--repeat 3] [--steps 4000] [--scenario-repeat 2]
                                        [--no-scenarios]

Both cylinder FMUs are driven alone through fmpy (hydrocosim.fmi2) on recorded inputs: G1 of the seed
scenario (paper path: every effect off) and the boom of the excavator dig cycle (general path: the effects
that scenario switches on). The inputs are the q, qd and u that a co-simulation of the scenario with this
tree's FMUs gives to that cylinder (its arm.q[k], arm.qd[k] and valve command). The old FMU is built from
the old revision itself, in a temporary git worktree, so the comparison holds whatever changed between the
two; both are black boxes behind the same FMI calls, each driven in a process of its own (pythonfmu FMUs of
one process share their Python modules by name). Old and new runs alternate and the best of --repeat is kept,
so both see the same machine load.

Prints a Markdown table: us per doStep (inside the FMU calls: set inputs, doStep, get p1 and p2), the ratio
(also of the process's CPU time, less sensitive to other jobs on the machine) and the largest pressure
difference between the two. Then, unless --no-scenarios, the wall time of the excavator and the crane with
each revision's FMUs (the master of this tree).
"""
import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from hydrocosim.build import build_all, build_fmu, fmu_paths
from hydrocosim.fmi2 import FmuArchive, FmuInstance
from hydrocosim.master import co_simulate
from hydrocosim.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ("seed_three_link.toml", "excavator_dig_cycle.toml", "forestry_crane_lift.toml")
CASES = [("paper path: seed G1", "seed_three_link.toml", "G1", 1, "program.u[1]"),
         ("general path: excavator boom", "excavator_dig_cycle.toml", "boom", 1, "ctrl.u[1]")]


def old_fmus(rev, tmp):
    """Every model's FMU built by the revision rev (its own sources and build), in a folder of their own."""
    tree, out = Path(tmp) / f"tree_{rev}", Path(tmp) / f"fmus_{rev}"
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tree), rev], check=True,
                   capture_output=True)
    try:
        wanted = sorted({(i.model, i.size) for f in SCENARIOS for i in load_scenario(ROOT / "scenarios" / f)
                         .instances.values()}, key=lambda ms: (ms[0], ms[1] or 0))
        build = f"from hydrocosim.build import build_fmu\nfor m, s in {wanted!r}:\n    build_fmu(m, s, {str(out)!r})\n"
        subprocess.run([sys.executable, "-c", build], check=True, cwd=tree,
                       env=dict(os.environ, PYTHONPATH=str(tree / "src")))
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)], capture_output=True)
    return out


def record_inputs(scenario_file, instance, joint, command, fmu_dir):
    """(q, qd, u) that a co-simulation of the scenario gives the instance, and the run's wall time."""
    sc = load_scenario(ROOT / "scenarios" / scenario_file)
    for var in (f"arm.q[{joint}]", f"arm.qd[{joint}]", command):
        if sc.record and tuple(var.split(".", 1)) not in sc.record:  # (an empty list records everything)
            sc.record.append(tuple(var.split(".", 1)))
    res = co_simulate(sc, fmu_dir=fmu_dir)
    return sc, (res[f"arm.q[{joint}]"], res[f"arm.qd[{joint}]"], res[command]), res.stats["wall_time"]


def drive(archive, inst, inputs, h, steps):
    """The cylinder alone: per step its inputs set, doStep, p1 and p2 read. (pressures, time in FMU calls)."""
    s = FmuInstance(archive, "cylinder")
    try:
        s.enter_initialization(0.0, None)
        reals = [(k, v) for k, v in inst.parameters.items() if inst.variables[k].type == "Real"]
        ints = [(k, v) for k, v in inst.parameters.items() if inst.variables[k].type == "Integer"]
        s.set_real(s.vr([k for k, _ in reals]), [float(v) for _, v in reals])
        if ints:
            s.set_integer(s.vr([k for k, _ in ints]), [int(v) for _, v in ints])
        q, qd, u = inputs
        vin, vout = s.vr(["q", "qd", "u"]), s.vr(["p1", "p2"])
        s.set_real(vin, [q[0], qd[0], u[0]])
        s.exit_initialization()
        out = np.empty((steps, 2))
        t0, cpu0 = s.fmu_time, time.process_time()
        for i in range(steps):
            # Gauss-Seidel as in the scenarios: the joint at the step start, the command already stepped
            s.set_real(vin, [q[i], qd[i], u[i + 1]])
            s.do_step(i * h, h)
            out[i] = s.get_real(vout)
        return out, s.fmu_time - t0, time.process_time() - cpu0
    finally:
        s.free()


def drive_elsewhere(fmu, inst, inputs, h, steps, tmp):
    """drive() in a process of its own: (pressures, time in FMU calls, CPU time)."""
    case = Path(tmp) / "case.npz"
    values = {k: v for k, v in inst.parameters.items()}
    np.savez(case, q=inputs[0], qd=inputs[1], u=inputs[2])
    job = json.dumps({"fmu": str(fmu), "case": str(case), "values": values, "h": h, "steps": steps})
    done = subprocess.run([sys.executable, __file__, "--drive", job], check=True, capture_output=True, text=True)
    result = json.loads(done.stdout.splitlines()[-1])
    return np.array(result["p"]), result["spent"], result["cpu"]


def drive_here(job):
    """The --drive mode: one FMU driven in this process, the result as a JSON line."""
    job = json.loads(job)
    data = np.load(job["case"])

    class Inst:  # what drive() reads of a scenario instance
        parameters = job["values"]
        variables = {k: type("V", (), {"type": "Integer" if isinstance(v, int) else "Real"}) for k, v in
                     job["values"].items()}

    archive = FmuArchive(job["fmu"])
    try:
        p, spent, cpu = drive(archive, Inst, (data["q"], data["qd"], data["u"]), job["h"], job["steps"])
    finally:
        archive.close()
    print(json.dumps({"p": p.tolist(), "spent": spent, "cpu": cpu}))


def time_case(fmus, inst, inputs, h, steps, repeat, tmp):
    """Best us per doStep of each FMU (alternating), the CPU-time ratio, the largest pressure difference."""
    best, cpu, out = {k: np.inf for k in fmus}, {k: np.inf for k in fmus}, {}
    for _ in range(repeat):
        for which, fmu in fmus.items():
            out[which], spent, used = drive_elsewhere(fmu, inst, inputs, h, steps, tmp)
            best[which], cpu[which] = min(best[which], spent), min(cpu[which], used)
    return (1e6 * best["old"] / steps, 1e6 * best["new"] / steps, cpu["old"] / cpu["new"],
            float(np.max(np.abs(out["old"] - out["new"]))))


def time_scenarios(old_dir, fmu_dir, repeat):
    print(f"\nWhole scenarios (co_simulate, as `hydrocosim run`), best of {repeat}\n")
    print("| scenario | simulated, s | wall old, s | wall new, s | old/new | old/new, CPU time |\n"
          "|---|---:|---:|---:|---:|---:|")
    for name in SCENARIOS[1:]:
        sc = load_scenario(ROOT / "scenarios" / name)
        new = fmu_paths(sc, fmu_dir)
        paths = {"old": {k: old_dir / v.name for k, v in new.items()}, "new": new}
        wall, cpu = {"old": np.inf, "new": np.inf}, {"old": np.inf, "new": np.inf}
        for _ in range(repeat):
            for which in ("old", "new"):  # each in a process of its own (FMU modules are shared by name)
                script = ("import json, sys, time\nfrom hydrocosim.master import co_simulate\n"
                          "from hydrocosim.scenario import load_scenario\n"
                          f"sc = load_scenario({str(ROOT / 'scenarios' / name)!r})\n"
                          "t0, c0 = time.perf_counter(), time.process_time()\n"
                          f"co_simulate(sc, {json.dumps({k: str(v) for k, v in paths[which].items()})})\n"
                          "print(json.dumps([time.perf_counter() - t0, time.process_time() - c0]))\n")
                done = subprocess.run([sys.executable, "-c", script], check=True, capture_output=True, text=True)
                spent, used = json.loads(done.stdout.splitlines()[-1])
                wall[which], cpu[which] = min(wall[which], spent), min(cpu[which], used)
        print(f"| {name} | {sc.settings.stop_time:g} | {wall['old']:.1f} | {wall['new']:.1f} | "
              f"{wall['old'] / wall['new']:.2f} | {cpu['old'] / cpu['new']:.2f} |")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--old", default="b0347a8", help="git revision of the old FMUs")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--steps", type=int, default=4000, help="doSteps per run (at most the recording's)")
    parser.add_argument("--fmu-dir", default=None, help="where to build this tree's FMUs (default: a temporary folder)")
    parser.add_argument("--no-scenarios", action="store_true", help="skip the excavator and crane wall times")
    parser.add_argument("--scenario-repeat", type=int, default=2, help="runs of each scenario with either FMU set")
    parser.add_argument("--drive", help=argparse.SUPPRESS)  # the process that drives one FMU
    args = parser.parse_args()
    if args.drive:
        return drive_here(args.drive)
    tmp = Path(tempfile.mkdtemp(prefix="bench_cylinder_"))
    fmu_dir = Path(args.fmu_dir) if args.fmu_dir else tmp / "fmus"
    try:
        build_all(out_dir=fmu_dir)
        old_dir = old_fmus(args.old, tmp)
        fmus = {"old": old_dir / "HydraulicCylinder.fmu", "new": build_fmu("HydraulicCylinder", None, fmu_dir)}
        print(f"HydraulicCylinder alone through fmpy, the FMU of {args.old} vs this tree's, best of {args.repeat}\n")
        print("| case | doSteps | old, us/step | new, us/step | old/new | old/new, CPU time | "
              "max abs(p_old - p_new), Pa |\n|---|---:|---:|---:|---:|---:|---:|")
        for label, scenario, inst_name, joint, command in CASES:
            sc, inputs, _ = record_inputs(scenario, inst_name, joint, command, fmu_dir)
            steps = min(args.steps, len(inputs[0]) - 1)
            old, new, cpu_ratio, dp = time_case(fmus, sc.instances[inst_name], inputs, sc.settings.step, steps,
                                                args.repeat, tmp)
            print(f"| {label} | {steps} | {old:.1f} | {new:.1f} | {old / new:.2f} | {cpu_ratio:.2f} | {dp:.3g} |")
        if not args.no_scenarios:
            time_scenarios(old_dir, fmu_dir, args.scenario_repeat)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
