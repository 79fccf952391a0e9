"""Benchmark: the Mechanism FMU's step and outputs before and after the fast dynamics, side by side.

    PYTHONPATH=src python benchmarks/bench_mechanism.py [--base b0347a8] [--steps 1000] [--repeat 5]
                                                        [--states 200] [--seed-runs 0]

The "before" is the base commit, read from git at run time (`git show`, `git archive`) into a temporary
folder: nothing old is kept in the tree. Everything timed is timed in this one process, old and new
interleaved, best of --repeat; the ratios are what to read (the machine is shared).

A. The core, on the same random states of the paper's arm (planar), a random spatial 3-link chain and a
   random spatial 10-link chain (payload, gravity): one forward dynamics q'' = M^-1 (Q - h), and one 1 ms
   step of the mechanism's ODE the way each FMU integrates it (before: Dormand-Prince 5(4) over
   forward_dynamics; after: RK4(3) over factor_and_bias, kept by exact state), from a state nothing is
   known of yet, followed by its outputs at the end state (q'', M^-1, tool pose, kinetic energy).
B. The FMUs: Mechanism3 of the base commit and of the tree, each driven alone through fmpy's FMU2Slave
   (hydrocosim.fmi2.Slave) on the seed's call pattern at the seed's initial state: per communication step
   set Q (torques held over the step), doStep, get q, qd twice (the Gauss-Seidel hand-over and the
   propagation), set Q, get every output (the recording); and a no-op pythonfmu FMU
   (benchmarks/noop_fmu.py) with the same calls: the floor of the calls themselves.
C. With --seed-runs N: the whole seed scenario through `hydrocosim run`, base and tree alternately in
   subprocesses, N times each: wall time, time in FMU calls, the largest difference of arm.q[k].
"""
import argparse
import functools
import importlib
import io
import math
import os
import random
import struct
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SEED = ROOT / "scenarios" / "seed_three_link.toml"
NOOP_SCRIPT = ROOT / "benchmarks" / "noop_fmu.py"
sys.path.insert(0, str(ROOT / "tests"))

from hydrocosim.build import build_fmu  # noqa: E402
from hydrocosim.fmi2 import FmuArchive, Slave  # noqa: E402
from hydrocosim.interfaces import mechanism_variables  # noqa: E402
from hydrocosim.physics import dynamics as dyn  # noqa: E402
from hydrocosim.physics import integrators  # noqa: E402
from hydrocosim.scenario import load_scenario  # noqa: E402


def git(*args, binary=False):
    out = subprocess.run(["git", "-C", str(ROOT), *args], check=True, capture_output=True).stdout
    return out if binary else out.decode()


def base_tree(base, where):
    """The base commit's src/ and fmu_src/ unpacked into `where` (git archive)."""
    data = git("archive", "--format=tar", base, "src", "fmu_src", binary=True)
    with tarfile.open(fileobj=io.BytesIO(data)) as tar:
        tar.extractall(where)
    return Path(where)


def base_core(base, where):
    """The base commit's physics package, importable as `mech_base_core.physics` (read by git show)."""
    pkg = Path(where) / "mech_base_core" / "physics"
    pkg.mkdir(parents=True)
    (pkg.parent / "__init__.py").write_text("")
    for name in git("ls-tree", "--name-only", f"{base}:src/hydrocosim/physics").split():
        if name.endswith(".py"):
            (pkg / name).write_text(git("show", f"{base}:src/hydrocosim/physics/{name}"))
    sys.path.insert(0, str(where))
    return (importlib.import_module("mech_base_core.physics.dynamics"),
            importlib.import_module("mech_base_core.physics.integrators"))


def best(funcs, repeat):
    """Smallest wall time of each func() over repeat rounds, the funcs taking turns within a round."""
    times = [math.inf] * len(funcs)
    for _ in range(repeat):
        for i, func in enumerate(funcs):
            t0 = time.perf_counter()
            func()
            times[i] = min(times[i], time.perf_counter() - t0)
    return times


# ---------------------------------------------------------------- A. the core

def seed_chain():
    from hydrocosim.reference.mechanism import chain_of
    sc = load_scenario(SEED)
    return chain_of(sc.instances["arm"])


def bench_chains():
    from mujoco_chain import SPATIAL, random_chain
    rng = np.random.default_rng(14)
    arm, g = seed_chain()
    out = [("paper's arm (planar, 3)", arm, g)]
    for n in (3, 10):
        c, _ = random_chain(rng, n, SPATIAL)
        out.append((f"random spatial, {n} links, payload", dyn.with_payload(c, 2.0, (0.3, 0.1, -0.2)),
                    (0.0, 0.0, -9.81)))
    return out


