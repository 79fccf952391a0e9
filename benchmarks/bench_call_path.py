"""Benchmark: the master's FMI call path against libcosim on the same plan, real FMUs and no-op ones.

    python benchmarks/bench_call_path.py [--stop 4] [--repeat 3] [--systems seed excavator] [--fmu-dir DIR]

One run, one private FMU set. For each system, the plan its OSP export gets (hydrocosim.export.plan_export:
fixed-step Jacobi, inputs held, outputs after the step, interface models) is run, best of --repeat,
interleaved:
- by this master as it is (hydrocosim.fmi2.RealGroup: one fmi2GetReal / fmi2SetReal per unit and call group,
  its arrays built once);
- by this master through fmpy's FMU2Slave.getReal / setReal (lists converted to ctypes arrays at every call:
  the call path before RealGroup), for the ratio of the two;
- by this master with the units spread over two processes (simulation.processes = 2: the workers' units step
  while this process steps its own; the same results bit for bit), where the machine has two cores;
- by libcosim (libcosimpy) on the OSP export of the plan;
each on the system's FMUs and on its no-op mirror (every unit a no-op pythonfmu FMU with the same
connections: benchmarks/hosts.py mirror_toml), which gives the floor of the calls. The master records the
joint angles (the mirror: as many outputs), libcosim reads them after every step through a last-value
observer. Wall: the stepping phase (the master's initialization and steps; libcosim's steps).
"""
import argparse
import dataclasses
import math
import os
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from hosts import Env, Probe, as_files, joints, log, machine, mirror_toml, run_libcosim, run_master

from hydrocosim.export import export_osp, plan_export
from hydrocosim.fmi2 import FmuInstance
from hydrocosim.scenario import load_scenario

TWO = len(os.sched_getaffinity(0)) >= 2  # the units over two processes, where two cores are there


class ListGroup:
    """RealGroup's interface through FMU2Slave.getReal / setReal (a list in, a list out, at every call; the list
    read made an array, as RealGroup.get returns one)."""

    def __init__(self, instance, vrs):
        self.instance, self.vrs = instance, list(vrs)

    def get(self):
        return np.array(self.instance.get_real(self.vrs))

    def set(self, values):
        self.instance.set_real(self.vrs, list(values))


@contextmanager
def list_calls():
    original = FmuInstance.real_group
    FmuInstance.real_group = lambda self, vrs: ListGroup(self, vrs)
    try:
        yield
    finally:
        FmuInstance.real_group = original


def plans(env, system, stop):
    """{'fmus': plan, 'no-op': its mirror} of one system, each with the joint angles (or as many outputs) recorded,
    and libcosim's OSP export of each."""
    plan = plan_export(env.load(system, stop_time=stop), "osp").scenario
    names = joints(plan)
    plan = dataclasses.replace(plan, record=[tuple(n.split(".", 1)) for n in names])
    mirror_file = env.tmp / f"{system}_noop.toml"
    mirror_file.write_text(mirror_toml(env.noop, plan))
    mirror = load_scenario(mirror_file, stop_time=stop, step=plan.settings.step, algorithm="jacobi",
                           extrapolation=0, propagation="after-step")
    out = {}
    for kind, sc in (("fmus", plan), ("no-op", mirror)):
        osp = export_osp(as_files(sc), env.tmp / f"osp_{system}_{kind}")
        out[kind] = (sc, osp, [f"{i}.{v}" for i, v in sc.record])
    return out


def best_of(repeat, runs):
    """{key: best wall} of runs {key: callable returning a result dict}, interleaved over repeat rounds; with
    'split': {key: that run's split} of the runs that carry one (us per step inside each instance's calls)."""
    best, split = {}, {}
    for r in range(repeat):
        for key, run in runs.items():
            log(f"{key}, repeat {r + 1}")
            res = run()
            if res["status"] != "ok":
                raise RuntimeError(f"{key}: {res['status']}")
            if res["wall"] < best.get(key, float("inf")):
                best[key] = res["wall"]
                if "split" in res:
                    split[key] = res["split"]
    best["split"] = split
    return best


def probed(sc):
    """run_master with each instance's time inside its calls over the steps, us per step, as 'split'."""
    with Probe().installed() as probe:
        res = run_master(sc)
    wall, inside, steps = probe.stepping()
    res["split"] = {**{n: 1e6 * s / steps for n, s in inside.items()},
                    "the master itself": 1e6 * (wall - sum(inside.values())) / steps}
    return res


def measure(env, system, stop, repeat):
    rows = {}
    for kind, (sc, osp, names) in plans(env, system, stop).items():
        steps = int(round((sc.settings.stop_time - sc.settings.start_time) / sc.settings.step))

        def listed(sc=sc):
            with list_calls():
                return run_master(sc)
        runs = {"master": lambda sc=sc: probed(sc), "master, fmpy lists": listed,
                "libcosim": lambda osp=osp, names=names, steps=steps, h=sc.settings.step: run_libcosim(
                    osp, names, steps, h)}
        if TWO:
            spread = dataclasses.replace(sc, settings=dataclasses.replace(sc.settings, processes=2))
            runs["master, 2 processes"] = lambda sc=spread: run_master(sc)
        rows[kind] = best_of(repeat, runs)
    return rows


def table(results, stop, repeat):
    lines = [f"{machine()}; {stop:g} s at each system's step, best of {repeat}, interleaved", "",
             "| system | FMUs | master, s | master, fmpy lists, s | master, 2 processes, s | libcosim, s "
             "| master / libcosim | 2 processes / libcosim | lists / master |", "|---|---|---|---|---|---|---|---|---|"]
    for system, rows in results.items():
        for kind, b in rows.items():
            m, old, lc = b["master"], b["master, fmpy lists"], b["libcosim"]
            two = b.get("master, 2 processes", math.nan)
            lines.append(f"| {system} | {kind} | {m:.3f} | {old:.3f} | {two:.3f} | {lc:.3f} | {m / lc:.2f} "
                         f"| {two / lc:.2f} | {old / m:.2f} |")
        floor = rows["no-op"]["master"]
        lines.append(f"| {system} | real / no-op floor, master | {rows['fmus']['master'] / floor:.2f} "
                     "| | | | | | |")
    lines += ["", "This master's best run of each, us per step inside each instance's calls (its own clock), and the "
              "master's own time:", "", "| system | instance | real FMUs | no-op mirror |", "|---|---|---|---|"]
    for system, rows in results.items():
        real, noop = rows["fmus"]["split"]["master"], rows["no-op"]["split"]["master"]
        for name, us in real.items():
            lines.append(f"| {system} | {name} | {us:.0f} | {noop.get(name, float('nan')):.0f} |")
    return lines


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop", type=float, default=4.0, help="simulated time of every run, s")
    parser.add_argument("--repeat", type=int, default=3, help="repeats, the best kept")
    parser.add_argument("--systems", nargs="+", default=["seed", "excavator"], help="benchmarks/hosts.py SYSTEMS")
    parser.add_argument("--fmu-dir", default=None, help="where the FMUs are built (default: a private folder)")
    args = parser.parse_args()
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="bench_call_path_") as tmp:
        env = Env(tmp, systems=args.systems, fmu_dir=args.fmu_dir, noop=True)
        results = {system: measure(env, system, args.stop, args.repeat) for system in args.systems}
    print("\n".join(table(results, args.stop, args.repeat)))
    print(f"\n({time.perf_counter() - started:.0f} s in all; python {sys.version.split()[0]}; "
          f"{Path(__file__).name})")


if __name__ == "__main__":
    sys.exit(main())
