"""Effects beyond the paper's ideal assumptions, each switched on by its parameters, each against what
its parameters imply: closed-form time constants, equilibria, step responses and decay rates."""
import math

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from scipy.optimize import brentq

from fmu_helpers import Single, one_link_arm
from hydrocosim.build import build_fmu
from hydrocosim.cli import main
from hydrocosim.export import interface_connections
from hydrocosim.master import co_simulate
from hydrocosim.models.hydraulic_cylinder import variables as cylinder_variables
from hydrocosim.physics import fluid, valve
from hydrocosim.reference import solve_reference
from hydrocosim.scenario import load_scenario

SPEC = {v.name: v.start for v in cylinder_variables()}
HELD = {"q": 1.396, "qd": 0.0, "u": 0.0}


@pytest.fixture(scope="module")
def cylinder(fmu_dir):
    return build_fmu("HydraulicCylinder", None, fmu_dir)


def run_held(path, parameters, inputs, h, steps, names, command=None):
    """The cylinder alone with held inputs: the named outputs after each of `steps` steps; `command`, a
    valve opening set after initialization (a step from the initial u)."""
    out = []
    with Single(path, parameters=parameters, inputs=dict(HELD, **inputs)) as cyl:
        if command is not None:
            cyl.set({"u": command})
        for _ in range(steps):
            cyl.step(h)
            got = cyl.get(*names)
            out.append(list(got) if len(names) > 1 else [got])
    return np.array(out)


def volumes_at(path, q):
    with Single(path, inputs=dict(HELD, q=q)) as cyl:
        return cyl.get("vol1", "vol2", "s")


# ------------------------------------------------------------------------------------------------ leakage

def test_external_leakage_decays_with_time_constant_v_over_e_g(cylinder):
    """Valve closed, rod held: p1 - p_tank decays as exp(-t E G / V1)."""
    g, p0, pt = 2e-13, 1.0e6, SPEC["p_tank"]
    vol1, _, _ = volumes_at(cylinder, HELD["q"])
    tau = vol1 / (SPEC["E"] * g)
    h = tau / 20
    p = run_held(cylinder, {"G_ext1": g, "p1_0": p0, "tolerance": 1e-9}, {}, h, 40, ["p1"])[:, 0]
    t = h * np.arange(1, 41)
    expected = pt + (p0 - pt) * np.exp(-t / tau)
    assert np.max(np.abs(p - expected)) < 1e-5 * (p0 - pt)
    assert p[-1] - pt < 0.2 * (p0 - pt)  # it did decay


def test_internal_leakage_equalizes_the_chambers(cylinder):
    """p1 - p2 decays as exp(-t E G (1/V1 + 1/V2)); the fluid moved keeps V1 p1 + V2 p2 (linearized)."""
    g, p10, p20 = 1e-13, 1.2e6, 2e5
    vol1, vol2, _ = volumes_at(cylinder, HELD["q"])
    tau = 1.0 / (SPEC["E"] * g * (1.0 / vol1 + 1.0 / vol2))
    h = tau / 10
    out = run_held(cylinder, {"G_int": g, "p1_0": p10, "p2_0": p20, "tolerance": 1e-9}, {}, h, 30,
                   ["p1", "p2", "Q_leak"])
    t = h * np.arange(1, 31)
    assert np.allclose(out[:, 0] - out[:, 1], (p10 - p20) * np.exp(-t / tau), rtol=0, atol=1e-5 * (p10 - p20))
    assert np.allclose(vol1 * out[:, 0] + vol2 * out[:, 1], vol1 * p10 + vol2 * p20, rtol=1e-9)
    assert out[0, 2] > 0  # from the piston chamber to the rod chamber


# ------------------------------------------------------------------------------------------------ relief