def as_base(old, chain):
    return old.Chain(chain.offsets, chain.masses, chain.coms, chain.inertias, chain.axes, chain.tip)


def old_step(old, old_int, chain, y, tau, g, h, tol):
    """The base FMU's step and its outputs: DP5(4) over forward_dynamics, then every output recomputed."""
    n = chain.n

    def rate(t, s):
        return s[n:] + old.forward_dynamics(chain, s[:n], s[n:], tau, g)

    y, _, _ = old_int.integrate_dopri(rate, 0.0, y, h, tol, tol, None)
    q, qd = y[:n], y[n:]
    qdd, minv = old.forward_dynamics_and_compliance(chain, q, qd, tau, g)
    old.tip_pose(chain, q)
    old.kinetic_energy(chain, q, qd)
    return y, qdd, minv


def new_step(chain, y, tau, g, h, tol, memo):
    """The FMU's step now: RK4(3) over factor_and_bias kept by exact state; the outputs from the memo."""
    n = chain.n
    pack = struct.Struct(f"{2 * n}d").pack

    def terms(s):
        key = pack(*s)
        hit = memo.get(key)
        if hit is None:
            hit = memo[key] = dyn.factor_and_bias(chain, s[:n], s[n:], g)
        return hit

    def rate(t, s):
        low, b = terms(s)
        return s[n:] + dyn.factored_accelerations(low, b, tau)

    y, _, _ = integrators.integrate_rk43(rate, 0.0, y, h, tol, tol, None)
    q, qd = y[:n], y[n:]
    low, b = terms(y)
    qdd, minv = dyn.factored_accelerations(low, b, tau), dyn.compliance_of(low)
    dyn.tip_pose(chain, q)
    dyn.factored_kinetic_energy(low, qd)
    return y, qdd, minv


def batch(forward, chain, g, states):
    return [forward(chain, q, qd, t, g) for q, qd, t in states]


def steps_of(step, g, ys, few, chain=None):
    """One 1 ms step from every state; new_step takes the chain first, the old one has it bound."""
    if chain is None:
        return [step(y, t, g, 1e-3, 1e-10) for y, (_, _, t) in zip(ys, few)]
    return [step(chain, y, t, g, 1e-3, 1e-10, {}) for y, (_, _, t) in zip(ys, few)]


