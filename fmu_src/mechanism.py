"""Mechanism FMU: n rigid links in a serial chain of revolute joints (paper eq. 7).

The number of links is fixed when the FMU is built: the build makes a subclass MechanismN
with n_links = N (see hydrocosim.build).

What a state costs is computed once per exact state: the Cholesky factor of M(q) and the bias forces
h(q, qd) of the state evaluated last are kept, so the step's last stage, which lands on its end state, serves
the outputs there and the next step's first stage (the torques may change between steps: only the state's
terms are reused, q'' is solved anew); each step's end state is also kept by value (MEMO_SIZE of them), for
a step taken again from a restored FMU state. The outputs are computed in groups, each
only when one of its variables is read: the state (q, qd), the dynamics (qdd, qdd_free, Minv), the tool
pose (p_tip, rpy_tip) and the kinetic energy (E_kin); a read of q and qd evaluates no dynamics.
"""
import math
import struct

from hydrocosim_fmu_common import Slave
from hydrocosim_fmu_core.models import MODELS
from hydrocosim_fmu_core.models.mechanism import chain
from hydrocosim_fmu_core.physics import dynamics as dyn
from hydrocosim_fmu_core.physics.integrators import integrate_rk43
from hydrocosim_fmu_core.physics.interface_models import impedance_torques
from hydrocosim_fmu_core.physics.kinematics import matrix_rpy

MEMO_SIZE = 8  # end states whose (factor of M, h) are kept by value; 0: no reuse at all
MAX_SUBSTEPS = 2000  # per communication step: beyond, the inputs are no state of the mechanism's (a diverging
# coupling's iterate): refused at once instead of integrated for seconds


def output_groups(n):
    """Output name -> the group computed with it."""
    names = {"state": ("q", "qd"), "dynamics": ("qdd", "qdd_free", "Minv")}
    groups = {f"{name}[{k}]": group for group, prefixes in names.items() for name in prefixes
              for k in range(1, n + 1)}
    groups.update({f"{name}[{j}]": "pose" for name in ("p_tip", "rpy_tip") for j in (1, 2, 3)})
    groups["E_kin"] = "energy"
    return groups


def chain_data(links):
    """What a Chain is made of, to compare two."""
    return links.offsets, links.masses, links.coms, links.inertias, links.axes, links.tip


