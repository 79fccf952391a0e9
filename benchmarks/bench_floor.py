"""Benchmark: the seed scenario against its floor of bare FMU calls, FMU instance by FMU instance.

    python benchmarks/bench_floor.py [--stop 4] [--repeat 3] [--examples] [--chain10] [--out DIR] [--fmu-dir DIR]

In one process, on one private FMU set: the seed scenario (scenarios/seed_three_link.toml) at its defaults
(4 s at 1 ms, Gauss-Seidel, extrapolation 2; --stop, --step, --algorithm, --extrapolation, --propagation
override them) through hydrocosim.master.co_simulate:
- counted, once: every FMU call of the steps wrapped (hydrocosim.fmi2.FmuInstance's methods), giving the call
  pattern (set_real/get_real/do_step calls and values per instance and step) and the time inside each kind;
- the floor's replay (best of --repeat): the counted calls replayed in order on no-op pythonfmu FMUs
  (benchmarks/noop_fmu.py, one instance per unit, fmpy's FMU2Slave as the master calls it), each call timed;
- timed, best of --repeat each, in turn with the floor itself, the master on a mirror of the scenario in
  which every unit is a no-op FMU: only the clock of the stepping phase (first step to the end), giving
  each instance's time inside its calls (FmuInstance.fmu_time) and the master's own time (wall - time
  inside FMU calls).

Prints a header line (machine, Python, settings), then per instance: microseconds per communication step
inside its calls against its no-op floor; the whole run's wall time against the floor's (the master on
no-op FMUs; the replayed no-op calls plus the master's own time) and the ratio; the table of the old
bench_masters section (c). --examples: the real-time factor (simulated s / wall s) of
scenarios/excavator_dig_cycle.toml and scenarios/forestry_crane_lift.toml (--stop shortens them too).
--chain10: the same floor for a generated 10-link chain. --out DIR also writes DIR/bench_floor.md.
"""
import argparse
import sys
import tempfile
import time
from pathlib import Path

from hosts import (
    Env,
    NoopUnits,
    Probe,
    call_pattern,
    command_line,
    log,
    machine,
    markdown,
    merged,
    mirror_toml,
    provenance,
    run_master,
    summarize,
)

from hydrocosim.scenario import load_scenario

EXAMPLES = ("excavator", "forestry")


def counted_run(env, system, overrides):
    """The run with every FMU call wrapped: (Probe with the calls, the run)."""
    counted = Probe(calls=True)
    with counted.installed():
        log(f"{system}: counted run (every FMU call wrapped)")
        run = run_master(env.load(system, **overrides))
    return counted, run


def noop_replay(env, sc, calls, overrides, repeat):
    """Best of repeat: the replayed calls on no-op FMUs (timed per instance, and untimed: the bare loop); the
    mirror scenario (every unit a no-op FMU) and whether the master makes the same calls on it:
    {'replay': {instance: s}, 'bare': s, 'mirror': path, 'same_calls': bool}."""
    h = sc.settings.step
    units = NoopUnits(env.noop, list(sc.instances))
    try:
        plan = units.plan(calls)
        bare = min(units.replay(plan, h)[0] for _ in range(repeat))
        timed = [units.replay(plan, h, timed=True)[1] for _ in range(repeat)]
    finally:
        units.close()
    replay = {n: min(t[n] for t in timed) for n in sc.instances}
    mirror = env.tmp / f"mirror_{sc.path.stem}.toml"
    mirror.write_text(mirror_toml(env.noop, sc))
    probe = Probe(calls=True)
    with probe.installed():  # counted once: does the master make the same calls on the mirror?
        run_master(load_scenario(mirror, **{**overrides, "stop_time": 12 * h}))
    steps = probe.runs[-1]["steps"]
    same = sorted(c[1:4] for c in probe.calls) == sorted(c[1:4] for c in calls if c[0] < steps)
    return {"replay": replay, "bare": bare, "mirror": mirror, "same_calls": same}


