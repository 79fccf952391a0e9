"""Mechanism FMU: n rigid links in a serial chain of revolute joints (paper eq. 7).

The number of links is fixed when the FMU is built: the build makes a subclass MechanismN
with n_links = N (see hydrocosim.build).

What a state costs is computed once per exact state: the Cholesky factor of M(q) and the bias forces
h(q, qd) are kept for the last states evaluated (MEMO_SIZE), so the step's last stage, which lands on
its end state, serves the outputs there and the next step's first stage (the torques may change between
steps: only the state's terms are reused, q'' is solved anew). The outputs are computed in groups, each
only when one of its variables is read: the state (q, qd), the dynamics (qdd, qdd_free, Minv), the tool
pose (p_tip, rpy_tip) and the kinetic energy (E_kin); a read of q and qd evaluates no dynamics.
"""
import math
import struct

from hydrocosim_fmu_common import Slave, declare, fail, inputs_finite, step_refusal, vector
from hydrocosim_fmu_core.interfaces import mechanism_variables
from hydrocosim_fmu_core.physics import dynamics as dyn
from hydrocosim_fmu_core.physics.integrators import integrate_rk43
from hydrocosim_fmu_core.physics.kinematics import matrix_rpy, rpy_matrix

MEMO_SIZE = 8  # states whose (factor of M, h) are kept: one step's stages and the step before's end state
GROUPS = ("state", "dynamics", "pose", "energy")


def output_groups(n):
    """Output name -> the group computed with it."""
    names = {"state": ("q", "qd"), "dynamics": ("qdd", "qdd_free", "Minv")}
    groups = {f"{name}[{k}]": group for group, prefixes in names.items() for name in prefixes
              for k in range(1, n + 1)}
    groups.update({f"{name}[{j}]": "pose" for name in ("p_tip", "rpy_tip") for j in (1, 2, 3)})
    groups["E_kin"] = "energy"
    return groups


