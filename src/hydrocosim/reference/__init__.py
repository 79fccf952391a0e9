"""The monolithic reference: the same physics core assembled into one ODE system and solved by
scipy's stiff Radau IIA method, from the same scenario file, writing the same column names for every
recorded variable it computes.

It is the yardstick of every coupling test: no communication step, no held inputs. Every built-in model is a
unit of the ODE: the Mechanism (its q, q'), the HydraulicCylinder (p1, p2 and, with spool dynamics, the spool
states; every effect beyond the paper), the JointPositionController (its integrals I[k], the conditional
integration in its continuous form), the ValveProgram and the JointTrajectory (functions of time) and the
HydraulicSupply (the fluid stored in its line, with the volumes and energies of its pump, relief valve and
consumers as quadratures). The connections are followed at every evaluation, so any number of Mechanisms,
cylinders on held joints, supplies and controllers fit. The integration stops at every kink of an input in
time (the valve programs' and trajectories' table points) and at every switch of a controller's conditional
integration (located as an event of the ODE), so that no step straddles a jump of the right-hand side.

What only a co-simulation has is left out: the interface-model inputs (Minv, qdd_free, K, D, dQdt, G) model
the other side across a step, which a monolithic model does not have; and the interface outputs (the
cylinders' dQ_dq, dQ_dqd, dQ_dt, dQs_dps, the supply's C_s and G_s) are not in its results. An external FMU
file's equations are unknown to it: such a scenario is refused.

The package: the assembly (assembly.py: the units, their evaluation through the connections, the ODE), the
piecewise integration between the inputs' kinks and the units' switches (events.py), and one unit per model in the
module named as the model's FMU source (mechanism.py, hydraulic_cylinder.py, ...), found from the registry.
"""
import time

import numpy as np

from ..errors import InputError, SimulationError
from ..results import Results
from .assembly import Evaluation, MonolithicModel, Unit, unit_class  # noqa: F401
from .events import _solve

METHODS = ("Radau", "BDF", "LSODA", "RK45", "RK23", "DOP853")  # solve_ivp's; the stiff ones first


def solve_reference(scenario, rtol=None, method=None, times=None, progress=None):
    """Solve the scenario monolithically; results on the co-simulation's time grid unless times given.
    progress(done, total) is told how far in simulated time the solver has come."""
    model = MonolithicModel(scenario)
    st = scenario.settings
    rtol = rtol or scenario.reference.get("rtol", 1e-10)
    method = method or scenario.reference.get("method", "Radau")
    if method not in METHODS:
        raise InputError(f"{scenario.path}: reference.method: must be one of {', '.join(METHODS)} (scipy's "
                         f"solve_ivp), got {method!r}")
    if times is None:
        n_steps = max(1, int(np.ceil((st.stop_time - st.start_time) / st.step - 1e-9)))
        times = np.minimum(st.start_time + st.step * np.arange(n_steps + 1), st.stop_time)
    times = np.asarray(times, dtype=float)
    cuts = sorted({st.start_time, st.stop_time} | {b for b in model.breaks if st.start_time < b < st.stop_time})
    wall0 = time.perf_counter()
    try:
        states, nfev = _solve(model, cuts, model.initial_state(), times, rtol, method, progress)
    except (ArithmeticError, ValueError) as error:  # hinges that coincide, a singular mass matrix, ...
        raise SimulationError(f"{scenario.path}: reference: {error}") from None
    wall = time.perf_counter() - wall0
    computed = model.outputs(times[0], states[0])
    names = [f"{i}.{v}" for i, v in scenario.record if f"{i}.{v}" in computed]
    values = np.empty((len(times), len(names)))
    for r, (t, xs) in enumerate(zip(times, states)):
        out = model.outputs(t, xs)
        values[r] = [out[name] for name in names]
    return Results(times, names, values, {"wall_time": wall, "nfev": nfev, "rtol": rtol, "method": method,
                                          "switches": model.switch_count})
