"""Mechanism FMU: n rigid links in a serial chain of revolute joints (paper eq. 7).

The number of links is fixed when the FMU is built: the build makes a subclass MechanismN
with n_links = N (see hydrocosim.build).
"""
import math

from hydrocosim_fmu_common import Slave
from hydrocosim_fmu_core.models import MODELS
from hydrocosim_fmu_core.models.mechanism import chain
from hydrocosim_fmu_core.physics import dynamics as dyn
from hydrocosim_fmu_core.physics.integrators import integrate_dopri
from hydrocosim_fmu_core.physics.kinematics import matrix_rpy


class Mechanism(Slave):
    author = "hydrocosim"
    description = ("Serial chain of rigid links on revolute joints driven by generalized forces: "
                   "M(q) q'' + h(q, q') = Q (eq. 7) by recursive Newton-Euler and composite rigid bodies")
    spec = MODELS["Mechanism"]
    state_attributes = ("time", "initialized", "y", "substep")
    n_links = 3
    y = substep = None  # the state (q then qd) and the integrator's next substep, until initial_state

    def derive(self):
        """What follows from the parameters: the chain and gravity."""
        self.chain, self.gravity = chain(self.v, self.n_links)

    def initial_state(self):
        n, v = self.n_links, self.v
        self.derive()
        self.substep = None  # the integrator's next substep
        self.y = [float(v[f"q0[{k}]"]) for k in range(1, n + 1)] + [float(v[f"qd0[{k}]"]) for k in range(1, n + 1)]
        self.dirty = True

    def torques(self):
        return [self.v[f"Q[{k}]"] for k in range(1, self.n_links + 1)]

    def impedance(self):
        """Per joint (K, D, dQdt): the actuators' stiffness, damping and force rate across the step."""
        return [(self.v[f"K[{k}]"], self.v[f"D[{k}]"], self.v[f"dQdt[{k}]"]) for k in range(1, self.n_links + 1)]

    def compute_outputs(self):
        n, v = self.n_links, self.v
        q, qd = self.y[:n], self.y[n:]
        qdd, compliance = dyn.forward_dynamics_and_compliance(self.chain, q, qd, self.torques(), self.gravity)
        for k in range(n):
            v[f"q[{k + 1}]"], v[f"qd[{k + 1}]"], v[f"qdd[{k + 1}]"] = q[k], qd[k], qdd[k]
        for k, c in enumerate(compliance):
            v[f"Minv[{k + 1}]"], v[f"qdd_free[{k + 1}]"] = c, qdd[k] - c * v[f"Q[{k + 1}]"]
        position, rotation = dyn.tip_pose(self.chain, q)
        for j, (x, angle) in enumerate(zip(position, matrix_rpy(rotation))):
            v[f"p_tip[{j + 1}]"], v[f"rpy_tip[{j + 1}]"] = x, angle
        v["E_kin"] = dyn.kinetic_energy(self.chain, q, qd)

    def advance(self, current_time, step_size):
        n = self.n_links
        tau, links, gravity = self.torques(), self.chain, self.gravity
        imp, y0 = self.impedance(), list(self.y)

        def rate(t, y):  # Q + dQdt (t - t0) + K (q - q0) + D (qd - qd0): each actuator across the step
            dt = t - current_time
            torque = [tau[k] + imp[k][2] * dt + imp[k][0] * (y[k] - y0[k]) + imp[k][1] * (y[n + k] - y0[n + k])
                      for k in range(n)]
            return y[n:] + dyn.forward_dynamics(links, y[:n], y[n:], torque, gravity)

        tol = self.v["tolerance"]
        try:
            y, substep, _ = integrate_dopri(rate, current_time, self.y, step_size, tol, tol, self.substep)
        except (ArithmeticError, ValueError, OverflowError) as error:
            return f"state integration failed: {error}"
        if not all(math.isfinite(x) for x in y):
            return "joint state is not finite"
        self.y, self.substep = y, substep
        return None
