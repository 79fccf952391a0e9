"""Interface models across a step: the arm models each actuator (K, D, dQdt), each cylinder models its
joint (Minv, qdd_free), so that plain Jacobi masters with held inputs run the stiff seed stably."""
import math
import sys

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

from conftest import IMPEDANCE, SEED
from fmu_helpers import Single
from hydrocosim.build import build_fmu
from hydrocosim.errors import SimulationError
from hydrocosim.master import co_simulate
from hydrocosim.models.hydraulic_cylinder import variables as cylinder_variables
from hydrocosim.physics import dynamics as dyn
from hydrocosim.physics import hydraulics as hyd
from hydrocosim.physics import kinematics as kin
from hydrocosim.physics.chamber_models import PaperChambers
from hydrocosim.scenario import load_scenario
from mujoco_chain import SPATIAL, random_chain

JOINTS = ("arm.q[1]", "arm.q[2]", "arm.q[3]")


@pytest.mark.parametrize("x", [1e-4, 5e-3, 0.0099, 0.0101, 0.3, 1.0, 4.0, 30.0])
def test_relaxation_weights_carry_the_maxwell_impulse(x):
    """A spring k relaxing at rate lam: its force under a ramp, a constant flow and a constant acceleration,
    integrated over h by quadrature, equals the impulse of the linear model K dq + D dqd + R t."""
    lam, h, k = x, 1.0, 1.0
    w, a = hyd.relaxation_weights(lam, h)
    ramp = quad(lambda t: -k * (-math.expm1(-lam * t)) / lam, 0.0, h, epsabs=1e-14)[0]  # unit rod velocity
    assert -k * w * h * h / 2.0 == pytest.approx(ramp, rel=1e-9)
    accel = quad(lambda t: -k * (t / lam + math.expm1(-lam * t) / lam ** 2), 0.0, h, epsabs=1e-15)[0]
    model = -k * w * h ** 3 / 6.0 + (-k * h * a) * h * h / 2.0  # K a t^2/2 + D a t with unit a
    assert model == pytest.approx(accel, rel=1e-6)
    assert 0.0 < w <= 1.0 and a >= 0.0


def test_relaxing_chambers_closed_valves_are_pure_springs_and_each_chamber_adds_its_own_terms():
    """With the valves shut (G = 0) a chamber is the spring E F^2 / V and a constant inflow moves the force at
    s' E F Qin / V, with no damping; open, the two chambers' terms are each relaxation_weights' own; a volume
    that is not positive gives no terms."""
    moduli, vols, areas, flows, h, sp = (1.3e9, 1.1e9), (8e-5, 6e-5), (3.14e-4, 2.34e-4), (2e-5, -1e-5), 1e-3, 0.27
    springs, damp, rate = hyd.relaxing_chambers(moduli, vols, areas, (0.0, 0.0), flows, h, sp)
    for spring, e, v, f in zip(springs, moduli, vols, areas):
        assert spring == pytest.approx(e * f * f / v, rel=1e-15)
    assert damp == 0.0
    assert rate == pytest.approx(sum(sp * e * f * q / v for e, v, f, q in zip(moduli, vols, areas, flows)), rel=1e-14)
    rng = np.random.default_rng(8)
    for _ in range(20):
        g = tuple(rng.uniform(0.0, 3e-10, 2))
        springs, damp, rate = hyd.relaxing_chambers(moduli, vols, areas, g, flows, h, sp)
        weights = [hyd.relaxation_weights(e * gi / v, h) for e, gi, v in zip(moduli, g, vols)]
        k = [e * f * f / v for e, f, v in zip(moduli, areas, vols)]
        assert springs == pytest.approx([ki * w for ki, (w, _) in zip(k, weights)], rel=1e-14)
        assert damp == pytest.approx(-sum(ki * h * a * sp * sp for ki, (_, a) in zip(k, weights)), rel=1e-13)
        assert damp < 0.0 and all(0.0 < s <= ki for s, ki in zip(springs, k))  # relaxing: softer, damped
    assert hyd.relaxing_chambers(moduli, (8e-5, 0.0), areas, (1e-10, 1e-10), flows, h, sp) == ([], 0.0, 0.0)


