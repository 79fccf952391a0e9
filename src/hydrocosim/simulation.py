"""The co-simulation master: fixed communication step, Jacobi or Gauss-Seidel, input extrapolation.

At every communication point the outputs are propagated through the connections in the order of
the direct-feedthrough graph, so the recorded values are consistent (propagation "feedthrough"), or,
as libcosim and fmpy's SSP runner do, read right after the steps with the inputs still as held over
them (propagation "after-step"). Over a step each input is held
at the mean, over that step, of the polynomial (order 0, 1 or 2) through the latest values of its
source: past communication points (Jacobi, and Gauss-Seidel sources not yet stepped), or the new
value at the end of the step (Gauss-Seidel sources already stepped).
"""
import time
from functools import lru_cache

import numpy as np

from .build import DEFAULT_FMU_DIR, build_fmu
from .errors import InputError, SimulationError
from .fmi2 import FmuArchive, Slave
from .results import Results


@lru_cache(maxsize=64)
def hold_weights(nodes):
    """Weights w_i so that sum w_i y(x_i) is the mean over [0, 1] of the polynomial through nodes x_i."""
    weights = []
    for i, xi in enumerate(nodes):
        poly = np.poly1d([1.0])
        for j, xj in enumerate(nodes):
            if j != i:
                poly *= np.poly1d([1.0, -xj]) / (xi - xj)
        integral = np.polyint(poly)
        weights.append(float(integral(1.0) - integral(0.0)))
    return tuple(weights)


def propagation_levels(scenario):
    """Connections grouped by depth in the direct-feedthrough graph; an algebraic loop is an InputError."""
    into = {}
    for i, c in enumerate(scenario.connections):
        into[c.dst] = i
    depth, visiting = {}, set()

    def level(node, path):
        # node is an output (inst, var): its depth is 1 + the deepest connected input it depends on
        if node in depth:
            return depth[node]
        if node in visiting:
            loop = " -> ".join(f"{a}.{b}" for a, b in path + [node])
            raise InputError(f"{scenario.path}: connections: algebraic loop through direct feedthrough: {loop}")
        visiting.add(node)
        inst, var = node
        d = 0
        for dep in scenario.instances[inst].variables[var].depends:
            c = into.get((inst, dep))
            if c is not None:
                d = max(d, 1 + level(scenario.connections[c].src, path + [node, (inst, dep)]))
        visiting.discard(node)
        depth[node] = d
        return d

    levels = {}
    for i, c in enumerate(scenario.connections):
        levels.setdefault(level(c.src, []), []).append(i)
    return [levels[k] for k in sorted(levels)]


