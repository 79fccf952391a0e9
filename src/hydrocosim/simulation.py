"""The co-simulation master: fixed communication step, Jacobi or Gauss-Seidel, input extrapolation.

At every communication point the outputs are propagated through the connections in the order of
the direct-feedthrough graph, so the recorded values are consistent (propagation "feedthrough"), or,
as libcosim and fmpy's SSP runner do, read right after the steps with the inputs still as held over
them (propagation "after-step"). Over a step each input is held
at the mean, over that step, of the polynomial (order 0, 1 or 2) through the latest values of its
source: past communication points (Jacobi, and Gauss-Seidel sources not yet stepped), or the new
value at the end of the step (Gauss-Seidel sources already stepped).
"""
import signal
import threading
import time
from functools import lru_cache

import numpy as np

from .build import DEFAULT_FMU_DIR, build_fmu
from fmpy.fmi1 import FMICallException

from .coupling import SOLVERS, PIController
from .errors import InputError, SimulationError
from .fmi2 import FmuArchive, Slave
from .results import Results


@lru_cache(maxsize=256)
def point_weights(nodes, x):
    """Weights w_i so that sum w_i y(x_i) is the polynomial through nodes x_i evaluated at x."""
    weights = []
    for i, xi in enumerate(nodes):
        w = 1.0
        for j, xj in enumerate(nodes):
            if j != i:
                w *= (x - xj) / (xi - xj)
        weights.append(w)
    return tuple(weights)


@lru_cache(maxsize=256)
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


class History:
    """Connection values at the latest communication points, newest first, and the hold rule."""

    def __init__(self, values, t, order, rtol):
        self.values, self.times, self.order = [values.copy()], [t], order
        self.peak = np.abs(values)
        self.rtol = rtol

    @property
    def latest(self):
        return self.values[0]

    def push(self, values, t):
        self.values.insert(0, values.copy())
        self.times.insert(0, t)
        del self.values[3:], self.times[3:]
        self.peak = np.maximum(self.peak, np.abs(values))

    def nodes(self, t, h):
        k = min(self.order, len(self.values) - 1)
        return tuple((ht - t) / h for ht in self.times[:k + 1])

    def weights(self, t, h, fresh):
        """Hold weights over [t, t + h]: on past points, or on the end value (first) and past points."""
        past = self.nodes(t, h)
        return hold_weights((1.0,) + past[:len(past) - 1]) if fresh else hold_weights(past)

    def combine(self, weights, i=None):
        """sum_j weights[j] * values[j] (of connection i, or of all)."""
        if i is None:
            return sum((w * v for w, v in zip(weights, self.values)), np.zeros_like(self.values[0]))
        return sum(w * v[i] for w, v in zip(weights, self.values))

    def scale(self, values):
        """Per-connection scale for relative tests: |value| or the largest seen, never zero."""
        return np.maximum(np.maximum(np.abs(values), self.peak), 1e-12)

    def error(self, t, h, values, rtol):
        """Scaled difference between the extrapolation of the history to t + h and the computed values."""
        predicted = self.combine(point_weights(self.nodes(t, h), 1.0))
        return float(np.sqrt(np.mean(((values - predicted) / (rtol * self.scale(values))) ** 2)))


def power_bonds(scenario):
    """(effort connection, flow connection) for each cylinder on a joint: Gk.Q -> arm.Q[j], arm.qd[j] -> Gk.qd."""
    into = {c.dst: i for i, c in enumerate(scenario.connections)}
    bonds = []
    for i, c in enumerate(scenario.connections):
        inst = scenario.instances[c.src[0]]
        if inst.model == "HydraulicCylinder" and c.src[1] == "Q":
            flow = into.get((c.src[0], "qd"))
            if flow is not None:
                f = scenario.connections[flow]
                if f.src[0] == c.dst[0] and f.src[1] == "qd" + c.dst[1][1:]:
                    bonds.append((i, flow))
    return bonds


def bond_residuals(bonds, start, end, held, h):
    """Energy residual of each power bond over a step: what the effort side gave (its own torque, the
    flow it was held at) minus what the flow side received (the torque it was held at, its own rate)."""
    out = np.zeros(len(bonds))
    for b, (e, f) in enumerate(bonds):
        given = 0.5 * (start[e] + end[e]) * held[f] * h
        received = held[e] * 0.5 * (start[f] + end[f]) * h
        out[b] = given - received
    return out


def energy_error(residual, bonds, start, end, held, h, rtol):
    """ECCO-style scaled error: the bond residuals against the energy the bonds carried in the step."""
    if not bonds:
        return 0.0
    carried = sum(abs(held[e] * 0.5 * (start[f] + end[f]) * h) for e, f in bonds)
    return float(np.sum(np.abs(residual)) / (rtol * carried + 1e-12))


