"""The monolithic reference: the same physics core assembled into one ODE system and solved by
scipy's stiff Radau IIA method, from the same scenario file, writing the same column names for every
recorded variable it computes.

It is the yardstick of every coupling test: no communication step, no held inputs. What only a
co-simulation has, the cylinders' interface Jacobian across a step (dQ_dq, dQ_dqd, dQ_dt), is left out of
its results.
"""
import time

import numpy as np
from scipy.integrate import solve_ivp

from .errors import InputError, SimulationError
from .models import cylinder as cylinder_model
from .models import mechanism as mechanism_model
from .models.valve_program import TABLE
from .physics import dynamics as dyn
from .physics import hydraulics as hyd
from .physics import kinematics as kin
from .physics.programs import table_program, triangular_program
from .results import Results


class CylinderParameters:
    """The parameters of one cylinder as attributes, with its geometry (as its FMU derives them)."""

    def __init__(self, inst):
        p = inst.values()
        for name in ("d", "F1", "F2", "V1", "V2", "mu", "E", "rho", "p_supply", "p_tank", "p1_0", "p2_0"):
            setattr(self, name, p[name])
        self.a, self.L, self.b, _, self.C = cylinder_model.geometry(p)

    def kinematics(self, q):
        return kin.cylinder_kinematics(q, self.a, self.L, self.b, self.d, self.C)


def chain_of(inst):
    """The dyn.Chain and gravity of a Mechanism instance (as its FMU builds them)."""
    return mechanism_model.chain(inst.values(), inst.size)


def program_of(inst):
    """(u(t) per channel as functions, the times where u has a kink)."""
    p, n = inst.parameter, inst.size
    signs = [p(f"sign[{k}]") for k in range(1, n + 1)]
    if int(p("program")) == TABLE:
        m = int(p("table_n"))
        times = [p(f"table_t[{i}]") for i in range(1, m + 1)]
        tables = [[p(f"table_u[{k},{i}]") for i in range(1, m + 1)] for k in range(1, n + 1)]
        return [lambda t, s=s, v=v: s * table_program(t, times, v) for s, v in zip(signs, tables)], times
    amp, tau = p("U"), p("tau")
    return [lambda t, s=s: s * triangular_program(t, amp, tau) for s in signs], [0.5 * tau, tau]