class Mechanism(Slave):
    author = "hydrocosim"
    description = ("Serial chain of rigid links on revolute joints driven by generalized forces: "
                   "M(q) q'' + h(q, q') = Q (eq. 7) by recursive Newton-Euler and composite rigid bodies")
    # at: the [state, torques] the outputs are computed at; fresh: the output groups computed there
    state_attributes = ("time", "initialized", "y", "substep", "at", "fresh")
    n_links = 3

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        declare(self, mechanism_variables(self.n_links))
        self.y = None  # q then qd
        self.substep = None  # last accepted substep of the integrator
        self.time = 0.0
        self.chain = self.gravity = None
        self.memo = {}  # exact state (bytes) -> (Cholesky factor of M, h)
        self.at, self.fresh = None, []
        n = self.n_links
        self.names = {prefix: [f"{prefix}[{k}]" for k in range(1, n + 1)]
                      for prefix in ("q", "qd", "qdd", "qdd_free", "Minv", "Q", "K", "D", "dQdt")}
        self.names.update({prefix: [f"{prefix}[{j}]" for j in (1, 2, 3)] for prefix in ("p_tip", "rpy_tip")})
        groups = output_groups(n)
        for var in self.vars.values():  # the outputs by group instead of all at once
            if var.name in groups:
                var.getter = self.output_getter(groups[var.name], var.name)

    def start(self):
        """fmi2ExitInitializationMode: the state from the parameters."""
        self.initial_state()

    def derive(self):
        """What follows from the parameters: the chain and gravity (the memo kept while they are the same)."""
        n, v = self.n_links, self.v
        inertias = []
        for k in range(1, n + 1):
            xx, yy, zz = v[f"Ixx[{k}]"], v[f"Iyy[{k}]"], v[f"Izz[{k}]"]
            xy, xz, yz = v[f"Ixy[{k}]"], v[f"Ixz[{k}]"], v[f"Iyz[{k}]"]
            inertias.append(((xx, xy, xz), (xy, yy, yz), (xz, yz, zz)))
        chain = dyn.Chain(
            offsets=[vector(self, f"L[{k},") for k in range(1, n + 1)],
            masses=[v[f"m[{k}]"] for k in range(1, n + 1)],
            coms=[vector(self, f"c[{k},") for k in range(1, n + 1)],
            inertias=inertias,
            axes=[rpy_matrix(vector(self, f"rpy[{k},")) for k in range(1, n + 1)],
            tip=vector(self, "tip"),
        )
        chain = dyn.with_payload(chain, v["m_payload"], vector(self, "tip"))
        gravity = vector(self, "g")
        if not (self.chain is not None and gravity == self.gravity and chain_data(chain) == chain_data(self.chain)):
            self.memo = {}
        self.chain, self.gravity = chain, gravity
        self.key = struct.Struct(f"{2 * n}d").pack

    def initial_state(self):
        n, v = self.n_links, self.v
        self.derive()
        self.substep = None
        self.y = [float(v[f"q0[{k}]"]) for k in range(1, n + 1)] + [float(v[f"qd0[{k}]"]) for k in range(1, n + 1)]
        self.dirty = True

    def torques(self):
        v = self.v
        return [v[name] for name in self.names["Q"]]

    def impedance(self):
        """Per joint (K, D, dQdt): the actuators' stiffness, damping and force rate across the step."""
        v, names = self.v, self.names
        return [(v[k], v[d], v[r]) for k, d, r in zip(names["K"], names["D"], names["dQdt"])]

    def state_terms(self, y):
        """(Cholesky factor of M(q), h(q, qd)) at the state y = (q, qd), evaluated once per exact state (eq. 7)."""
        key = self.key(*y)
        memo = self.memo
        terms = memo.get(key)
        if terms is None:
            n = self.n_links
            terms = dyn.factor_and_bias(self.chain, y[:n], y[n:], self.gravity)
            if MEMO_SIZE:
                if len(memo) >= MEMO_SIZE:
                    del memo[next(iter(memo))]
                memo[key] = terms
        return terms

    def output_getter(self, group, name):
        def get_value():
            # with a non-finite input the outputs keep their last values (never NaN); doStep refuses
            if self.dirty and all(math.isfinite(self.v[n]) for n in self.input_names):
                if not self.initialized:  # initialization mode: state follows the parameters
                    self.initial_state()
                self.at, self.fresh = [list(self.y), self.torques()], []
                self.dirty = False
            if group not in self.fresh and self.at is not None and self.chain is not None:
                self.compute_group(group)
                self.fresh.append(group)
            return self.v[name]
        return get_value

    def compute_group(self, group):
        """The outputs of one group at the state and torques self.at."""
        n, v, names = self.n_links, self.v, self.names
        y, tau = self.at
        q, qd = y[:n], y[n:]
        if group == "state":
            v.update(zip(names["q"], q))
            v.update(zip(names["qd"], qd))
        elif group == "dynamics":
            low, h = self.state_terms(y)
            qdd, compliance = dyn.factored_accelerations(low, h, tau), dyn.compliance_of(low)
            v.update(zip(names["qdd"], qdd))
            v.update(zip(names["Minv"], compliance))
            v.update(zip(names["qdd_free"], [a - c * t for a, c, t in zip(qdd, compliance, tau)]))
        elif group == "pose":
            position, rotation = dyn.tip_pose(self.chain, q)
            v.update(zip(names["p_tip"], position))
            v.update(zip(names["rpy_tip"], matrix_rpy(rotation)))
        else:
            v["E_kin"] = dyn.factored_kinetic_energy(self.state_terms(y)[0], qd)

    def compute_outputs(self):
        """Every output at the current state and torques."""
        self.at, self.fresh = [list(self.y), self.torques()], list(GROUPS)
        for group in GROUPS:
            self.compute_group(group)

    def do_step(self, current_time, step_size):
        refusal = step_refusal(self, step_size)
        if refusal:
            return fail(self, current_time, refusal)
        n = self.n_links
        bad = inputs_finite(self)
        if bad:
            return fail(self, current_time, f"input {', '.join(bad)} is not finite")
        tau, terms, solve = self.torques(), self.state_terms, dyn.factored_accelerations
        imp, y0 = self.impedance(), list(self.y)

        if any(x != 0.0 for joint in imp for x in joint):
            def rate(t, y):  # Q + dQdt (t - t0) + K (q - q0) + D (qd - qd0): each actuator across the step
                dt = t - current_time
                torque = [tau[k] + imp[k][2] * dt + imp[k][0] * (y[k] - y0[k]) + imp[k][1] * (y[n + k] - y0[n + k])
                          for k in range(n)]
                low, h = terms(y)
                return y[n:] + solve(low, h, torque)
        else:
            def rate(t, y):  # Q held across the step
                low, h = terms(y)
                return y[n:] + solve(low, h, tau)

        tol = self.v["tolerance"]
        try:
            y, self.substep, _ = integrate_rk43(rate, current_time, self.y, step_size, tol, tol, self.substep)
        except (ArithmeticError, ValueError, OverflowError) as error:
            return fail(self, current_time, f"state integration failed: {error}")
        if not all(math.isfinite(x) for x in y):
            return fail(self, current_time, "joint state is not finite")
        self.y = y
        self.time = current_time + step_size
        self.dirty = True
        return True


def chain_data(chain):
    """What a Chain is made of, to compare two."""
    return chain.offsets, chain.masses, chain.coms, chain.inertias, chain.axes, chain.tip