def fastest(probe):
    """The probe's run with the least wall time per step: (wall s, {instance: s inside its calls}, steps)."""
    return min((probe.stepping(i) for i in range(len(probe.runs))), key=lambda r: r[0] / max(r[2], 1))


def timed_runs(env, system, mirror, overrides, repeat):
    """The system and the master on its no-op mirror, run in turn (a drift of the machine's speed falls on
    both), each timed over its stepping phase: (the fastest real run, the last real run, the fastest mirror run)."""
    real, noop = Probe(), Probe()
    log(f"{system}: timed runs and the master on no-op FMUs in turn, best of {repeat} each")
    for _ in range(repeat):
        with real.installed():
            run = run_master(env.load(system, **overrides))
        with noop.installed():
            run_master(load_scenario(mirror, **overrides))
    return fastest(real), run, fastest(noop)


def measure(env, system, overrides, repeat):
    """Everything one system's tables need, per step (seconds)."""
    sc = env.load(system, **overrides)
    counted, _ = counted_run(env, system, overrides)
    steps_c = counted.runs[-1]["steps"]
    pattern, uniform = call_pattern(counted.calls, steps_c)
    log(f"{system}: no-op floor, best of {repeat}")
    floor = noop_replay(env, sc, counted.calls, overrides, repeat)
    (wall, inside, steps), run_t, (m_wall, m_inside, m_steps) = timed_runs(env, system, floor["mirror"],
                                                                             overrides, repeat)
    return {"system": system, "sc": sc, "steps": steps, "status": run_t["status"], "uniform": uniform,
            "same_calls": floor["same_calls"], "pattern": pattern,
            "inside": {n: t / steps for n, t in inside.items()},
            "floor": {n: t / steps_c for n, t in floor["replay"].items()},
            "mirror_inside": {n: t / m_steps for n, t in m_inside.items()},
            "wall": wall / steps, "mirror_wall": m_wall / m_steps, "bare": floor["bare"] / steps_c,
            "counted_wall": counted.stepping()[0] / steps_c}


def us(x):
    return f"{1e6 * x:.0f}"


def instance_table(m):
    lines = ["| FMU instance | FMU | calls per step (values) | inside its calls, us/step | of which do_step "
             "| no-op floor (replayed calls), us/step | ratio | no-op under the master, us/step |",
             "|---|---|---|---:|---:|---:|---:|---:|"]
    sc, pattern = m["sc"], m["pattern"]
    for name in sc.settings.order or list(sc.instances):
        inst, kinds = sc.instances[name], pattern.get(name, {})
        do_step = kinds.get("do_step", (0, 0, 0.0))[2] / m["steps"]
        lines.append(f"| {name} | {inst.identifier} | {summarize(kinds)} | {us(m['inside'][name])} | {us(do_step)} "
                     f"| {us(m['floor'][name])} | {m['inside'][name] / m['floor'][name]:.1f} "
                     f"| {us(m['mirror_inside'][name])} |")
    inside, floor = sum(m["inside"].values()), sum(m["floor"].values())
    do_step = merged(pattern).get("do_step", (0, 0, 0.0))[2] / m["steps"]
    lines.append(f"| all {len(sc.instances)} | | {summarize(merged(pattern))} | {us(inside)} | {us(do_step)} "
                 f"| {us(floor)} | {inside / floor:.1f} | {us(sum(m['mirror_inside'].values()))} |")
    lines += ["", "Inside its calls: the instance's own clock (FmuInstance.fmu_time) over the steps of the timed run, "
              "per communication step; do_step: its share, from the counted run. No-op floor: the same calls, with "
              "as many values, replayed in order on a no-op FMU instance (benchmarks/noop_fmu.py: pythonfmu's "
              "binary without the status layer, getters and setters on a dict, do_step returns) and timed the "
              "same way; no-op under the master: the master itself on the no-op mirror of the scenario"
              + ("" if m["same_calls"] else " (NOTE: its calls differed from the real run's)") + "."]
    return lines


