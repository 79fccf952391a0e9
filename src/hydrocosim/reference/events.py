"""The piecewise integration of the monolithic model: from cut to cut (the kinks of the inputs in time) and from
switch to switch of the units that have switches (a controller's conditional integration), each located as an
event of the ODE, so that no step straddles a jump of the right-hand side."""
import numpy as np
from scipy.integrate import solve_ivp

from ..errors import SimulationError


def _switch_events(model):
    """The armed switches of every controller as solve_ivp events (terminal: the integration stops there)."""
    events, armed = [], []
    for unit in model.switching:
        for k, what, level, direction, region in unit.switches():
            def event(t, y, unit=unit, k=k, what=what, level=level):
                return unit.switch_value(model, t, y, k, what, level)
            event.terminal, event.direction = True, direction
            events.append(event)
            armed.append((unit, k, region))
    return events, armed


def _piece(fun, a, b, x, rtol, atol, method, model):
    """Integrate from a towards b until a controller switches: (solution, its end, the state there, nfev)."""
    events, armed = _switch_events(model) if model.switching else (None, None)
    sol = solve_ivp(fun, (a, b), x, method=method, rtol=rtol, atol=atol, dense_output=True, events=events or None)
    if not sol.success:
        raise SimulationError(f"{model.path}: reference: the solver failed on [{a:g}, {b:g}] s ({method}): "
                              f"{sol.message}")
    if sol.status == 1:  # a switch: the regions change there
        fired = next(i for i, found in enumerate(sol.t_events) if len(found))
        unit, k, region = armed[fired]
        unit.switched(model, sol.t[-1], sol.y[:, -1], k, region)
        model.switch_count += 1
    return sol, sol.t[-1], sol.y[:, -1], sol.nfev


def _solve(model, cuts, x, times, rtol, method, progress):
    """The states at `times`, integrating from cut to cut (the kinks of the inputs) and from switch to switch of
    the units' switches (a controller's conditional integration); (states, nfev)."""
    atol = model.tolerances(rtol)
    states = np.empty((len(times), len(x)))
    span, start, reached = cuts[-1] - cuts[0], cuts[0], [cuts[0]]

    def told(t, y):  # the right-hand side, telling progress how far the solver has come
        if t > reached[0]:
            reached[0] = t
            progress(min(t, cuts[-1]) - start, span)
        return model.rhs(t, y)
    fun = model.rhs if progress is None else told
    nfev = 0
    for a, b in zip(cuts[:-1], cuts[1:]):
        for unit in model.switching:
            unit.start(model, a, x, unlocated_only=a > cuts[0])
        t = a
        while t < b:
            sol, end, x, count = _piece(fun, t, b, x, rtol, atol, method, model)
            nfev += count
            mask = (times >= t) & (times <= end)
            if mask.any():
                states[mask] = sol.sol(times[mask]).T
            t = end
    return states, nfev