@pytest.mark.parametrize("n", [1, 3, 6])
def test_joint_compliance_is_the_inverse_mass_matrix_diagonal(n):
    rng = np.random.default_rng(n)
    chain, _ = random_chain(rng, n, SPATIAL)
    q = list(rng.uniform(-2, 2, n))
    expected = np.diag(np.linalg.inv(np.array(dyn.mass_matrix(chain, q))))
    assert np.allclose(dyn.joint_compliance(chain, q), expected, rtol=1e-12, atol=0.0)


def test_mechanism_free_acceleration_and_compliance(fmu_dir):
    """qdd_free[k] + Minv[k] Q[k] is qdd[k], and qdd_free[k] does not change with Q[k]."""
    with Single(build_fmu("Mechanism", 3, fmu_dir), inputs={"qd0[2]": 0.7}) as arm:
        arm.set({"Q[1]": 30.0, "Q[2]": -12.0, "Q[3]": 5.0})
        qdd = [arm.get(f"qdd[{k}]", f"qdd_free[{k}]", f"Minv[{k}]") for k in (1, 2, 3)]
        for k, (a, f, c) in enumerate(qdd, start=1):
            assert c > 0.0 and f + c * {1: 30.0, 2: -12.0, 3: 5.0}[k] == pytest.approx(a, rel=1e-12, abs=1e-12)
        arm.set({"Q[2]": 40.0})
        assert arm.get("qdd_free[2]") == pytest.approx(qdd[1][1], rel=1e-12)
        assert arm.get("qdd_free[1]") != pytest.approx(qdd[0][1], rel=1e-6)  # the other joints' forces act


def one_dof(p, u, inertia, y):
    """Monolithic rate of (q, qd, p1, p2): cylinder G1 of the paper on one joint of inertia `inertia`."""
    q, qd, p1, p2 = y
    s, sp = kin.cylinder_kinematics(q, p["a"], p["L"], p["b"], p["d"], kin.rpy_matrix((0.0, 0.0, 0.0)))
    torque = kin.generalized_force(kin.rod_force(p1, p2, p["F1"], p["F2"]), sp)
    (dp1, dp2), _ = p["chambers"].rates([p1, p2], s, sp * qd, [], u)
    return [qd, torque / inertia, dp1, dp2]


@pytest.mark.parametrize("u", [0.0, 8e-7, -8e-7])
def test_cylinder_joint_model_matches_a_monolithic_one_dof_solve(fmu_dir, u):
    """With Minv = 1/J and qdd_free = 0 the cylinder's step is the cylinder on a free joint of inertia J:
    its pressures and its predicted joint agree with scipy's Radau on the monolithic 4-state system."""
    spec = {v.name: v.start for v in cylinder_variables()}
    p = dict(a=(0.25, 0.0, 0.0), L=(0.0, 0.0, 0.0), b=(0.25, 0.0, 0.0), d=spec["d"], F1=spec["F1"],
             F2=spec["F2"], chambers=PaperChambers(spec))
    inertia, q0, qd0, p10, p20, h = 2.0, 1.3, 0.2, 6e5, 7e5, 2e-3
    y = solve_ivp(lambda t, y: one_dof(p, u, inertia, y), (0.0, h), [q0, qd0, p10, p20], method="Radau",
                  rtol=1e-12, atol=[1e-14, 1e-12, 1e-6, 1e-6]).y[:, -1]
    with Single(build_fmu("HydraulicCylinder", None, fmu_dir), parameters={"p1_0": p10, "p2_0": p20},
                inputs={"q": q0, "qd": qd0, "u": u, "Minv": 1.0 / inertia, "qdd_free": 0.0}) as cyl:
        assert cyl.get("p1") == p10
        cyl_s0 = cyl.get("s")
        cyl.step(h)
        p1, p2, sd, s = cyl.get("p1", "p2", "sd", "s")  # q not set again: at the predicted joint
        s_ref, sp_ref = kin.cylinder_kinematics(y[0], p["a"], p["L"], p["b"], p["d"], kin.rpy_matrix((0, 0, 0)))
        # Stormer-Verlet substeps with omega dt <= 0.05: second order, relative error of order (omega dt)^2
        tol = 0.05 ** 2
        assert abs(p1 - y[2]) < tol * abs(y[2] - p10) and abs(p2 - y[3]) < tol * abs(y[3] - p20)
        assert abs(s - s_ref) < tol * abs(s_ref - cyl_s0) and sd == pytest.approx(sp_ref * y[1], rel=tol)
        assert abs(y[2] - p10) > 1e3  # the step did something
        # given the actual joint, the pressures follow the fluid to the actual chamber volumes
        cyl.set({"q": y[0] + 1e-4, "qd": y[1]})
        vol1, _ = hyd.chamber_volumes(cyl.get("s"), spec["V1"], spec["V2"], spec["F1"], spec["F2"])
        vol1_pred, _ = hyd.chamber_volumes(s, spec["V1"], spec["V2"], spec["F1"], spec["F2"])
        assert cyl.get("p1") == pytest.approx(p1 - spec["E"] * math.log(vol1 / vol1_pred), rel=1e-12)


