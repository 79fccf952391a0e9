"""Interface fixed-point solvers of the iterative coupling, apart from FMI: x = H(x) for the held inputs x."""
import numpy as np


class Aitken:
    """Fixed point x = H(x) by Aitken-relaxed iteration (Irons-Tuck): x <- x + w r, r = H(x) - x."""

    def __init__(self, omega0=0.5, omega_max=1.0):
        self.omega0, self.omega_max = omega0, omega_max
        self.reset()

    def reset(self):
        self.omega, self.last = self.omega0, None

    def update(self, x, hx):
        r = hx - x
        if self.last is not None:
            dr = r - self.last
            denom = float(dr @ dr)
            if denom > 0.0:
                self.omega = float(np.clip(-self.omega * (self.last @ dr) / denom, -self.omega_max,
                                           self.omega_max))
        self.last = r
        return x + self.omega * r


class IQNILS:
    """Fixed point x = H(x) by interface quasi-Newton with an inverse Jacobian from least squares
    (IQN-ILS, Degroote et al. 2009): the columns of V and W are differences of residuals and of H."""

    def __init__(self, omega0=0.5, max_columns=30):
        self.omega0, self.max_columns = omega0, max_columns
        self.reset()

    def reset(self):
        self.v, self.w, self.last_r, self.last_hx = [], [], None, None

    def update(self, x, hx):
        r = hx - x
        if self.last_r is not None:
            self.v.insert(0, r - self.last_r)
            self.w.insert(0, hx - self.last_hx)
            del self.v[self.max_columns:], self.w[self.max_columns:]
        self.last_r, self.last_hx = r, hx
        if not self.v:
            return x + self.omega0 * r
        v, w = np.column_stack(self.v), np.column_stack(self.w)
        alpha, *_ = np.linalg.lstsq(v, -r, rcond=None)
        return hx + w @ alpha


SOLVERS = {"aitken": Aitken, "iqn-ils": IQNILS}