class Mechanism(Slave):
    author = "hydrocosim"
    description = ("Serial chain of rigid links on revolute joints driven by generalized forces: "
                   "M(q) q'' + h(q, q') = Q (eq. 7) by recursive Newton-Euler and composite rigid bodies")
    spec = MODELS["Mechanism"]
    # at: the [state, torques] the outputs are computed at; fresh: the output groups computed there
    state_attributes = ("time", "initialized", "y", "substep", "at", "fresh")
    n_links = 3
    y = substep = None  # the state (q then qd) and the integrator's next substep, until initial_state
    links = gravity = at = None
    last = (None, None)  # (the state evaluated last, the very object; its factor of M and h)

    def __init__(self, **kwargs):
        self.memo = {}  # exact end state (bytes) -> (Cholesky factor of M, h)
        self.fresh = []
        n = self.n_links
        self.names = {prefix: [f"{prefix}[{k}]" for k in range(1, n + 1)]
                      for prefix in ("q", "qd", "qdd", "qdd_free", "Minv", "Q", "K", "D", "dQdt")}
        self.names.update({prefix: [f"{prefix}[{j}]" for j in (1, 2, 3)] for prefix in ("p_tip", "rpy_tip")})
        joined = {"y": ("q", "qd"), "tip": ("p_tip", "rpy_tip"), "impedance": ("K", "D", "dQdt")}
        self.names.update({name: sum((self.names[p] for p in parts), []) for name, parts in joined.items()})
        self.output_groups = output_groups(n)
        super().__init__(**kwargs)

    def derive(self):
        """What follows from the parameters: the chain and gravity (the memo kept while they are the same)."""
        links, gravity = chain(self.v, self.n_links)
        if not (self.links is not None and gravity == self.gravity and chain_data(links) == chain_data(self.links)):
            self.memo, self.last = {}, (None, None)
        self.links, self.gravity = links, gravity
        self.key = struct.Struct(f"{2 * self.n_links}d").pack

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
        """(Cholesky factor of M(q), h(q, qd)) at the state y = (q, qd) (eq. 7); the state evaluated last is
        recognized as the same object (the integrator's stages and self.y are never changed in place)."""
        last = self.last
        if y is last[0]:
            return last[1]
        n = self.n_links
        terms = dyn.factor_and_bias(self.links, y[:n], y[n:], self.gravity)
        if MEMO_SIZE:
            self.last = (y, terms)
        return terms

    def state_rate(self, y, tau):
        """y' = (q', q'') at the state y under the torques tau (eq. 7): from the terms of the state evaluated last
        where y is that state, else in one call that also gives the terms, kept as the last."""
        last = self.last
        if y is last[0]:
            low, h = last[1]
            return y[self.n_links:] + dyn.factored_accelerations(low, h, tau)
        rate, low, h = dyn.rate_and_terms(self.links, y, tau, self.gravity)
        if MEMO_SIZE:
            self.last = (y, (low, h))
        return rate

    def recall(self, y):
        """The terms of an end state kept by value (after a restored FMU state y is a copy) made the last."""
        if MEMO_SIZE and y is not self.last[0]:
            terms = self.memo.get(self.key(*y))
            if terms is not None:
                self.last = (y, terms)

    def remember(self):
        """The last state's terms (the end state's, after a step) kept by value."""
        y, terms = self.last
        if y is not None:
            memo = self.memo
            if len(memo) >= MEMO_SIZE:
                del memo[next(iter(memo))]
            memo[self.key(*y)] = terms

    def snapshot(self):
        """The state and torques the outputs are computed at (kept: a non-finite input leaves them)."""
        self.at = [self.y, self.torques()]  # advance replaces y, never changes it in place

    def compute_group(self, group):
        """The outputs of one group at the state and torques self.at."""
        v, names = self.v, self.names
        y, tau = self.at
        if group == "state":
            v.update(zip(names["y"], y))
        elif group == "dynamics":
            low, h = self.state_terms(y)
            qdd, compliance = dyn.factored_accelerations(low, h, tau), dyn.compliance_of(low)
            v.update(zip(names["qdd"], qdd))
            v.update(zip(names["Minv"], compliance))
            v.update(zip(names["qdd_free"], [a - c * t for a, c, t in zip(qdd, compliance, tau)]))
        elif group == "pose":
            position, rotation = dyn.tip_pose(self.links, y[:self.n_links])
            v.update(zip(names["tip"], position + matrix_rpy(rotation)))
        else:
            v["E_kin"] = dyn.factored_kinetic_energy(self.state_terms(y)[0], y[self.n_links:])

    def advance(self, current_time, step_size):
        tau, state_rate = self.torques(), self.state_rate
        self.recall(self.y)

        if any(map(self.v.__getitem__, self.names["impedance"])):  # a value that is not 0.0 (NaN counts)
            imp, y0 = self.impedance(), list(self.y)

            def rate(t, y):  # each actuator's interface model across the step
                return state_rate(y, impedance_torques(tau, imp, t - current_time, y, y0))
        else:
            def rate(t, y):  # Q held across the step
                return state_rate(y, tau)

        tol = self.v["tolerance"]
        try:
            y, substep, _ = integrate_rk43(rate, current_time, self.y, step_size, tol, tol, self.substep,
                                           max_steps=MAX_SUBSTEPS)
        except (ArithmeticError, ValueError, OverflowError) as error:
            return f"state integration failed: {error}"
        if not all(math.isfinite(x) for x in y):
            return "joint state is not finite"
        self.y, self.substep = y, substep
        self.remember()
        return None
