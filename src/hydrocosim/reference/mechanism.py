"""Mechanism as a unit of the monolithic reference: q, q' of its chain (eq. 7)."""
from ..models import mechanism as mechanism_model
from ..physics import dynamics as dyn
from ..physics import kinematics as kin
from .assembly import LINKS, Unit


def chain_of(inst):
    """The dyn.Chain and gravity of a Mechanism instance (as its FMU builds them)."""
    return mechanism_model.chain(inst.values(), inst.size)


class MechanismUnit(Unit):
    """Mechanism: q, q' of its chain under the generalized forces Q[k] (eq. 7)."""

    def __init__(self, inst):
        super().__init__(inst)
        self.chain, self.gravity = chain_of(inst)
        self.n = self.chain.n
        self.blocks = ((LINKS, 2 * self.n),)

    def placed(self):
        i, n = self.offset[LINKS], self.n
        self.state_index = {f"q[{k + 1}]": i + k for k in range(n)} | {f"qd[{k + 1}]": i + n + k for k in range(n)}

    def initial(self, signals):
        p, n = self.inst.parameter, self.n
        return {LINKS: [p(f"q0[{k}]") for k in range(1, n + 1)] + [p(f"qd0[{k}]") for k in range(1, n + 1)]}

    def tolerances(self, rtol):
        return {LINKS: [rtol] * (2 * self.n)}  # rad and rad/s

    def core(self, ev):
        i, n = self.offset[LINKS], self.n
        return {"q": list(ev.x[i:i + n]), "qd": list(ev.x[i + n:i + 2 * n]),
                "tau": [ev.input(self, f"Q[{k}]") for k in range(1, n + 1)]}

    def outputs(self, ev):
        """The Mechanism's outputs at (q, qd) under the torques tau, as its FMU computes them."""
        c, n, out = ev.core(self), self.n, {}
        q, qd, tau = c["q"], c["qd"], c["tau"]
        qdd, compliance = dyn.forward_dynamics_and_compliance(self.chain, q, qd, tau, self.gravity)
        for k in range(n):
            out[f"q[{k + 1}]"], out[f"qd[{k + 1}]"], out[f"qdd[{k + 1}]"] = q[k], qd[k], qdd[k]
            out[f"Minv[{k + 1}]"] = compliance[k]
            out[f"qdd_free[{k + 1}]"] = qdd[k] - compliance[k] * tau[k]
        position, rotation = dyn.tip_pose(self.chain, q)
        for j, (v, angle) in enumerate(zip(position, kin.matrix_rpy(rotation))):
            out[f"p_tip[{j + 1}]"], out[f"rpy_tip[{j + 1}]"] = v, angle
        out["E_kin"] = dyn.kinetic_energy(self.chain, q, qd)
        return out

    def rates(self, ev):
        c = ev.core(self)
        return {LINKS: c["qd"] + dyn.forward_dynamics(self.chain, c["q"], c["qd"], c["tau"], self.gravity)}


UNIT = MechanismUnit