def test_relief_valve_holds_its_set_pressure(cylinder):
    """Valve open to the piston chamber, rod held: p1 settles where the valve flow leaves through the relief
    valve, c u sqrt(p_s - p) = G (p - p_crack), just above the cracking pressure."""
    u, crack, g = 1e-6, 1.0e6, 1e-9
    c = SPEC["mu"] * math.sqrt(2.0 / SPEC["rho"]) * u
    ps = SPEC["p_supply"]
    p_eq = brentq(lambda p: c * math.sqrt(ps - p) - g * (p - crack), crack, ps)
    out = run_held(cylinder, {"p_relief1": crack, "G_relief": g, "tolerance": 1e-9}, {"u": u}, 2e-3, 100,
                   ["p1", "Q_relief1", "Qv1"])
    assert out[-1, 0] == pytest.approx(p_eq, rel=1e-6)
    assert crack < out[-1, 0] < 1.03 * crack
    assert out[-1, 1] == pytest.approx(out[-1, 2], rel=1e-5)  # everything the valve lets in leaves again
    plain = run_held(cylinder, {"tolerance": 1e-9}, {"u": u}, 2e-3, 100, ["p1"])
    assert plain[-1, 0] > 0.99 * ps  # without it the chamber goes to supply


# ------------------------------------------------------------------------------------------------ cavitation

def test_cavitation_floor_holds_while_the_rod_pulls_the_chamber_open(cylinder):
    """Valve closed, the piston chamber expanding at a held rate: the pressure falls to p_vapor and stays
    there; without the floor it goes far below vacuum."""
    pulls = {"qd": 0.5}  # s' > 0 here: qd > 0 extends the rod
    with Single(cylinder, inputs=dict(HELD, **pulls)) as cyl:
        assert cyl.get("sd") > 0
    floor = run_held(cylinder, {"cavitation": 1, "p_vapor": 2e3, "tolerance": 1e-8}, pulls, 1e-3, 20, ["p1"])[:, 0]
    assert floor.min() >= 2e3 and floor[-1] == pytest.approx(2e3)
    free = run_held(cylinder, {"tolerance": 1e-8}, pulls, 1e-3, 20, ["p1"])[:, 0]
    assert free[-1] < -1e6


# ------------------------------------------------------------------------------------------------ valve

def test_regularized_orifice_is_turbulent_far_from_and_laminar_near_zero():
    c, p_tr = 2e-8, 1e3
    for dp in (1e5, 1e6):
        turbulent = c * math.sqrt(dp)
        assert valve.regularized_orifice_flow(c, dp, 0.0, p_tr) == pytest.approx(turbulent, rel=(p_tr / dp) ** 2)
    flow = valve.regularized_orifice_flow
    slope = (flow(c, 1e-3, 0.0, p_tr) - flow(c, -1e-3, 0.0, p_tr)) / 2e-3
    assert slope == pytest.approx(c / math.sqrt(p_tr), rel=1e-9)  # finite: no infinite slope at dp = 0
    assert valve.regularized_orifice_flow(c, 5e5, 0.0, 0.0) == c * math.sqrt(5e5)  # p_tr = 0: the paper's law


def test_transition_pressure_from_the_critical_reynolds_number():
    area, mu, rho, nu, re = 1e-6, 0.7, 800.0, 4e-5, 100.0
    p_tr = valve.transition_pressure(area, mu, rho, nu, re)
    v = mu * math.sqrt(2.0 * p_tr / rho)
    assert v * math.sqrt(4.0 * area / math.pi) / nu == pytest.approx(re, rel=1e-12)


def test_rated_flow_parametrization(cylinder):
    """Q_rated at u_rated through one edge at dp_rated."""
    q_rated, dp = 2e-4, 3.5e6
    out = run_held(cylinder, {"Q_rated": q_rated, "u_rated": 1e-6, "dp_rated": dp, "p_supply": dp + 1e5,
                              "p1_0": 1e5}, {"u": 1e-6}, 1e-9, 1, ["Qv1"])
    assert out[0, 0] == pytest.approx(q_rated, rel=1e-6)


