"""The HydraulicMotor against closed forms (its FMU class stepped in-process, as pythonfmu steps it in a host): the
steady speed the valve's flow gives, the stall torque the pressures give, the cross-port leakage's flow and its
decay; and the shipped swing scenario against its monolithic reference, with its energy balance and its plots."""
import math

import numpy as np
import pytest

from conftest import ROOT
from hydrocosim.master import co_simulate
from hydrocosim.master.topology import bonds
from hydrocosim.reference import solve_reference
from hydrocosim.scenario import load_scenario
from hydrocosim.slaves import Harness

SWING = ROOT / "scenarios" / "excavator_swing.toml"
IDEAL = {"G_int": 0.0, "G_ext": 0.0, "T_coulomb": 0.0, "T_static": 0.0, "b_visc": 0.0}
D, GEAR, PS, PT, MU, RHO, P_TR = 1.59e-5, 110.0, 2.5e7, 5e5, 0.7, 850.0, 1e5  # the model's defaults


def run(motor, steps, h=1e-3, **inputs):
    motor.set(**inputs)
    t = 0.0
    for _ in range(steps):
        assert motor.step(t, h), motor.instance.log_queue
        t += h
    return motor


def test_a_free_motor_turns_at_the_speed_the_valve_flow_gives():
    """No load, friction or leakage: both edges pass the same flow with dp = (p_s - p_t) / 2 across each, the
    orifice law with its laminar transition c dp / (dp^2 + p_tr^2)^(1/4), c = mu u sqrt(2 / rho), so omega_m is
    that over D and the lines sit at (p_s + p_t) / 2."""
    u = 1e-5
    with Harness("HydraulicMotor", parameters=IDEAL) as motor:
        run(motor.start(), 3000, u=u, Minv=1e-3, qdd_free=0.0)  # the joint's own model: a free, light joint
        omega, p1, p2 = motor.get("omega_m", "p1", "p2")
    dp = 0.5 * (PS - PT)
    flow = MU * u * math.sqrt(2.0 / RHO) * dp / (dp * dp + P_TR * P_TR) ** 0.25
    assert omega == pytest.approx(flow / D, rel=1e-9)
    assert flow / D == pytest.approx(MU * u * math.sqrt((PS - PT) / RHO) / D, rel=1e-4)  # nearly the paper's law
    assert p1 == pytest.approx(0.5 * (PS + PT), rel=1e-9) and p2 == pytest.approx(p1, rel=1e-9)
    with Harness("HydraulicMotor", parameters=IDEAL) as motor:  # backwards, with the gear's ratio on the joint
        run(motor.start(), 3000, u=-u, Minv=1e-3, qdd_free=0.0)
        assert motor.instance.predicted[1] * GEAR == pytest.approx(-omega, rel=1e-9)


def test_a_stalled_motor_gives_the_torque_its_pressures_give():
    """The joint held, the valve open: line A fills to supply, B drains to tank, Q = i D (p_s - p_t); the other
    way round with the opening reversed."""
    for u, sign in ((1e-5, 1.0), (-1e-5, -1.0)):
        with Harness("HydraulicMotor", parameters=IDEAL) as motor:
            run(motor.start(), 500, u=u, q=0.0, qd=0.0)
            q, p1, p2 = motor.get("Q", "p1", "p2")
        assert q == pytest.approx(sign * GEAR * D * (PS - PT), rel=1e-9)
        assert {round(p1), round(p2)} == {round(PS), round(PT)}


def test_the_cross_port_leakage_flows_and_equalizes_the_lines():
    """Valve closed, joint held: Q_leak = G (p_A - p_B), and the difference decays as exp(-E G (1/V_A + 1/V_B) t)
    while V_A p_A + V_B p_B stays (no external leakage)."""
    g, v1, v2, e = 4e-12, 5e-4, 3e-4, 1.3e9
    par = dict(IDEAL, G_int=g, V1=v1, V2=v2, p1_0=1.2e7, p2_0=2e6, tolerance=1e-13)
    with Harness("HydraulicMotor", parameters=par) as motor:
        motor.start()
        assert motor.get("Q_leak") == pytest.approx(g * 1e7, rel=1e-12)
        run(motor, 200, u=0.0, q=0.0, qd=0.0)
        p1, p2 = motor.get("p1", "p2")
    rate = e * g * (1 / v1 + 1 / v2)
    assert p1 - p2 == pytest.approx(1e7 * math.exp(-rate * 0.2), rel=1e-7)
    assert v1 * p1 + v2 * p2 == pytest.approx(v1 * 1.2e7 + v2 * 2e6, rel=1e-12)


@pytest.fixture(scope="module")
def swing(fmu_dir):
    sc = load_scenario(SWING)
    return sc, co_simulate(sc, fmu_dir=fmu_dir), solve_reference(sc)


def test_the_swing_scenario_follows_its_reference_and_its_target(swing):
    sc, res, ref = swing
    assert [b.kind for b in bonds(sc)] == ["rotational flange"]  # the motor's shaft on the joint, by its ports
    err = np.max(np.abs(res["arm.q[1]"] - ref["arm.q[1]"]))
    assert err < 1e-4, err  # measured 3.65e-5 rad (of a 1.57 rad swing)
    for p in ("swing.p1", "swing.p2"):
        assert np.max(np.abs(res[p] - ref[p])) < 1e5  # measured 3.6e4 Pa of 17 MPa
    track = np.abs(res["arm.q[1]"] - res["traj.q_ref[1]"])
    assert track.max() < 0.05 and track[-1] < 3e-3  # measured 0.025 rad, 0.1 mrad at the end
    assert np.ptp(res["arm.q[1]"]) > 1.5  # it swung


def test_the_swing_scenarios_energy_and_plots(swing, example_run):
    _, _, out, stdout, err = example_run("excavator_swing.toml")
    assert "warning" not in err
    for name in ("fig3_joint_angles_arm.png", "fig4_pressures_swing.png", "tracking.png"):
        assert (out / name).stat().st_size > 10000
    sc, res, _ = swing
    assert res.stats["energy_residual"] != 0.0 and abs(res.stats["energy_residual"]) < 1.0  # J, of 5.7 kJ kinetic
