"""Cost of one HydraulicCylinder doStep, the old chamber core against the new one, side by side in one process.

    python benchmarks/bench_cylinder.py [--old b0347a8] [--repeat 3] [--steps 4000] [--scenario-repeat 2]
                                        [--no-scenarios]

The cylinder FMU is built from this tree and driven alone through fmpy (hydrocosim.fmi2) on recorded inputs:
G1 of the seed scenario (paper path: every effect off) and the boom of the excavator dig cycle (general
path: the effects that scenario switches on). The inputs are the q, qd and u that a co-simulation of the
scenario with this tree's FMUs gives to that cylinder (its arm.q[k], arm.qd[k] and valve command).

The old core is read from git at run time (`git show <old>:...`: the physics package and
fmu_src/hydraulic_cylinder.py) into a temporary package; the FMU runs in this process, so its model class
takes the old methods for the old runs and gets its own back afterwards. Old and new runs alternate and
the best of --repeat is kept, so both see the same machine load.

Prints a Markdown table: us per doStep (inside the FMU calls: set inputs, doStep, get p1 and p2), the ratio
(also of the process's CPU time, less sensitive to other jobs on the machine),
chamber substeps per doStep (paper path: per chamber; general path: Rosenbrock steps for both chambers),
right-hand sides per doStep (general path), and the largest pressure difference between the two cores.
Then, unless --no-scenarios, the wall time of the excavator and the crane scenario with either core.
"""
import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from hydrocosim.build import build_fmu
from hydrocosim.fmi2 import FmuArchive, Slave
from hydrocosim.scenario import load_scenario
from hydrocosim.simulation import co_simulate

MODULE = "hydrocosim_fmu_hydraulic_cylinder"  # the cylinder's model module inside the FMU (hydrocosim.build)
CORE = "hydrocosim_fmu_core"
CASES = [("paper path: seed G1", "seed_three_link.toml", "G1", 1, "program.u[1]"),
         ("general path: excavator boom", "excavator_dig_cycle.toml", "boom", 1, "ctrl.u[1]")]


def git_show(rev, path):
    return subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:{path}"], check=True, capture_output=True,
                          text=True).stdout


def load_old_core(rev, tmp):
    """The model module of `rev`'s cylinder FMU, importing `rev`'s physics under a package name of its own."""
    name = f"cyl_old_core_{rev}"
    pkg = Path(tmp) / name
    (pkg / "physics").mkdir(parents=True)
    listing = subprocess.run(["git", "-C", str(ROOT), "ls-tree", "--name-only", rev, "src/hydrocosim/physics/"],
                             check=True, capture_output=True, text=True).stdout.split()
    modules = []
    for path in listing:
        if path.endswith(".py"):
            (pkg / "physics" / Path(path).name).write_text(git_show(rev, path))
            modules += [Path(path).stem] if Path(path).stem != "__init__" else []
    (pkg / "interfaces.py").write_text(git_show(rev, "src/hydrocosim/interfaces.py"))
    (pkg / "__init__.py").write_text(f"from . import interfaces\nfrom .physics import {', '.join(modules)}\n")
    (Path(tmp) / f"{name}_cylinder.py").write_text(
        git_show(rev, "fmu_src/hydraulic_cylinder.py").replace(CORE, name))
    sys.path.insert(0, str(tmp))
    try:
        __import__(f"{name}_cylinder")
    finally:
        sys.path.remove(str(tmp))
    return sys.modules[f"{name}_cylinder"], sys.modules[f"{name}.physics.hydraulics"], \
        sys.modules[f"{name}.physics.stiff"], sys.modules[f"{name}.physics.chambers"]


class Core:
    """Switches the live model class between its own methods and those of the old module."""

    def __init__(self, old_module):
        self.live = sys.modules[MODULE].HydraulicCylinder
        self.own = dict(vars(self.live))
        self.old = {k: v for k, v in vars(old_module.HydraulicCylinder).items()
                    if callable(v) and not k.startswith("__")}  # (__init__ calls super() of its own class)

    def use(self, which):
        for k in self.old:
            if which == "old":
                setattr(self.live, k, self.old[k])
            elif k in self.own:
                setattr(self.live, k, self.own[k])
            elif k in vars(self.live):
                delattr(self.live, k)


