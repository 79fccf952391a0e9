"""Step control: where the next communication point is, whether a finished step is accepted, and whether a
step an FMU refused may be retried smaller."""
import numpy as np


class FixedGrid:
    """The communication points t0 + n h, as the reference's grid, free of accumulated round-off."""

    rollback = False  # no step is ever repeated

    def __init__(self, settings):
        self.t0, self.h, self.t_end = settings.start_time, settings.step, settings.stop_time

    def next_time(self, t, steps_done):
        t_next = min(self.t0 + (steps_done + 1) * self.h, self.t_end)
        return self.t_end if self.t_end - t_next < 1e-6 * self.h else t_next

    def accept(self, system, t, h, values, held, residual):
        return True

    def retry(self, h):
        """After an FMU refused the step: False, the run stops."""
        return False


class PIController:
    """Communication-step control from a scaled error estimate (err <= 1 accepts), after Gustafsson:
    h_new = h * safety * err^(-kI) * (err_prev / err)^(kP), bounded in growth and by [h_min, h_max]."""

    def __init__(self, order, h_min, h_max, safety=0.9, grow=2.0, shrink=0.2):
        self.k_i, self.k_p = 0.3 / (order + 1), 0.4 / (order + 1)
        self.order, self.h_min, self.h_max = order, h_min, h_max
        self.safety, self.grow, self.shrink = safety, grow, shrink
        self.err_prev = 1.0

    def accept(self, h, err):
        """The next step after an accepted step of size h with scaled error err <= 1."""
        err = max(err, 1e-10)
        factor = self.safety * err ** -self.k_i * (self.err_prev / err) ** self.k_p
        self.err_prev = err
        return float(np.clip(h * min(self.grow, max(self.shrink, factor)), self.h_min, self.h_max))

    def reject(self, h, err):
        """The retry step after a rejected step of size h with scaled error err > 1."""
        factor = max(self.shrink, self.safety * err ** (-1.0 / (self.order + 1)))
        return float(max(self.h_min, h * min(factor, 0.9)))


class AdaptiveStep:
    """Error-controlled steps with rollback: the local error estimate is the larger of the scaled difference
    between the extrapolated and the computed interface values at the step's end and the ECCO-style energy
    residual of the power bonds against the energy they carried; above 1 the step is repeated smaller."""

    rollback = True

    def __init__(self, settings, energy):
        st = settings
        self.t_end, self.h, self.tolerance, self.min_step = st.stop_time, st.step, st.error_tolerance, st.min_step
        self.controller = PIController(st.extrapolation, st.min_step, st.max_step)
        self.energy = energy  # the EnergyMonitor, for the bonds' share of the estimate
        self.rejected = 0

    def next_time(self, t, steps_done):
        return self.t_end if t + 1.000001 * self.h >= self.t_end else t + self.h

    def accept(self, system, t, h, values, held, residual):
        err = max(system.history.error(t, h, values, self.tolerance),
                  self.energy.error(residual, system.history.latest, values, held, h, self.tolerance))
        if err > 1.0 and not self.at_minimum(h):
            self.h = self.controller.reject(h, err)
            self.rejected += 1
            return False
        self.h = self.controller.accept(h, err)
        return True

    def retry(self, h):
        """After an FMU refused the step: retry smaller, unless the step is already the smallest."""
        if self.at_minimum(h):
            return False
        self.h = self.controller.reject(h, 1e3)
        self.rejected += 1
        return True

    def at_minimum(self, h):
        return h <= self.min_step * (1 + 1e-9)