def test_overlap_is_a_dead_band_and_underlap_leaks_at_centre(cylinder):
    p0 = {"p1_0": 5e5, "p2_0": 5e5}
    closed = run_held(cylinder, dict(p0, overlap=2e-7), {"u": 1.5e-7}, 1e-3, 1, ["Qv1", "Qv2"])
    assert closed[0].tolist() == [0.0, 0.0]
    opened = run_held(cylinder, dict(p0, overlap=2e-7), {"u": 3e-7}, 1e-9, 1, ["Qv1"])
    c = SPEC["mu"] * math.sqrt(2.0 / SPEC["rho"])
    assert opened[0, 0] == pytest.approx(c * 1e-7 * math.sqrt(SPEC["p_supply"] - 5e5), rel=1e-6)
    centre = run_held(cylinder, dict(p0, overlap=-1e-7, tolerance=1e-9), {"u": 0.0}, 5e-3, 200, ["p1", "p2"])
    # at centre both chambers sit between supply and tank, where inflow equals outflow
    ps, pt = SPEC["p_supply"], SPEC["p_tank"]
    assert centre[-1, 0] == pytest.approx(0.5 * (ps + pt), rel=1e-4)
    assert centre[-1, 1] == pytest.approx(0.5 * (ps + pt), rel=1e-4)


def test_first_order_spool_follows_the_command_with_its_time_constant(cylinder):
    tau, u = 0.02, 1e-6
    h = 2e-3
    x = run_held(cylinder, {"valve_order": 1, "tau_valve": tau, "tolerance": 1e-9}, {}, h, 30, ["u_spool"],
                 command=u)[:, 0]
    t = h * np.arange(1, 31)
    assert np.max(np.abs(x - u * (1.0 - np.exp(-t / tau)))) < 1e-6 * u


def test_second_order_spool_and_saturation(cylinder):
    w, z, u, lim = 150.0, 0.5, 1e-6, 8e-7
    h = 1e-3
    x = run_held(cylinder, {"valve_order": 2, "omega_valve": w, "zeta_valve": z, "tolerance": 1e-10}, {},
                 h, 60, ["u_spool"], command=u)[:, 0]
    t = h * np.arange(1, 61)
    wd = w * math.sqrt(1 - z * z)
    exact = u * (1 - np.exp(-z * w * t) * (np.cos(wd * t) + z / math.sqrt(1 - z * z) * np.sin(wd * t)))
    assert np.max(np.abs(x - exact)) < 1e-5 * u
    assert x.max() > 1.1 * u  # it overshoots at zeta 0.5
    sat = run_held(cylinder, {"valve_order": 2, "omega_valve": w, "zeta_valve": z, "u_sat": lim}, {},
                   h, 60, ["u_spool"], command=u)[:, 0]
    assert sat.max() == pytest.approx(lim) and np.all(np.abs(sat) <= lim)


# ------------------------------------------------------------------------------------------------ fluid

@pytest.mark.parametrize("p", [2e4, 1e5, 1e6, 1e7])
def test_effective_bulk_modulus_is_the_mixture_compressibility(p):
    """-V dp/dV of oil (modulus E) plus polytropic air, by a central difference of the mixture volume."""
    e, x0, p_atm, kappa = 1.3e9, 0.01, 1e5, 1.2

    def volume(pp):
        return (1 - x0) * math.exp(-(pp - p_atm) / e) + x0 * (p_atm / pp) ** (1 / kappa)
    dp = 1e-4 * p
    fd = -volume(p) * 2 * dp / (volume(p + dp) - volume(p - dp))
    assert fluid.effective_bulk_modulus(p, e, x0, p_atm, kappa, 0.0) == pytest.approx(fd, rel=1e-6)
    with_hose = fluid.effective_bulk_modulus(p, e, x0, p_atm, kappa, 5e8)
    assert 1 / with_hose == pytest.approx(1 / fd + 1 / 5e8, rel=1e-6)
    assert fluid.effective_bulk_modulus(p, e, 0.0, p_atm, kappa, 0.0) == e