def whole_table(m):
    inside = sum(m["inside"].values())
    own = m["wall"] - inside
    floor_a, floor_b = m["mirror_wall"], sum(m["floor"].values()) + own
    rows = [("the run: wall time of the steps", m["wall"]), ("of which inside FMU calls", inside),
            ("of which the master's own time (wall - inside FMU calls)", own),
            ("**floor**: the master on no-op FMUs (wall)", floor_a),
            ("floor: replayed no-op calls + the master's own time", floor_b),
            ("replayed no-op calls alone, untimed loop (bare FMU calls)", m["bare"]),
            ("(the counted run: every call wrapped, wall)", m["counted_wall"])]
    lines = ["| | us/step | / floor (master on no-op FMUs) |", "|---|---:|---:|"]
    lines += [f"| {label} | {us(x)} | {x / floor_a:.2f} |" for label, x in rows]
    name = m["sc"].path.name
    lines += ["", f"**{name} runs at {m['wall'] / floor_a:.2f} times its floor** (the master on no-op FMUs, "
              f"{us(floor_a)} us/step); {m['wall'] / floor_b:.2f} times the replayed no-op calls plus the master's "
              f"own time ({us(floor_b)} us/step). Its FMUs' own compute (inside calls - no-op floor) is "
              f"{us(inside - sum(m['floor'].values()))} us/step; the master's own time is {own / m['bare']:.2f} x the "
              f"bare no-op calls."]
    return lines


def summary_table(ms):
    """One row per system: the run against its floor (the target for the seed: 2.0x)."""
    lines = ["| system | the run, us/step | floor: the master on no-op FMUs, us/step | run / floor "
             "| FMUs' own compute, us/step |", "|---|---:|---:|---:|---:|"]
    for m in ms:
        compute = sum(m["inside"].values()) - sum(m["floor"].values())
        lines.append(f"| {m['sc'].path.name} | {us(m['wall'])} | {us(m['mirror_wall'])} "
                     f"| **{m['wall'] / m['mirror_wall']:.2f}** | {us(compute)} |")
    return lines + ["", "Target (issue 14): the seed within 2.0 times its floor."]