class MonolithicModel:
    """At most one Mechanism, the cylinders (on its joints or on held joints) and their valve sources
    as one ODE x' = f(t, x): x = (q, q', and p1, p2 of every cylinder)."""

    def __init__(self, scenario):
        self.scenario = scenario
        fail = lambda msg: InputError(f"{scenario.path}: reference: {msg}")  # noqa: E731
        mechs = [i for i in scenario.instances.values() if i.model == "Mechanism"]
        others = [i for i in scenario.instances.values() if i.model not in ("Mechanism", "HydraulicCylinder",
                                                                             "ValveProgram")]
        if len(mechs) > 1 or others:
            raise fail("the monolithic reference takes built-in FMUs only, with at most one Mechanism")
        self.mech = mechs[0] if mechs else None
        self.chain, self.gravity = chain_of(self.mech) if self.mech else (None, None)
        n = self.n = self.chain.n if self.chain else 0
        feeds = {c.dst: c.src for c in scenario.connections}
        self.programs, self.breaks = {}, set()
        for inst in scenario.instances.values():
            if inst.model == "ValveProgram":
                funcs, kinks = program_of(inst)
                self.programs[inst.name] = funcs
                self.breaks.update(kinks)
        self.cylinders = []  # (name, parameters, joint index or None, held (q, qd), u(t))
        joint_of = {}
        for inst in scenario.instances.values():
            if inst.model != "HydraulicCylinder":
                continue
            beyond = [name for name in cylinder_model.SWITCHES if inst.parameter(name) != 0]
            if beyond:
                raise fail(f"instances.{inst.name}.parameters.{beyond[0]}: the monolithic reference is the paper's "
                           f"model; it has no effects beyond it (end stops, friction, leakage, ...)")
            srcq, srcqd = feeds.get((inst.name, "q")), feeds.get((inst.name, "qd"))
            if srcq is None and srcqd is None:
                k, held = None, (inst.inputs["q"], inst.inputs["qd"])
            elif (srcq and srcqd and self.mech and srcq[0] == srcqd[0] == self.mech.name
                  and srcq[1].startswith("q[") and srcq[1][1:] == srcqd[1][2:]):
                k, held = int(srcq[1][2:-1]) - 1, None
                joint_of[inst.name] = k
            else:
                raise fail(f"{inst.name}.q and .qd must both be held or come from one joint's q[k] and qd[k]")
            srcu = feeds.get((inst.name, "u"))
            if srcu is None:
                u = lambda t, v=inst.inputs["u"]: v  # noqa: E731
            elif srcu[0] in self.programs:
                u = self.programs[srcu[0]][int(srcu[1][2:-1]) - 1]
            else:
                raise fail(f"{inst.name}.u must come from a ValveProgram or be a fixed input")
            self.cylinders.append((inst.name, CylinderParameters(inst), k, held, u))
        self.fixed_torque = [0.0] * n
        for k in range(1, n + 1):
            src = feeds.get((self.mech.name, f"Q[{k}]"))
            if src is None:
                self.fixed_torque[k - 1] = self.mech.inputs[f"Q[{k}]"]
            elif src[1] != "Q" or joint_of.get(src[0]) != k - 1:
                raise fail(f"{self.mech.name}.Q[{k}] must come from the cylinder on joint {k} or be fixed")

    def initial_state(self):
        x = []
        if self.mech:
            p = self.mech.parameter
            x = [p(f"q0[{k}]") for k in range(1, self.n + 1)] + [p(f"qd0[{k}]") for k in range(1, self.n + 1)]
        for _, par, _, _, _ in self.cylinders:
            x += [par.p1_0, par.p2_0]
        return np.array(x, dtype=float)

    def _cylinders(self, t, x, q, qd):
        """Per cylinder: (name, parameters, joint, p1, p2, q, s, s', qd, u)."""
        n = self.n
        for j, (name, par, k, held, u) in enumerate(self.cylinders):
            qk, qdk = held if k is None else (q[k], qd[k])
            s, sp = par.kinematics(qk)
            yield name, par, k, x[2 * n + 2 * j], x[2 * n + 2 * j + 1], s, sp, qdk, u(t)

    def rhs(self, t, x):
        """x' = f(t, x): eq. 7 for the links, eqs. 4-5 for the chambers, coupled through Q = N s'."""
        n = self.n
        q, qd = list(x[:n]), list(x[n:2 * n])
        tau = list(self.fixed_torque)
        dp = []
        for _, par, k, p1, p2, s, sp, qdk, u in self._cylinders(t, x, q, qd):
            if k is not None:
                tau[k] += kin.generalized_force(kin.rod_force(p1, p2, par.F1, par.F2), sp)
            dp += hyd.pressure_rates(p1, p2, s, sp * qdk, u, par)
        qdd = dyn.forward_dynamics(self.chain, q, qd, tau, self.gravity) if n else []
        return np.array(qd + qdd + dp)

    def outputs(self, t, x):
        """Every output variable of every instance, by '<instance>.<variable>', at state x."""
        n = self.n
        q, qd = list(x[:n]), list(x[n:2 * n])
        out, tau = {}, list(self.fixed_torque)
        for name, par, k, p1, p2, s, sp, qdk, u in self._cylinders(t, x, q, qd):
            nk = kin.rod_force(p1, p2, par.F1, par.F2)
            qk = kin.generalized_force(nk, sp)
            if k is not None:
                tau[k] += qk
            v1, v2 = hyd.chamber_volumes(s, par.V1, par.V2, par.F1, par.F2)
            f1, f2 = hyd.valve_flows(u, p1, p2, par.p_supply, par.p_tank, par.mu, par.rho)
            out.update({f"{name}.Q": qk, f"{name}.N": nk, f"{name}.p1": p1, f"{name}.p2": p2,
                        f"{name}.s": s, f"{name}.sd": sp * qdk, f"{name}.s_prime": sp,
                        f"{name}.Qv1": f1, f"{name}.Qv2": f2, f"{name}.vol1": v1, f"{name}.vol2": v2,
                        f"{name}.u_spool": u})  # the paper's model: an instantaneous valve, no stop, friction, ...
            out.update({f"{name}.{v}": 0.0 for v in ("N_stop", "N_fric", "Q_leak", "Q_relief1", "Q_relief2")})
        if n:
            out.update(self._mechanism_outputs(q, qd, tau))
        for name, funcs in self.programs.items():
            for k, f in enumerate(funcs):
                out[f"{name}.u[{k + 1}]"] = f(t)
        return out

    def _mechanism_outputs(self, q, qd, tau):
        """The Mechanism's outputs at (q, qd) under the torques tau, as its FMU computes them."""
        n, m = self.n, self.mech.name
        qdd, compliance = dyn.forward_dynamics_and_compliance(self.chain, q, qd, tau, self.gravity)
        out = {}
        for k in range(n):
            out[f"{m}.q[{k + 1}]"], out[f"{m}.qd[{k + 1}]"], out[f"{m}.qdd[{k + 1}]"] = q[k], qd[k], qdd[k]
            out[f"{m}.Minv[{k + 1}]"] = compliance[k]
            out[f"{m}.qdd_free[{k + 1}]"] = qdd[k] - compliance[k] * tau[k]
        position, rotation = dyn.tip_pose(self.chain, q)
        for j, (v, angle) in enumerate(zip(position, kin.matrix_rpy(rotation))):
            out[f"{m}.p_tip[{j + 1}]"], out[f"{m}.rpy_tip[{j + 1}]"] = v, angle
        out[f"{m}.E_kin"] = dyn.kinetic_energy(self.chain, q, qd)
        return out

    def tolerances(self, rtol):
        """Absolute tolerances: rtol in rad and rad/s for the links, rtol x p_supply for the pressures."""
        atol = [rtol] * (2 * self.n)
        for _, par, _, _, _ in self.cylinders:
            atol += [rtol * par.p_supply] * 2
        return np.array(atol)