def test_hose_volume_and_air_soften_the_locked_chamber(cylinder):
    """dQ/dq of the locked cylinder, -s'^2 sum E_i F_i^2 / V_i at N = 0: hose volumes add to V_i, air lowers E_i."""
    p1, p2 = 1e6, 1e6 * SPEC["F1"] / SPEC["F2"]  # N = 0: no N s'' term

    def stiffness(par):
        with Single(cylinder, parameters=dict({"p1_0": p1, "p2_0": p2}, **par), inputs=HELD) as cyl:
            return cyl.get("dQ_dq", "s_prime")
    vol1, vol2, _ = volumes_at(cylinder, HELD["q"])
    lines = {"V_line1": 5e-5, "V_line2": 3e-5}
    (base, sp), (hose, _) = stiffness({}), stiffness(lines)
    f1, f2, e = SPEC["F1"], SPEC["F2"], SPEC["E"]
    assert base == pytest.approx(-sp * sp * e * (f1 * f1 / vol1 + f2 * f2 / vol2), rel=1e-12)
    assert hose == pytest.approx(-sp * sp * e * (f1 * f1 / (vol1 + 5e-5) + f2 * f2 / (vol2 + 3e-5)), rel=1e-12)
    airy, _ = stiffness({"air_fraction": 0.02})
    e1, e2 = (fluid.effective_bulk_modulus(p, e, 0.02, 1.013e5, 1.0, 0.0) for p in (p1, p2))
    assert airy == pytest.approx(-sp * sp * (e1 * f1 * f1 / vol1 + e2 * f2 * f2 / vol2), rel=1e-12)
    assert airy > 0.5 * base  # markedly softer (base < 0)


# ------------------------------------------------------------------------------------------------ on a joint

Q0 = 1.396
J = 0.32 + 6.0 * 0.4 ** 2  # the paper's link about its joint


def one_link(path, cylinder_parameters="", u=0.0, stop=1.0, step=1e-3, qd0=0.0, joint_model=False):
    """The paper's link 1 (horizontal plane) driven by G1 with a held valve opening u."""
    extra = ', ["arm.Minv[1]", "G1.Minv"], ["arm.qdd_free[1]", "G1.qdd_free"]' if joint_model else ""
    path.write_text(f"""
connections = [["arm.q[1]", "G1.q"], ["arm.qd[1]", "G1.qd"], ["G1.Q", "arm.Q[1]"]{extra}]
[simulation]
stop_time = {stop}
step = {step}
algorithm = "gauss-seidel"
extrapolation = 0
order = ["G1", "arm"]
{one_link_arm(Q0, qd0)}[instances.G1]
model = "HydraulicCylinder"
inputs = {{ u = {u} }}
[instances.G1.parameters]
{cylinder_parameters}
""")
    return path


def s_at_start(cylinder):
    return volumes_at(cylinder, Q0)[2]


def test_piston_stays_within_its_stroke_against_a_full_pressure_push(tmp_path, fmu_dir, cylinder):
    """Valve fully open for 1.5 s: with end stops the rod stops at s_max. It goes past s_max by no more than
    the stop's deflection under the full pressure force, p_supply F1 / k_stop, plus the impact's,
    v sqrt(m / k_stop) (m = J / s'^2, v the rod velocity on contact); it comes to rest at the static
    deflection (p1 F1 - p2 F2) / k_stop. Without end stops it runs on."""
    s0 = s_at_start(cylinder)
    s_max, k = s0 + 0.03, 1e7
    stops = f"end_stops = 1\ns_min = {s0 - 0.2}\ns_max = {s_max}\nk_stop = {k}\nc_stop = 2e4"
    res = co_simulate(load_scenario(one_link(tmp_path / "stop.toml", stops, u=1e-6, stop=1.5)), fmu_dir=fmu_dir)
    s, sd, sp = res["G1.s"], res["G1.sd"], res["G1.s_prime"]
    contact = int(np.argmax(s > s_max))
    assert contact > 0  # it reached the stop
    impact = sd[contact - 1] * math.sqrt(J / sp[contact] ** 2 / k)
    assert s.max() - s_max <= SPEC["p_supply"] * SPEC["F1"] / k + impact
    assert abs(res["arm.qd[1]"][-1]) < 1e-4
    static = (res["G1.p1"][-1] * SPEC["F1"] - res["G1.p2"][-1] * SPEC["F2"]) / k
    assert s[-1] - s_max == pytest.approx(static, rel=1e-3)
    assert res["G1.p1"][-1] > 0.99 * SPEC["p_supply"]  # the piston is held: the chamber reaches supply
    free = co_simulate(load_scenario(one_link(tmp_path / "free.toml", "", u=1e-6, stop=1.5)), fmu_dir=fmu_dir)
    assert free["G1.s"].max() > s_max + 0.02