def section_a(old, old_int, n_states, repeat):
    rows = []
    for name, chain, g in bench_chains():
        n, ochain = chain.n, as_base(old, chain)
        rng = random.Random(n)
        states = [([rng.uniform(-math.pi, math.pi) for _ in range(n)], [rng.uniform(-1.0, 1.0) for _ in range(n)],
                   [rng.uniform(-20.0, 20.0) for _ in range(n)]) for _ in range(n_states)]
        worst_fd = max(np.max(np.abs(np.subtract(dyn.forward_dynamics(chain, q, qd, t, g),
                                                 old.forward_dynamics(ochain, q, qd, t, g))))
                       / max(1e-300, np.max(np.abs(old.forward_dynamics(ochain, q, qd, t, g)))) for q, qd, t in states)
        t_old, t_new = (x / n_states for x in best(
            [functools.partial(batch, old.forward_dynamics, ochain, g, states),
             functools.partial(batch, dyn.forward_dynamics, chain, g, states)], repeat))
        rows.append((name, "forward dynamics (M, h, factor, solve)", t_old, t_new, f"{worst_fd:.1e} (q'', rel.)"))
        few = states[:max(1, n_states // 10)]
        ys = [q + qd for q, qd, _ in few]
        worst_y = max(np.max(np.abs(np.subtract(new_step(chain, y, t, g, 1e-3, 1e-10, {})[0],
                                                old_step(old, old_int, ochain, y, t, g, 1e-3, 1e-10)[0])))
                      for y, (_, _, t) in zip(ys, few))
        t_old, t_new = (x / len(few) for x in best(
            [functools.partial(steps_of, functools.partial(old_step, old, old_int, ochain), g, ys, few),
             functools.partial(steps_of, new_step, g, ys, few, chain=chain)], repeat))
        rows.append((name, "1 ms step (tolerance 1e-10) + outputs", t_old, t_new, f"{worst_y:.1e} (state after 1 ms)"))
    return rows


# ---------------------------------------------------------------- B. the FMUs

def instantiate(path, name):
    """A slave of the FMU at path, its Python modules imported from its own resources: the modules of another
    FMU already loaded (hydrocosim_fmu_*, pythonfmu's *_entry script) are taken out of sys.modules first;
    the instances made before keep theirs. Returns (archive, slave, the folder its model module came from)."""
    for module in [m for m in sys.modules if m.startswith("hydrocosim_fmu") or m.endswith("_entry")]:
        del sys.modules[module]
    archive = FmuArchive(path)
    slave = Slave(archive, name)
    module = sys.modules.get("hydrocosim_fmu_mechanism")
    return archive, slave, (Path(module.__file__).parent if module else None)


def seed_parameters():
    sc = load_scenario(SEED)
    arm = sc.instances["arm"]
    return {k: float(v) for k, v in arm.parameters.items()}


class Driver:
    """One FMU on the seed's calls per communication step, its state saved at t = 0 to start every run."""

    def __init__(self, label, path, parameters, outputs, torques, state_names):
        self.label = label
        self.archive, self.slave, self.resources = instantiate(path, label)
        s = self.slave
        s.enter_initialization(0.0, None)
        if parameters:
            s.set_real(s.vr(list(parameters)), list(parameters.values()))
        s.exit_initialization()
        self.q_vr, self.out_vr, self.tau_vr = s.vr(state_names), s.vr(outputs), s.vr(torques)
        s.get_real(self.out_vr)  # the master reads every output at t = 0
        self.start = s.get_state()
        self.times = None

    def run(self, steps, h, profile):
        s = self.slave
        s.set_state(self.start)
        t_set = t_step = t_get = t_rec = 0.0
        clock = time.perf_counter
        t = 0.0
        y = None
        for _ in range(steps):
            tau = profile(t)
            t0 = clock()
            s.set_real(self.tau_vr, tau)
            t1 = clock()
            s.do_step(t, h)
            t2 = clock()
            y = s.get_real(self.q_vr)
            s.get_real(self.q_vr)
            t3 = clock()
            s.set_real(self.tau_vr, tau)
            s.get_real(self.out_vr)
            t4 = clock()
            t_set += t1 - t0
            t_step += t2 - t1
            t_get += t3 - t2
            t_rec += t4 - t3
            t += h
        times = {"set Q": t_set / steps, "doStep": t_step / steps, "get q, qd (x2)": t_get / steps,
                 "set Q + get all outputs": t_rec / steps}
        times["per communication step"] = sum(times.values())
        if self.times is None or times["per communication step"] < self.times["per communication step"]:
            self.times = times
        return y

    def close(self):
        self.slave.free_state(self.start)
        self.slave.free()
        self.archive.close()


def seed_torques(t):
    """Torques of the seed's size (|G_k.Q| up to 12, 7.6, 4.3 N m), held over each step."""
    s = math.sin(math.pi * t)
    return [10.0 * s, -6.0 * s, -3.0 * s]


def section_b(base_src, tmp, steps, repeat):
    base_dir, new_dir, noop_dir = (Path(tmp) / d for d in ("fmu_base", "fmu_new", "fmu_noop"))
    env = dict(os.environ, PYTHONPATH=str(base_src / "src"))
    old_path = subprocess.run([sys.executable, "-c", "import sys; from hydrocosim.build import build_fmu; "
                               "print(build_fmu('Mechanism', 3, sys.argv[1]))", str(base_dir)],
                              cwd=base_src, env=env, check=True, capture_output=True, text=True).stdout.split()[-1]
    new_path = build_fmu("Mechanism", 3, new_dir)
    from pythonfmu.builder import FmuBuilder
    noop_path = FmuBuilder.build_FMU(NOOP_SCRIPT, dest=noop_dir)
    variables = mechanism_variables(3)
    outputs = [v.name for v in variables if v.causality == "output"]
    state = [f"q[{k}]" for k in (1, 2, 3)] + [f"qd[{k}]" for k in (1, 2, 3)]
    torques = [f"Q[{k}]" for k in (1, 2, 3)]
    par = seed_parameters()
    drivers = [Driver("before", old_path, par, outputs, torques, state),
               Driver("after", new_path, par, outputs, torques, state),
               Driver("no-op FMU", noop_path, None, [f"y[{i}]" for i in range(1, len(outputs) + 1)],
                      ["u[1]", "u[2]", "u[3]"], [f"y[{i}]" for i in range(1, 7)])]
    if drivers[0].resources == drivers[1].resources or None in (drivers[0].resources, drivers[1].resources):
        raise RuntimeError("the two Mechanism FMUs did not load their own modules")
    finals = {}
    for _ in range(repeat):
        for d in drivers:
            finals[d.label] = d.run(steps, 1e-3, seed_torques)
    dq = max(abs(a - b) for a, b in zip(finals["before"], finals["after"]))
    result = {d.label: d.times for d in drivers}
    for d in drivers:
        d.close()
    return result, dq


# ---------------------------------------------------------------- C. the whole seed

def section_c(base_src, tmp, runs):
    from hydrocosim.results import read_csv
    out = {}
    for label in ("before", "after"):
        out[label] = {"wall": math.inf, "fmu": math.inf}
    for _ in range(runs):
        for label, src, cwd in (("before", base_src / "src", base_src), ("after", ROOT / "src", ROOT)):
            res = Path(tmp) / f"seed_{label}"
            text = subprocess.run([sys.executable, "-m", "hydrocosim.cli", "run", str(SEED),
                                   "--out", str(res), "--fmu-dir", str(Path(tmp) / f"seed_fmus_{label}"),
                                   "--no-progress", "--no-plots"], cwd=cwd, env=dict(os.environ, PYTHONPATH=str(src)),
                                  check=True, capture_output=True, text=True).stdout
            line = next(x for x in text.splitlines() if "wall" in x)
            wall = float(line.split("wall ")[1].split(" s")[0])
            fmu = float(line.split("in FMUs ")[1].split(" s")[0])
            if wall < out[label]["wall"]:
                out[label] = {"wall": wall, "fmu": fmu}
            out[label]["results"] = read_csv(res / "results.csv")
    dq = max(float(np.max(np.abs(out["before"]["results"][f"arm.q[{k}]"] - out["after"]["results"][f"arm.q[{k}]"])))
             for k in (1, 2, 3))
    return out, dq


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", default="b0347a8", help="the commit to compare with (default b0347a8)")
    parser.add_argument("--steps", type=int, default=1000, help="communication steps per FMU run (B)")
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--states", type=int, default=200, help="random states per chain (A)")
    parser.add_argument("--seed-runs", type=int, default=0, help="whole seed runs of each (C); 0: skip")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench_mechanism_") as tmp:
        old, old_int = base_core(args.base, Path(tmp) / "core")
        base_src = base_tree(args.base, Path(tmp) / "base")
        rows = section_a(old, old_int, args.states, args.repeat)
        print(f"A. The core, before ({args.base}) and after, on the same random states (best of {args.repeat})\n")
        print("| chain | what | before, us | after, us | before / after | largest difference |")
        print("|---|---|---:|---:|---:|---|")
        for name, what, t_old, t_new, diff in rows:
            print(f"| {name} | {what} | {1e6 * t_old:.1f} | {1e6 * t_new:.1f} | {t_old / t_new:.1f} | {diff} |")
        times, dq = section_b(base_src, tmp, args.steps, args.repeat)
        floor = times["no-op FMU"]
        print(f"\nB. Mechanism3 alone through fmpy, the seed's calls per communication step, {args.steps} steps of "
              f"1 ms from the seed's initial state (best of {args.repeat})\n")
        print("| call | before, us | after, us | before / after | no-op FMU, us | after / no-op |")
        print("|---|---:|---:|---:|---:|---:|")
        for key in times["before"]:
            b, a, f = times["before"][key], times["after"][key], floor[key]
            print(f"| {key} | {1e6 * b:.1f} | {1e6 * a:.1f} | {b / a:.1f} | {1e6 * f:.1f} | {a / f:.1f} |")
        print(f"\nlargest difference of the state (q, qd) after {args.steps} steps, before vs after: {dq:.1e}")
        if args.seed_runs:
            seed, dq = section_c(base_src, tmp, args.seed_runs)
            print(f"\nC. The seed scenario (4 s at 1 ms, Gauss-Seidel), best of {args.seed_runs} runs each\n")
            print("| run | wall time, s | in FMU calls, s |")
            print("|---|---:|---:|")
            for label in ("before", "after"):
                print(f"| {label} | {seed[label]['wall']:.2f} | {seed[label]['fmu']:.2f} |")
            print(f"\nwall time before / after: {seed['before']['wall'] / seed['after']['wall']:.2f}; "
                  f"largest difference of arm.q[k]: {dq:.1e} rad")


if __name__ == "__main__":
    main()