def joint_model_run(path, steps, h=1e-3, **parameters):
    """The cylinder's joint model on a free joint (Minv = 1/2 kg m2, qdd_free = 0), valve open (rod out),
    stepped `steps` times from q = 1.3 rad at rest, q never set again: [(p1, p2, s, sd)] after each step."""
    out = []
    with Single(path, parameters={"p1_0": 6e5, "p2_0": 7e5, **parameters},
                inputs={"q": 1.3, "qd": 0.0, "u": 1e-6, "Minv": 0.5, "qdd_free": 0.0}) as cyl:
        for _ in range(steps):
            cyl.step(h)
            out.append(tuple(cyl.get("p1", "p2", "s", "sd")))
    return out


def cylinder_globals():
    """The module globals the running HydraulicCylinder FMU's methods use (the FMU runs in this process, on the core
    its class was made with)."""
    return sys.modules["hydrocosim_fmu_hydraulic_cylinder"].HydraulicCylinder.advance.__globals__


def test_the_paper_chambers_joint_model_in_one_call_gives_the_general_loops_bits(fmu_dir, monkeypatch):
    """physics.joint_model's substeps (the paper's chambers, a bare rod, what the compiled build types) against
    the FMU's general loop, which runs where the chambers offer none: the same bits over 60 steps of a joint
    driven back and forth, the valve open both ways and closed, the compliance and the free acceleration
    changing, q set at some steps and left at the predicted joint at others."""
    path = build_fmu("HydraulicCylinder", None, fmu_dir)
    names = ("p1", "p2", "s", "sd", "Q", "dQ_dq", "dQ_dqd", "dQ_dt", "Qv1", "Qv2")
    runs, calls = [], []
    for whole in (True, False):
        with Single(path, parameters={"p1_0": 6e5, "p2_0": 7e5}) as cyl:
            chamber_models = cylinder_globals()["hydraulic_cylinder"].chamber_models  # the running FMU's core
            core = chamber_models.joint_model
            count, original = [0], core.paper_substeps

            def counted(*args, _original=original, _count=count):
                _count[0] += 1
                return _original(*args)
            monkeypatch.setattr(core, "paper_substeps", counted)
            if not whole:
                monkeypatch.setattr(chamber_models.PaperChambers, "joint_substeps", None)
            out = []
            for i in range(60):
                inputs = {"u": (1e-6, -7e-7, 0.0)[i // 20], "Minv": 0.5 + 0.3 * math.sin(i),
                          "qdd_free": 40.0 * math.cos(i)}
                if i % 4:
                    inputs.update(q=1.3 + 0.05 * math.sin(0.2 * i), qd=0.4 * math.cos(0.2 * i))
                cyl.set(inputs)
                cyl.step(1e-3)
                out.append(cyl.get(*names))
            runs.append(out)
            calls.append(count[0])
            monkeypatch.undo()
    assert repr(runs[0]) == repr(runs[1])
    assert calls == [60, 0]
    assert max(r[0] for r in runs[0]) - min(r[0] for r in runs[0]) > 1e5  # the pressures moved


def test_a_joint_model_far_from_the_end_stops_takes_the_chambers_substeps(fmu_dir):
    """Far from both stops the stop's stiffness plays no part: a stop of 1e9 N/m (whose spring would need 40
    times the substeps) gives the very bits of a stop of 1 N/m, which needs none beyond the chambers'."""
    path = build_fmu("HydraulicCylinder", None, fmu_dir)
    far = dict(end_stops=1, s_min=-0.3, s_max=0.3)
    stiff, soft = (joint_model_run(path, 30, **far, k_stop=k) for k in (1e9, 1.0))
    assert stiff == soft
    assert stiff[-1][2] - stiff[0][2] > 1e-4  # the rod moved, within the stops
    assert all(-0.3 < s < 0.3 for _, _, s, _ in stiff)


def test_a_joint_model_that_reaches_an_end_stop_takes_the_stops_substeps(fmu_dir):
    """Driven into a 1e11 N/m stop, the joint model's steps near it resolve the stop's spring: the rod goes past
    s_max by no more than the full pressure's deflection p_supply F1 / k plus the impact's v sqrt(m / k)
    (m = 1 / (Minv s'^2)), and settles at the static deflection. At the chambers' substeps alone (5 a step)
    Stormer-Verlet is unstable on that spring (omega dt about 9, above its limit of 2)."""
    path = build_fmu("HydraulicCylinder", None, fmu_dir)
    s0 = joint_model_run(path, 1)[0][2]
    k, s_max = 1e11, s0 + 0.003
    run = joint_model_run(path, 100, end_stops=1, s_min=-0.3, s_max=s_max, k_stop=k, c_stop=2e6)
    s = np.array([r[2] for r in run])
    sd = np.array([r[3] for r in run])
    contact = int(np.argmax(s > s_max))
    assert contact > 0  # it reached the stop
    spec = {v.name: v.start for v in cylinder_variables()}
    sp = kin.cylinder_kinematics(1.3, (0.25, 0.0, 0.0), (0.0, 0.0, 0.0), (0.25, 0.0, 0.0), spec["d"])[1]
    impact = max(sd[:contact + 1]) * math.sqrt(1.0 / (0.5 * sp * sp) / k)
    assert s.max() - s_max <= spec["p_supply"] * spec["F1"] / k + impact
    assert abs(sd[-1]) < 1e-6 and np.all(np.isfinite(s))
    assert s[-1] - s_max == pytest.approx(spec["p_supply"] * spec["F1"] / k, rel=0.1)  # p1 near p_supply


def test_held_coupling_is_unchanged_when_minv_is_zero(fmu_dir):
    """Minv = 0 (the default, unconnected) is the held-input cylinder: qdd_free is ignored."""
    path = build_fmu("HydraulicCylinder", None, fmu_dir)
    out = []
    for free in (0.0, 50.0):
        with Single(path, inputs={"q": 1.396, "qd": 0.3, "u": 5e-7, "qdd_free": free}) as cyl:
            for _ in range(3):
                cyl.step(1e-3)
            out.append(cyl.get("p1", "p2", "Q"))
    assert out[0] == out[1]


@pytest.mark.parametrize("propagation", ["feedthrough", "after-step"])
def test_plain_jacobi_runs_the_seed_at_1ms_with_interface_models(fmu_dir, seed_reference, propagation):
    """Jacobi with held inputs at 1 ms over the whole 4 s: diverges with plain force/position coupling
    (about 0.2 s), stays within 1e-3 rad of the reference with the interface models (measured 3.9e-4 rad,
    4.6e-4 rad when outputs are read right after the step, as libcosim does)."""
    kw = dict(algorithm="jacobi", extrapolation=0, step=1e-3, propagation=propagation)
    with pytest.raises(SimulationError) as failed:
        co_simulate(load_scenario(SEED, **kw), fmu_dir=fmu_dir)
    assert failed.value.args[1].time[-1] < 0.5
    res = co_simulate(load_scenario(IMPEDANCE, **kw), fmu_dir=fmu_dir)
    assert res.complete and res.time[-1] == pytest.approx(4.0)
    err = max(float(np.max(np.abs(res[j] - seed_reference[j]))) for j in JOINTS)
    assert err < 1e-3, err