def old_table(ms):
    """The table of bench_masters section (c), one row per measured system."""
    lines = ["| system, run | steps | FMU calls per step (the master's, counted) | floor: bare calls, us/step "
             "| master's own overhead (wall - inside FMU calls), us/step | overhead / floor "
             "| (overhead + floor) / floor | master on no-op FMUs, us/step (/ floor) "
             "| inside FMU calls, us/step | FMUs' own compute (inside calls - floor), us/step | master wall, us/step "
             "| wall / (floor + compute) |",
             "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for m in ms:
        st, kinds = m["sc"].settings, merged(m["pattern"])
        fmu, floor = sum(m["inside"].values()), m["bare"]
        own, n_calls = m["wall"] - fmu, sum(round(c) for c, _, _ in kinds.values())
        label = f"{st.algorithm} ex{st.extrapolation} {st.propagation}, {st.stop_time:g} s at {st.step:g} s"
        lines.append(f"| {m['system']}, {label} | {m['steps']} | {n_calls}: {summarize(kinds)} | {us(floor)} "
                     f"| {us(own)} | {own / floor:.2f} | {(own + floor) / floor:.2f} "
                     f"| {us(m['mirror_wall'])} ({m['mirror_wall'] / floor:.2f}) | {us(fmu)} | {us(fmu - floor)} "
                     f"| {us(m['wall'])} | {m['wall'] / fmu:.2f} |")
    lines += ["", "Floor: the master's calls (counted) replayed in order in a plain loop on no-op FMU instances, "
              "untimed, best of the repeats; the other columns from the timed run's steps (the first step to the end)."]
    seed = next((m for m in ms if m["system"] == "seed"), None)
    if seed:
        own = seed["wall"] - sum(seed["inside"].values())
        x, y = (own + seed["bare"]) / seed["bare"], seed["mirror_wall"] / seed["bare"]
        lines += ["", f"- Target, the seed within 3x the bare FMU-call floor: the master's cost without the FMUs' "
                      f"compute is {x:.2f}x the floor (overhead {us(own)} us/step on a floor of {us(seed['bare'])} "
                      f"us/step); the master on no-op FMUs takes {y:.2f}x the floor: "
                      f"**{'met' if max(x, y) <= 3 else 'not met'}**."]
    return lines


def examples(env, stop):
    """The real-time factor of the example scenarios."""
    lines = ["| scenario | simulated, s | steps | wall time, s | real-time factor | with FMU loading, s | status |",
             "|---|---:|---:|---:|---:|---:|---|"]
    for name in EXAMPLES:
        sc = env.load(name, stop_time=stop)
        log(f"{name}: {sc.settings.stop_time:g} s")
        r = run_master(sc)
        simulated = float(r["results"].time[-1] - sc.settings.start_time) if r["results"] is not None else 0.0
        status = r["status"] if len(r["status"]) < 90 else r["status"][:87] + "..."
        lines.append(f"| {sc.path.name} | {simulated:g} | {r['steps']} | {r['wall']:.2f} "
                     f"| {simulated / r['wall']:.3f} | {r['total']:.2f} | {status} |")
    lines += ["", "Real-time factor: simulated seconds / wall seconds of the master's initialization and steps "
              "(above 1: faster than real time)."]
    return lines


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop", type=float, default=None, help="simulated time, s (default: the scenario's, 4)")
    parser.add_argument("--step", type=float, default=None)
    parser.add_argument("--algorithm", default=None)
    parser.add_argument("--extrapolation", type=int, default=None)
    parser.add_argument("--propagation", default=None)
    parser.add_argument("--repeat", type=int, default=3, help="repeats of the timed run and the no-op floor, "
                        "the best of each kept")
    parser.add_argument("--examples", action="store_true", help="also the examples' real-time factor")
    parser.add_argument("--chain10", action="store_true", help="also a generated 10-link chain")
    parser.add_argument("--out", default=None, help="also write the tables to OUT/bench_floor.md")
    parser.add_argument("--fmu-dir", default=None, help="where the FMUs are built (default: a private folder)")
    args = parser.parse_args()
    overrides = {k: v for k, v in dict(stop_time=args.stop, step=args.step, algorithm=args.algorithm,
                                       extrapolation=args.extrapolation, propagation=args.propagation).items()
                 if v is not None}
    systems = ["seed"] + (["chain10"] if args.chain10 else [])
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="bench_floor_") as tmp:
        env = Env(tmp, systems=systems + (list(EXAMPLES) if args.examples else []), fmu_dir=args.fmu_dir, noop=True)
        st = env.load("seed", **overrides).settings
        print(f"{command_line('bench_floor.py')}: {machine()}; seed_three_link.toml {st.stop_time:g} s at "
              f"{st.step:g} s, {st.algorithm}, extrapolation {st.extrapolation}, {st.propagation}; no-op floors "
              f"best of {args.repeat}\n", flush=True)
        ms = [measure(env, system, overrides, args.repeat) for system in systems]
        ex = examples(env, args.stop) if args.examples else []
    lines = ["# The seed against its floor of bare FMU calls", "", provenance("bench_floor.py", started), ""]
    lines += ["## Summary", ""] + summary_table(ms) + [""]
    for m in ms:
        lines += [f"## {m['system']}: per FMU instance ({m['steps']} steps, {m['status']})", ""]
        lines += instance_table(m) + ["", f"## {m['system']}: the whole run", ""] + whole_table(m) + [""]
    lines += ["## The master's own overhead against the floor of bare FMU calls (bench_masters (c))", ""]
    lines += old_table(ms)
    if ex:
        lines += ["", "## Examples: real-time factor", ""] + ex
    markdown(lines, Path(args.out) if args.out else None, "bench_floor.md")


if __name__ == "__main__":
    sys.exit(main())