class Counter:
    """Wraps module.name to count its calls and keep what result(value) gives for each."""

    def __init__(self, module, name, result=lambda value: 1):
        self.module, self.name, self.func, self.values = module, name, getattr(module, name), []
        self.result = result

    @property
    def calls(self):
        return len(self.values)

    @property
    def total(self):
        return sum(self.values)

    def __enter__(self):
        def wrapped(*args, **kwargs):
            value = self.func(*args, **kwargs)
            self.values.append(self.result(value))
            return value
        setattr(self.module, self.name, wrapped)
        return self

    def __exit__(self, *exc):
        setattr(self.module, self.name, self.func)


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
    s = Slave(archive, "cylinder")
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


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--old", default="b0347a8", help="git revision of the old core")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--steps", type=int, default=4000, help="doSteps per run (at most the recording's)")
    parser.add_argument("--fmu-dir", default=None, help="where to build the FMUs (default: a temporary folder)")
    parser.add_argument("--no-scenarios", action="store_true", help="skip the excavator and crane wall times")
    parser.add_argument("--scenario-repeat", type=int, default=2, help="runs of each scenario with either core")
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench_cylinder_"))
    fmu_dir = Path(args.fmu_dir) if args.fmu_dir else tmp / "fmus"
    try:
        archive = FmuArchive(build_fmu("HydraulicCylinder", None, fmu_dir))
        recorded = [record_inputs(f, inst, j, cmd, fmu_dir) for _, f, inst, j, cmd in CASES]
        old_module, old_hyd, old_stiff, old_chambers = load_old_core(args.old, tmp)
        core = Core(old_module)
        new_hyd, new_stiff, new_chambers = (sys.modules[f"{CORE}.physics.{m}"] for m in ("hydraulics", "stiff",
                                                                                            "chambers"))
        rows = []
        for (label, _, inst_name, _, _), (sc, inputs, _) in zip(CASES, recorded):
            inst, h = sc.instances[inst_name], sc.settings.step
            steps = min(args.steps, len(inputs[0]) - 1)
            best, cpu, out = {"old": np.inf, "new": np.inf}, {"old": np.inf, "new": np.inf}, {}
            for _ in range(args.repeat):
                for which in ("old", "new"):
                    core.use(which)
                    out[which], spent, used = drive(archive, inst, inputs, h, steps)
                    best[which], cpu[which] = min(best[which], spent), min(cpu[which], used)
            core.use("old")  # counting runs: substeps and right-hand sides
            with Counter(old_hyd, "integrate_chamber", lambda r: r[2]) as sub_old, \
                    Counter(old_stiff, "rosenbrock23_step") as ros_old, Counter(old_chambers, "chamber_rates") as f_old:
                drive(archive, inst, inputs, h, steps)
            core.use("new")
            with Counter(new_hyd, "_branch_advance", lambda r: r[1]) as newton, \
                    Counter(new_stiff, "integrate_stiff_fsal", lambda r: r[2]) as ros_new, \
                    Counter(new_chambers, "chamber_rates") as f_new:
                drive(archive, inst, inputs, h, steps)
            dp = np.max(np.abs(out["old"] - out["new"]))
            if sub_old.calls:  # paper path: substeps of one chamber per doStep, over the steps with the valve open
                open_ = inputs[2][1:steps + 1] != 0.0
                per_step = np.array(sub_old.values).reshape(steps, 2)[open_]
                subs = (f"{per_step.mean():.1f} (max {per_step.max()})",
                        f"1 ({newton.total / max(newton.calls, 1):.1f} Newton iterations)", "-")
            else:
                subs = (f"{ros_old.calls / steps:.2f}", f"{ros_new.total / steps:.2f}",
                        f"{f_old.calls / steps:.1f} -> {f_new.calls / steps:.1f}")
            rows.append((label, 1e6 * best["old"] / steps, 1e6 * best["new"] / steps, subs, dp, steps,
                         cpu["old"] / cpu["new"]))
        print(f"HydraulicCylinder alone through fmpy, old core {args.old} vs this tree, best of {args.repeat}\n")
        print("| case | doSteps | old, us/step | new, us/step | old/new | old/new, CPU time | substeps/step old "
              "| substeps/step new | RHS/step old -> new | max abs(p_old - p_new), Pa |")
        print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
        for label, old, new, subs, dp, steps, cpu_ratio in rows:
            print(f"| {label} | {steps} | {old:.1f} | {new:.1f} | {old / new:.2f} | {cpu_ratio:.2f} | {subs[0]} "
                  f"| {subs[1]} | {subs[2]} | {dp:.3g} |")
        if not args.no_scenarios:
            print(f"\nWhole scenarios (co_simulate, as `hydrocosim run`), best of {args.scenario_repeat}\n")
            print("| scenario | simulated, s | wall old, s | wall new, s | old/new | old/new, CPU time |\n"
                  "|---|---:|---:|---:|---:|---:|")
            for name in ("excavator_dig_cycle.toml", "forestry_crane_lift.toml"):
                sc = load_scenario(ROOT / "scenarios" / name)
                wall, cpu = {"old": np.inf, "new": np.inf}, {"old": np.inf, "new": np.inf}
                for _ in range(args.scenario_repeat):
                    for which in ("old", "new"):
                        core.use(which)
                        t0, cpu0 = time.perf_counter(), time.process_time()
                        co_simulate(sc, fmu_dir=fmu_dir)
                        wall[which] = min(wall[which], time.perf_counter() - t0)
                        cpu[which] = min(cpu[which], time.process_time() - cpu0)
                core.use("new")
                print(f"| {name} | {sc.settings.stop_time:g} | {wall['old']:.1f} | {wall['new']:.1f} | "
                      f"{wall['old'] / wall['new']:.2f} | {cpu['old'] / cpu['new']:.2f} |")
        core.use("new")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