def decay_rate(res, t0=0.02):
    """Exponential decay rate of the oscillation: slope of log |qd| at its peaks after t0."""
    t, qd = res.time, np.abs(res["arm.qd[1]"])
    peaks = [i for i in range(1, len(qd) - 1) if qd[i] >= qd[i - 1] and qd[i] > qd[i + 1] and t[i] > t0]
    return -np.polyfit(t[peaks], np.log(qd[peaks]), 1)[0], len(peaks)


def test_viscous_friction_damps_the_locked_oscillation_at_b_s_prime_squared_over_2j(tmp_path, fmu_dir):
    """Valves closed, the link set swinging: the fluid spring oscillates; viscous friction b on the rod
    decays it at delta = b s'^2 / (2 J) (joint inertia J, transfer function s'), without friction it does not."""
    b = 1500.0
    res = co_simulate(load_scenario(one_link(tmp_path / "visc.toml", f"b_visc = {b}", qd0=0.2, stop=0.15,
                                             step=1e-4)), fmu_dir=fmu_dir)
    sp = float(np.mean(res["G1.s_prime"]))
    rate, n = decay_rate(res)
    assert n >= 6
    assert rate == pytest.approx(b * sp * sp / (2.0 * J), rel=0.03)
    plain = co_simulate(load_scenario(one_link(tmp_path / "plain.toml", "", qd0=0.2, stop=0.15, step=1e-4)),
                        fmu_dir=fmu_dir)
    assert abs(decay_rate(plain)[0]) < 0.05 * rate


def test_coulomb_friction_stops_the_motion_without_chattering(tmp_path, fmu_dir):
    """Coulomb plus Stribeck friction at the 1 ms step (D Minv h about 60 near rest), the interface models
    connected: the oscillation dies out as in the monolithic reference, the regularized stiction creeping at the
    reference's rate, and the friction force does not chatter at rest (no sign changes). The joint model takes the
    friction implicitly, so the held-input plans of the export converge too (at first order)."""
    par = "F_coulomb = 300.0\nF_static = 400.0\nv_stribeck = 0.01\nv_slip = 1e-3"
    path = one_link(tmp_path / "dry.toml", par, qd0=0.2, stop=0.5)
    ref = solve_reference(load_scenario(path))
    tail = ref.time > 0.3
    for plan, bound in ((dict(algorithm="jacobi", extrapolation=2), 1e-5), (dict(algorithm="jacobi"), 1e-4)):
        sc = load_scenario(path, **plan)
        sc.connections += interface_connections(sc)
        res = co_simulate(sc, fmu_dir=fmu_dir)
        assert np.max(np.abs(res["arm.q[1]"] - ref["arm.q[1]"])) < bound, plan
        creep, ref_creep = np.max(np.abs(res["G1.sd"][tail])), np.max(np.abs(ref["G1.sd"][tail]))
        assert creep == pytest.approx(ref_creep, rel=0.15), plan
        assert np.count_nonzero(np.diff(np.sign(res["G1.N_fric"][tail])) != 0) == 0, plan
        assert np.max(np.abs(res["G1.sd"][res.time < 0.05])) > 0.03  # it was moving


