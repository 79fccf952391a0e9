"""Energy: after the valves close the paper's model has no dissipation, so kinetic plus locked-fluid
energy is constant; the monolithic solution must keep it, and the energy function must be right."""
import numpy as np
import pytest

from conftest import SEED
from hydrocosim.energy import energy_change, energy_drift
from hydrocosim.physics.hydraulics import locked_chamber_energy
from hydrocosim.reference import solve_reference
from hydrocosim.scenario import load_scenario


def test_locked_chamber_energy_rate_is_minus_p_dV():
    """d/dt[-(p + E) V] = -p dV/dt along dp/dt = -E (dV/dt) / V, by central differences."""
    e, v0, p0, rate = 1.3e9, 7e-5, 4e5, 3e-4  # dV/dt in m3/s
    dt = 1e-7

    def state(t):  # exact locked-chamber solution: p = p0 - E ln(V / V0)
        v = v0 + rate * t
        return p0 - e * np.log(v / v0), v

    p, v = state(0.0)
    du = (locked_chamber_energy(*state(dt), e) - locked_chamber_energy(*state(-dt), e)) / (2 * dt)
    assert du == pytest.approx(-p * rate, rel=1e-6)


@pytest.fixture(scope="module")
def long_seed():
    sc = load_scenario(SEED, stop_time=12.0)
    return sc, solve_reference(sc, rtol=1e-8)


def test_monolithic_solution_conserves_energy_after_the_valves_close(long_seed):
    sc, ref = long_seed
    tau = sc.instances["program"].parameter("tau")
    drift = energy_drift(ref, sc, tau)
    assert drift < 1e-5, drift  # measured 5.2e-7 at rtol 1e-8 (1.3e-4 at rtol 1e-6)
    kinetic, change = energy_change(ref, sc, tau)
    assert kinetic.max() > 1e-4  # the locked fluid really oscillates: there is energy to keep


def test_energy_is_not_conserved_while_the_valves_work(long_seed):
    """The balance is specific to closed valves: over the valve program it changes by far more."""
    sc, ref = long_seed
    kinetic, change = energy_change(ref, sc, 0.0)
    before = ref.time[ref.time >= 0.0] < 2.0
    assert np.ptp(change[before]) > 1e3 * 1e-5 * kinetic.max()