class Master:
    """Loads the scenario's FMUs, initializes them and steps them to the stop time."""

    def __init__(self, scenario, fmu_dir=DEFAULT_FMU_DIR, logging_on=True):
        self.scenario = scenario
        self.archives, self.slaves = {}, {}
        self.levels = propagation_levels(scenario)
        try:
            for inst in scenario.instances.values():
                path = inst.fmu_path or build_fmu(inst.model, inst.size, fmu_dir)
                if path not in self.archives:
                    self.archives[path] = FmuArchive(path)
                self.slaves[inst.name] = Slave(self.archives[path], inst.name, logging_on)
        except BaseException:
            self.close()
            raise
        self._plan()

    def _plan(self):
        """Value references grouped per instance for every batched call of a step."""
        sc, slaves = self.scenario, self.slaves
        conns = sc.connections
        self.src_vr = [slaves[c.src[0]].vr([c.src[1]])[0] for c in conns]
        self.dst_vr = [slaves[c.dst[0]].vr([c.dst[1]])[0] for c in conns]

        def by_instance(indices, end):
            groups = {}
            for i in indices:
                groups.setdefault(getattr(conns[i], end)[0], []).append(i)
            return [(name, idx, [self.src_vr[i] if end == "src" else self.dst_vr[i] for i in idx])
                    for name, idx in groups.items()]

        self.level_plan = [(by_instance(lv, "src"), by_instance(lv, "dst")) for lv in self.levels]
        self.inputs_of = {name: by_instance([i for i, c in enumerate(conns) if c.dst[0] == name], "dst")
                          for name in sc.instances}
        self.outputs_of = {name: by_instance([i for i, c in enumerate(conns) if c.src[0] == name], "src")
                           for name in sc.instances}
        rec = {}
        for j, (inst, var) in enumerate(sc.record):
            rec.setdefault(inst, ([], []))
            rec[inst][0].append(j)
            rec[inst][1].append(slaves[inst].vr([var])[0])
        self.record_plan = list(rec.items())

    def _set_parameters(self):
        for inst in self.scenario.instances.values():
            slave = self.slaves[inst.name]
            for values in (inst.parameters, inst.inputs):
                reals = [(k, v) for k, v in values.items() if inst.variables[k].type == "Real"]
                ints = [(k, v) for k, v in values.items() if inst.variables[k].type == "Integer"]
                if reals:
                    slave.set_real(slave.vr([k for k, _ in reals]), [float(v) for _, v in reals])
                if ints:
                    slave.set_integer(slave.vr([k for k, _ in ints]), [int(v) for _, v in ints])

    def propagate(self, values):
        """Get every connected output and set its inputs, level by level; values[i] is connection i's."""
        for gets, sets in self.level_plan:
            for name, idx, vrs in gets:
                out = self.slaves[name].get_real(vrs)
                for i, x in zip(idx, out):
                    values[i] = x
            for name, idx, vrs in sets:
                self.slaves[name].set_real(vrs, [values[i] for i in idx])

    def transfer(self, values):
        """Get every connected output first, then set every input: no feedthrough resolution."""
        for gets, _ in self.level_plan:
            for name, idx, vrs in gets:
                values[idx] = self.slaves[name].get_real(vrs)
        for _, sets in self.level_plan:
            for name, idx, vrs in sets:
                self.slaves[name].set_real(vrs, [values[i] for i in idx])

    def record(self, row):
        for inst, (cols, vrs) in self.record_plan:
            row[cols] = self.slaves[inst].get_real(vrs)

    def run(self, progress=None):
        """Simulate to the stop time; returns Results (complete=False if an FMU refused a step)."""
        st = self.scenario.settings
        t0, t_end, h = st.start_time, st.stop_time, st.step
        n_steps = max(1, int(np.ceil((t_end - t0) / h - 1e-9)))
        times = np.minimum(t0 + h * np.arange(n_steps + 1), t_end)
        times[-1] = t_end
        order = st.order if st.algorithm == "gauss-seidel" else list(self.scenario.instances)
        gauss_seidel = st.algorithm == "gauss-seidel"
        rank = {name: i for i, name in enumerate(order)}
        conns = self.scenario.connections
        n_conn = len(conns)
        data = np.full((n_steps + 1, len(self.scenario.record)), np.nan)
        wall0 = time.perf_counter()

        for slave in self.slaves.values():
            slave.enter_initialization(t0, t_end)
        self._set_parameters()
        for slave in self.slaves.values():
            slave.exit_initialization()
        values = np.zeros(n_conn)
        self.propagate(values)
        self.record(data[0])
        history = [values.copy()]  # newest first: source values at t_n, t_n-1, ...
        hist_times = [t0]
        fresh = np.zeros(n_conn)
        done, error = 0, None
        try:
            for n in range(n_steps):
                t, h_n = times[n], times[n + 1] - times[n]
                k = min(st.extrapolation, len(history) - 1)
                past = tuple((ht - t) / h_n for ht in hist_times[:k + 1])
                w_past = hold_weights(past)
                w_fresh = hold_weights((1.0,) + past[:k])
                stepped = set()
                for name in order:
                    for _, idx, vrs in self.inputs_of[name]:
                        held = []
                        for i in idx:
                            if gauss_seidel and conns[i].src[0] in stepped:
                                held.append(w_fresh[0] * fresh[i] + sum(w * history[j][i] for j, w in
                                                                        enumerate(w_fresh[1:])))
                            else:
                                held.append(sum(w * history[j][i] for j, w in enumerate(w_past)))
                        self.slaves[name].set_real(vrs, held)
                    self.slaves[name].do_step(t, h_n)
                    stepped.add(name)
                    if gauss_seidel and rank[name] < len(order) - 1:
                        for _, idx, vrs in self.outputs_of[name]:
                            fresh[idx] = self.slaves[name].get_real(vrs)
                values = np.zeros(n_conn)
                if st.propagation == "feedthrough":
                    self.propagate(values)
                    self.record(data[n + 1])
                else:  # what the peers record: the outputs as read right after the step
                    self.record(data[n + 1])
                    self.transfer(values)
                history.insert(0, values)
                hist_times.insert(0, times[n + 1])
                del history[3:], hist_times[3:]
                done = n + 1
                if progress is not None:
                    progress(done, n_steps)
        except Exception as exc:  # an FMU refused a call: keep what was computed
            failing = next((s for s in self.slaves.values() if s.messages and s.last_error() and
                            any(st_ != "OK" for st_, _ in s.messages)), None)
            detail = failing.last_error() if failing else str(exc)
            error = f"step at t = {times[done]:.9g} s failed: {detail}"
        wall = time.perf_counter() - wall0
        fmu_time = sum(s.fmu_time for s in self.slaves.values())
        stats = {"steps": done, "step": h, "algorithm": st.algorithm, "extrapolation": st.extrapolation,
                 "propagation": st.propagation,
                 "wall_time": wall, "fmu_time": fmu_time, "master_time": wall - fmu_time,
                 "error": error}
        return Results(times[:done + 1], [f"{i}.{v}" for i, v in self.scenario.record], data[:done + 1],
                       stats, complete=error is None)

    def close(self):
        for slave in self.slaves.values():
            slave.free()
        for archive in self.archives.values():
            archive.close()


def co_simulate(scenario, fmu_dir=DEFAULT_FMU_DIR, progress=None):
    """Run the scenario as a co-simulation; raise SimulationError with partial Results attached on failure."""
    master = Master(scenario, fmu_dir)
    try:
        results = master.run(progress)
    finally:
        master.close()
    if not results.complete:
        raise SimulationError(results.stats["error"], results)
    return results