def test_orifice_regularization_leaves_the_seed_within_its_accuracy(fmu_dir, tmp_path):
    """The seed with a laminar-turbulent transition at 1 kPa on every valve edge: within 5e-5 rad (the
    seed's stated accuracy against the reference) of the paper's turbulent law."""
    from conftest import SEED
    base = co_simulate(load_scenario(SEED), fmu_dir=fmu_dir)
    text = SEED.read_text().replace('p2_0 = 1.0e5\n', 'p2_0 = 1.0e5\np_transition = 1.0e3\ntolerance = 1e-8\n')
    assert text.count("p_transition") == 3
    path = tmp_path / "seed_transition.toml"
    path.write_text(text)
    reg = co_simulate(load_scenario(path), fmu_dir=fmu_dir)
    diff = max(float(np.max(np.abs(reg[f"arm.q[{k}]"] - base[f"arm.q[{k}]"]))) for k in (1, 2, 3))
    print(f"seed with p_transition = 1 kPa: max |dq| = {diff:.3g} rad against the turbulent law")
    assert 0.0 < diff < 5e-5, diff


# ------------------------------------------------------------------------------------------------ bad input

@pytest.mark.parametrize("par,key", [
    ("end_stops = 1\ns_min = -0.05\ns_max = 0.1", "instances.G1.parameters.s_min"),  # s0 = -0.074 m
    ("end_stops = 1\ns_min = 0.1\ns_max = 0.05", "instances.G1.parameters.s_max"),
    ("p_relief1 = 5e4", "instances.G1.parameters.p_relief1"),
    ("b_visc = -1.0", "instances.G1.parameters.b_visc"),
    ("F_coulomb = 300.0\nF_static = 100.0", "instances.G1.parameters.F_static"),
    ("valve_order = 3", "instances.G1.parameters.valve_order"),
    ("k_stop = inf", "instances.G1.parameters.k_stop"),
])
def test_inconsistent_feature_parameters_are_refused(tmp_path, capsys, par, key):
    path = one_link(tmp_path / "bad.toml", par)
    code = main(["run", str(path), "--out", str(tmp_path / "out"), "--no-plots", "--no-progress",
                 "--fmu-dir", str(tmp_path / "fmus")])
    err = capsys.readouterr().err
    assert code == 2 and key in err and "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_dead_volume_floors_the_chamber_volumes(cylinder):
    """A small rod chamber (V2 = 1e-5 m3) at q = 3 rad, where V2 - F2 s < 0: without a dead volume the
    configuration is refused (at initialization, and at a step after the joint moved there), with V_dead the
    chamber keeps V_dead and the steps go on with finite pressures."""
    from hydrocosim.physics import chambers
    small = {"V2": 1e-5}
    with pytest.raises(FMICallException, match="status 3"):
        Single(cylinder, parameters=small, inputs=dict(HELD, q=3.0))
    with Single(cylinder, parameters=small, inputs=HELD) as cyl:
        cyl.set({"q": 3.0})
        s = cyl.get("s")
        assert SPEC["V1"] + SPEC["F1"] * s > 0 and 1e-5 - SPEC["F2"] * s < 0
        with pytest.raises(FMICallException, match="status 3"):
            cyl.step(1e-3)
        assert "volume is not positive" in cyl.slave.last_error()
    par = dict(SPEC, V2=1e-5, V_dead=2e-6)
    assert chambers.volumes(s, par)[1] == 2e-6 and chambers.volumes(0.0, par) == (SPEC["V1"], 1e-5)
    out = run_held(cylinder, dict(small, V_dead=2e-6, tolerance=1e-8), {"q": 3.0}, 1e-3, 3, ["vol2", "p2"])
    assert out[-1, 0] == 2e-6 and np.all(np.isfinite(out))