class EnergyCorrection:
    """NEPCE-style: the energy a bond's residual created in one step is taken back in the next by
    correcting the torque the flow side is held at, dQ = -dE / (h qd), limited to a tenth of |Q|."""

    def __init__(self, scenario, bonds):
        self.bonds = bonds
        self.pending = np.zeros(len(bonds))
        self.receivers = {scenario.connections[e].dst[0] for e, _ in bonds}

    def observe(self, residual):
        self.pending = residual.copy()

    def apply(self, name, held, h):
        if name not in self.receivers:
            return
        for b, (e, f) in enumerate(self.bonds):
            qd = held[f]
            if abs(qd) > 1e-9:
                dq = self.pending[b] / (h * qd)
                held[e] += float(np.clip(dq, -0.1 * abs(held[e]), 0.1 * abs(held[e])))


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

    def __init__(self, scenario, fmu_dir=DEFAULT_FMU_DIR, logging_on=True, archives=None):
        self.scenario = scenario
        # archives given by the caller (unpacked FMUs reused across runs) stay open after the run
        self.shared = dict(archives or {})
        self.archives, self.slaves = {}, {}
        self.log = []  # (status, message) of every FMU of the run
        self.levels = propagation_levels(scenario)
        try:
            for inst in scenario.instances.values():
                path = inst.fmu_path or build_fmu(inst.model, inst.size, fmu_dir)
                archive = self.shared.get(path) or self.archives.get(path)
                if archive is None:
                    archive = self.archives[path] = FmuArchive(path)
                self.slaves[inst.name] = Slave(archive, inst.name, logging_on, log=self.log)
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

    def set_inputs(self, name, held):
        """Set every connected input of instance `name` from held[connection]."""
        for _, idx, vrs in self.inputs_of[name]:
            self.slaves[name].set_real(vrs, [held[i] for i in idx])

    def save(self):
        return {name: slave.get_state() for name, slave in self.slaves.items()}

    def restore(self, saved):
        for name, state in saved.items():
            self.slaves[name].set_state(state)

    def release(self, saved):
        for name, state in saved.items():
            self.slaves[name].free_state(state)

    def explicit_step(self, t, h, hist, held):
        """One Jacobi or Gauss-Seidel step; held[i] gets the value connection i was held at."""
        st = self.scenario.settings
        gauss_seidel = st.algorithm == "gauss-seidel"
        order = st.order if gauss_seidel else list(self.scenario.instances)
        w_past, w_fresh = hist.weights(t, h, fresh=False), hist.weights(t, h, fresh=True)
        explicit = hist.combine(w_past)
        fresh = {}
        stepped = set()
        for name in order:
            for _, idx, _ in self.inputs_of[name]:
                for i in idx:
                    src = self.scenario.connections[i].src[0]
                    held[i] = (w_fresh[0] * fresh[i] + hist.combine(w_fresh[1:], i)
                               if gauss_seidel and src in stepped else explicit[i])
            if self.energy_correction is not None:
                self.energy_correction.apply(name, held, h)
            self.set_inputs(name, held)
            self.slaves[name].do_step(t, h)
            stepped.add(name)
            if gauss_seidel:
                for _, idx, vrs in self.outputs_of[name]:
                    fresh.update(zip(idx, self.slaves[name].get_real(vrs)))
        return 0

    def iterative_step(self, t, h, hist, held, saved):
        """Strong coupling: repeat the step with rollback until the held inputs are the hold rule
        applied to the end-of-step outputs; returns the number of iterations."""
        st = self.scenario.settings
        w_fresh = hist.weights(t, h, fresh=True)
        x = hist.combine(hist.weights(t, h, fresh=False))
        self.solver.reset()
        values = np.zeros(len(x))
        x_ok = None  # the last iterate every FMU accepted
        for it in range(1, st.max_iterations + 1):
            if it > 1:
                self.restore(saved)
            try:
                for name in self.scenario.instances:
                    self.set_inputs(name, x)
                    self.slaves[name].do_step(t, h)
            except FMICallException:
                if x_ok is not None:  # an iterate the FMUs refused: back off towards the last good one
                    x = x_ok + 0.5 * (x - x_ok)
                elif not np.array_equal(x, hist.latest):  # the extrapolated predictor was refused: hold instead
                    x = hist.latest.copy()
                else:  # even holding the last values was refused: a real failure of the step
                    raise
                continue
            x_ok = x.copy()
            self.propagate(values)
            hx = w_fresh[0] * values + hist.combine(w_fresh[1:])
            if np.max(np.abs(hx - x) / hist.scale(hx)) <= st.coupling_tolerance:
                break
            x = self.solver.update(x, hx)
        else:
            self.unconverged += 1
            if x_ok is not None and not np.array_equal(x, x_ok):  # end on a step the FMUs completed
                self.restore(saved)
                for name in self.scenario.instances:
                    self.set_inputs(name, x_ok)
                    self.slaves[name].do_step(t, h)
                x = x_ok
        held[:] = x
        return it

    def run(self, progress=None):
        """Simulate to the stop time; returns Results (complete=False if an FMU refused a step)."""
        sc = self.scenario
        st = sc.settings
        t, t_end = st.start_time, st.stop_time
        n_conn = len(sc.connections)
        wall0 = time.perf_counter()
        for slave in self.slaves.values():
            slave.enter_initialization(t, t_end)
        self._set_parameters()
        values = np.zeros(n_conn)
        self.propagate(values)  # connected inputs get their initial values in initialization mode
        for slave in self.slaves.values():
            slave.exit_initialization()
        self.propagate(values)
        row = np.empty(len(sc.record))
        self.record(row)
        times, rows = [t], [row]
        hist = History(values, t, st.extrapolation, st.coupling_tolerance)
        bonds = power_bonds(sc)
        self.solver = SOLVERS[st.coupling]() if st.algorithm == "iterative" else None
        self.energy_correction = EnergyCorrection(sc, bonds) if st.energy_correction else None
        controller = PIController(st.extrapolation, st.min_step, st.max_step) if st.adaptive else None
        h = st.step
        iterations = rejected = 0
        self.unconverged = 0
        energy_residual = 0.0
        error = None
        held = np.zeros(n_conn)
        stop = t_end - 1e-12 * max(1.0, abs(t_end))
        # Ctrl-C is taken between steps: raised inside an FMU's Python code it would be a fatal FMU error
        interrupted = []
        previous = None
        if threading.current_thread() is threading.main_thread():
            previous = signal.signal(signal.SIGINT, lambda signum, frame: interrupted.append(signum))
        try:
            while t < stop:
                if interrupted:
                    error = f"interrupted at t = {t:.9g} s"
                    break
                if controller:
                    t_next = t_end if t + 1.000001 * h >= t_end else t + h
                else:  # fixed step: the grid t0 + n h, as the reference's, free of accumulated round-off
                    t_next = min(st.start_time + len(times) * st.step, t_end)
                    t_next = t_end if t_end - t_next < 1e-6 * st.step else t_next
                h_n = t_next - t
                saved = self.save() if (controller or self.solver) else None
                try:
                    try:
                        if self.solver:
                            iterations += self.iterative_step(t, h_n, hist, held, saved)
                        else:
                            self.explicit_step(t, h_n, hist, held)
                    except FMICallException:
                        if not controller or h_n <= st.min_step * (1 + 1e-9):
                            raise
                        self.restore(saved)  # a refused step is a rejected step: retry smaller
                        rejected += 1
                        h = controller.reject(h_n, 1e3)
                        continue
                    values = np.zeros(n_conn)
                    row = np.empty(len(sc.record))
                    if st.propagation == "feedthrough":
                        self.propagate(values)
                        self.record(row)
                    else:  # what the peers record: the outputs as read right after the step
                        self.record(row)
                        self.transfer(values)
                    residual = bond_residuals(bonds, hist.latest, values, held, h_n)
                    if controller:
                        err = max(hist.error(t, h_n, values, st.error_tolerance),
                                  energy_error(residual, bonds, hist.latest, values, held, h_n, st.error_tolerance))
                        if err > 1.0 and h_n > st.min_step * (1 + 1e-9):
                            self.restore(saved)
                            rejected += 1
                            h = controller.reject(h_n, err)
                            continue
                        h = controller.accept(h_n, err)
                finally:
                    if saved:
                        self.release(saved)
                if self.energy_correction is not None:
                    self.energy_correction.observe(residual)
                energy_residual += float(np.sum(residual))
                t = t_next
                hist.push(values, t)
                times.append(t)
                rows.append(row)
                if progress is not None:
                    progress(t - st.start_time, t_end - st.start_time)
        except Exception as exc:  # an FMU refused a call: keep what was computed
            errors = [m for s_, m in self.log if s_ != "OK"]
            detail = errors[-1] if errors else f"{type(exc).__name__}: {exc}"
            error = f"step at t = {t:.9g} s failed: {detail}"
        finally:
            if previous is not None:
                signal.signal(signal.SIGINT, previous)
        wall = time.perf_counter() - wall0
        fmu_time = sum(s.fmu_time for s in self.slaves.values())
        stats = {"steps": len(times) - 1, "step": st.step, "algorithm": st.algorithm,
                 "extrapolation": st.extrapolation, "propagation": st.propagation,
                 "iterations": iterations, "unconverged_steps": self.unconverged, "rejected_steps": rejected,
                 "energy_residual": energy_residual,
                 "wall_time": wall, "fmu_time": fmu_time, "master_time": wall - fmu_time, "error": error,
                 "interrupted": bool(interrupted)}
        return Results(np.array(times), [f"{i}.{v}" for i, v in sc.record], np.array(rows), stats,
                       complete=error is None)

    def close(self):
        for slave in self.slaves.values():
            slave.free()
        for archive in self.archives.values():
            archive.close()


def co_simulate(scenario, fmu_dir=DEFAULT_FMU_DIR, progress=None, archives=None):
    """Run the scenario as a co-simulation; raise SimulationError with partial Results attached on failure.
    archives: {fmu path: fmi2.FmuArchive} already unpacked, reused and left open."""
    master = Master(scenario, fmu_dir, archives=archives)
    try:
        results = master.run(progress)
    finally:
        master.close()
    if not results.complete:
        raise SimulationError(results.stats["error"], results)
    return results
