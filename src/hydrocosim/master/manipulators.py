"""Manipulators: adjust the value a unit's inputs are held at, before they are set (as libcosim's do)."""
import numpy as np


class EnergyCorrection:
    """NEPCE-style: the energy a bond's residual created in one step is taken back in the next by correcting
    the torque the flow side is held at, dQ = -dE / (h qd), limited to a tenth of |Q|; only the bonds into
    the unit being set are touched."""

    def __init__(self, scenario, bonds):
        self.bonds = bonds
        self.pending = np.zeros(len(bonds))
        self.receiver = [scenario.connections[e].dst[0] for e, _ in bonds]

    def observe(self, residual):
        """The residuals of the step just accepted (of its bonds, the first ones), taken back in the next."""
        self.pending = residual[:len(self.bonds)].copy()

    def adjust(self, name, held, h):
        for b, (e, f) in enumerate(self.bonds):
            if self.receiver[b] != name:
                continue
            qd = held[f]
            if abs(qd) > 1e-9:
                dq = self.pending[b] / (h * qd)
                held[e] += float(np.clip(dq, -0.1 * abs(held[e]), 0.1 * abs(held[e])))