def solve_reference(scenario, rtol=None, method=None, times=None):
    """Solve the scenario monolithically; results on the co-simulation's time grid unless times given."""
    model = MonolithicModel(scenario)
    st = scenario.settings
    rtol = rtol or scenario.reference.get("rtol", 1e-10)
    method = method or scenario.reference.get("method", "Radau")
    if times is None:
        n_steps = max(1, int(np.ceil((st.stop_time - st.start_time) / st.step - 1e-9)))
        times = np.minimum(st.start_time + st.step * np.arange(n_steps + 1), st.stop_time)
    times = np.asarray(times, dtype=float)
    cuts = sorted({st.start_time, st.stop_time} | {b for b in model.breaks if st.start_time < b < st.stop_time})
    x = model.initial_state()
    atol = model.tolerances(rtol)
    states = np.empty((len(times), len(x)))
    wall0 = time.perf_counter()
    nfev = 0
    for a, b in zip(cuts[:-1], cuts[1:]):  # integrate between the kinks of the valve programs
        sol = solve_ivp(model.rhs, (a, b), x, method=method, rtol=rtol, atol=atol, dense_output=True)
        if not sol.success:
            raise SimulationError(f"{scenario.path}: reference: the solver failed on [{a:g}, {b:g}] s: {sol.message}")
        nfev += sol.nfev
        mask = (times >= a) & (times <= b)
        states[mask] = sol.sol(times[mask]).T
        x = sol.y[:, -1]
    wall = time.perf_counter() - wall0
    computed = model.outputs(times[0], states[0])
    names = [f"{i}.{v}" for i, v in scenario.record if f"{i}.{v}" in computed]
    values = np.empty((len(times), len(names)))
    for r, (t, xs) in enumerate(zip(times, states)):
        out = model.outputs(t, xs)
        values[r] = [out[name] for name in names]
    return Results(times, names, values, {"wall_time": wall, "nfev": nfev, "rtol": rtol, "method": method})
