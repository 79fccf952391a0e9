"""The monolithic reference of every scenario built from the project's own FMUs: the excavator and the crane
(trajectory, PI control with anti-windup, every effect beyond the paper) against their co-simulation, the
reference checked by itself (its tolerance, closed forms of the controller, the spool and the leakage), the
paper's path unchanged, several Mechanisms, and an external FMU refused.

What to expect of the co-simulation: these scenarios run Gauss-Seidel with zero-order hold
(extrapolation 0), so the cylinders see q, qd and u held over each 1 ms step and the controller integrates
its error by explicit Euler. That is a first-order method: its error against the continuous-time limit (this
reference) is O(h), and halving h halves it (measured over the full runs: ratio 1.99 to 2.6 for every joint
angle and chamber pressure of both scenarios). The bounds below are the errors measured at 1 ms over the
spans given, with a margin of about 1.5 to 2.
"""
import copy
import math
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT, SEED
from hydrocosim.cli import main
from hydrocosim.master import co_simulate
from hydrocosim.models import MODELS
from hydrocosim.physics import valve
from hydrocosim.reference import solve_reference, unit_class
from hydrocosim.results import Results
from hydrocosim.scenario import Connection, load_scenario

EXCAVATOR = ROOT / "scenarios" / "excavator_dig_cycle.toml"
CRANE = ROOT / "scenarios" / "forestry_crane_lift.toml"
JOINTS = ("arm.q[1]", "arm.q[2]", "arm.q[3]")

# stop time (s), then per joint and per cylinder (max over p1, p2) the max abs co-simulation error at 1 ms:
# the bound asserted, with the value measured in a comment. The excavator's arm starts to move at 1 s, the
# crane's lift and jib at 1 s, its slew at 3.5 s.
CASES = {
    "excavator": (EXCAVATOR, 2.0, {"arm.q[1]": 5e-4, "arm.q[2]": 6e-4, "arm.q[3]": 8e-4},  # 2.6e-4 3.0e-4 4.1e-4
                  {"boom": 5e4, "stick": 5e4, "bucket": 5e4}),  # Pa; measured 2.6e4, 2.6e4, 2.7e4
    "crane": (CRANE, 4.5, {"arm.q[1]": 7e-4, "arm.q[2]": 5e-4, "arm.q[3]": 7e-4},  # 3.5e-4 2.5e-4 3.5e-4
              {"slew": 6e4, "lift": 4e4, "jib": 6e4}),  # Pa; measured 3.1e4, 1.8e4, 3.1e4
}
_RUNS = {}


def case_runs(name, fmu_dir):
    """(scenario, co-simulation at 1 ms, reference) of a case, computed once per session."""
    if name not in _RUNS:
        path, stop = CASES[name][:2]
        sc = load_scenario(path, stop_time=stop)
        _RUNS[name] = sc, co_simulate(sc, fmu_dir=fmu_dir), solve_reference(sc)
    return _RUNS[name]


def max_error(a, b, names, mask=slice(None)):
    return max(float(np.max(np.abs(a[n][mask] - b[n][mask]))) for n in names)


def test_every_built_in_model_has_a_monolithic_form():
    assert all(unit_class(model) is not None for model in MODELS)


@pytest.mark.parametrize("name", CASES)
def test_cosimulation_agrees_with_the_reference(name, fmu_dir):
    """Each joint and each cylinder's pressures within the measured O(h) error of a 1 ms zero-order hold."""
    sc, cosim, ref = case_runs(name, fmu_dir)
    assert ref.names == [n for n in cosim.names if ".dQ_" not in n] and np.array_equal(ref.time, cosim.time)
    _, _, joints, cylinders = CASES[name]
    for joint, bound in joints.items():
        err = max_error(cosim, ref, (joint,))
        assert err < bound, (joint, err)
        assert np.ptp(ref[joint]) > 0.15  # the joint really moves: 0.19 to 0.60 rad in these spans
    for cyl, bound in cylinders.items():
        err = max_error(cosim, ref, (f"{cyl}.p1", f"{cyl}.p2"))
        assert err < bound, (cyl, err)
    # the controller's output, which only a reference of the closed loop has: within the same O(h)
    for k in (1, 2, 3):
        u_max = sc.instances["ctrl"].parameter(f"u_max[{k}]")
        assert max_error(cosim, ref, (f"ctrl.u[{k}]",)) < 5e-3 * u_max  # measured 0.0012 to 0.0021 u_max
        assert np.max(np.abs(ref[f"ctrl.u[{k}]"])) <= u_max  # the saturation holds in the continuous form too


def test_cosimulation_error_is_first_order_in_the_step(fmu_dir):
    """Halving the communication step halves the error against the reference: both solve the same equations,
    the co-simulation with a first-order (held-input) coupling (crane, 4.5 s; measured ratio 2.00)."""
    sc, fine, ref = case_runs("crane", fmu_dir)
    coarse = co_simulate(load_scenario(CRANE, stop_time=CASES["crane"][1], step=2e-3), fmu_dir=fmu_dir)
    e_fine = max_error(fine, ref, JOINTS, slice(None, None, 2))
    e_coarse = max_error(coarse, Results(ref.time[::2], ref.names, ref.values[::2]), JOINTS)
    assert 1.7 < e_coarse / e_fine < 2.4, (e_coarse, e_fine)


@pytest.mark.parametrize("name", CASES)
def test_reference_tolerance_moves_it_far_less_than_the_cosimulation_error(name, fmu_dir):
    """The yardstick itself: its tolerance tightened tenfold (the scenario's rtol 1e-7 to 1e-8) moves the joints
    and the pressures by less than a hundredth of the co-simulation's error (measured: 1/100000 and 1/6200 for
    the excavator over 2 s, 1/41000 and 1/3000 for the crane over 4.5 s)."""
    sc, cosim, ref = case_runs(name, fmu_dir)
    tight = solve_reference(sc, rtol=1e-8)
    pressures = [c for c in ref.names if c.endswith((".p1", ".p2"))]
    for names in (JOINTS, pressures):
        change, err = max_error(ref, tight, names), max_error(cosim, ref, names)
        assert change < 1e-2 * err, (names, change, err)


# the seed's reference at its rtol 1e-10 over 0.25 s, as the implementation of the paper's model alone gave it
SEED_VALUES = {
    0.1: {"arm.q[1]": 1.3990509301667597, "arm.q[2]": -0.5301256423753338, "arm.q[3]": -1.2251170670992706,
          "arm.qd[3]": -0.06269665402928525, "G1.p1": 363055.1047018897, "G1.p2": 613730.8104142589,
          "G3.p2": 1001408.7662055289, "arm.E_kin": 0.03089648958860977, "G2.Qv1": -2.3858508308145798e-06},
    0.25: {"arm.q[1]": 1.4144224037573965, "arm.q[2]": -0.5644961881328929, "arm.q[3]": -1.2418967432945947,
           "arm.qd[3]": -0.1586128164657254, "G1.p1": 496559.27997142443, "G1.p2": 657328.9646166726,
           "G3.p2": 1119380.0180996119, "arm.E_kin": 0.1748810241009216, "G2.Qv1": -6.92094421457575e-06},
}


def test_the_papers_path_is_unchanged():
    """The seed through the general assembly: the same numbers as the reference of the paper's model alone
    (to 1e-12 relative; measured: bit for bit over the full 4 s of the seed, its impedance variant and the
    cylinder bench)."""
    ref = solve_reference(load_scenario(SEED, stop_time=0.25))
    for t, values in SEED_VALUES.items():
        i = int(np.argmin(np.abs(ref.time - t)))
        for name, value in values.items():
            assert ref[name][i] == pytest.approx(value, rel=1e-12, abs=0.0), (t, name)


def controller_scenario(tmp_path):
    """A PI+D+FF controller on a held joint (q = qd = 0) following a ramp q_ref = t to 1 rad at t = 1 s."""
    path = tmp_path / "pi.toml"
    path.write_text("""
connections = [["traj.q_ref[1]", "ctrl.q_ref[1]"], ["traj.qd_ref[1]", "ctrl.qd_ref[1]"]]
[simulation]
stop_time = 1.5
step = 1e-3
algorithm = "jacobi"
extrapolation = 0
[instances.traj]
model = "JointTrajectory"
channels = 1
[instances.traj.parameters]
interpolation = 1
table_t = [0.0, 1.0, 2.0]
table_q = [[0.0, 1.0, 1.0]]
[instances.ctrl]
model = "JointPositionController"
channels = 1
inputs = { q = [0.0], qd = [0.0] }
[instances.ctrl.parameters]
Kp = [1e-6]
Ki = [2e-6]
Kd = [0.5e-6]
Kff = [0.25e-6]
u_max = [1.5e-6]
sign = [1.0]
""")
    return path


def pi_closed_form(t):
    """(I, u) of controller_scenario: v = Kp e + Ki I + (Kd + Kff) qd_ref with e = min(t, 1), qd_ref = 1 before
    1 s. v reaches u_max at t = 0.5 (t^2 + t + 0.75 = 1.5): I stays at 1/8 while saturated; at 1 s qd_ref drops to
    0, v = 1.25e-6 < u_max, I grows again as 1/8 + (t - 1) until v = u_max at t = 1.125, I = 1/4."""
    if t <= 0.5:  # qd_ref = 1 inside the ramp; at t = 0 (the table's first point) it is 0
        return t * t / 2, 1e-6 * (t + t * t + (0.75 if t > 0.0 else 0.0))
    if t < 1.0:
        return 0.125, 1.5e-6
    if t <= 1.125:
        return 0.125 + (t - 1.0), 1e-6 * (1.25 + 2.0 * (t - 1.0))
    return 0.25, 1.5e-6


def test_controller_against_the_closed_form_with_anti_windup(tmp_path):
    """The controller's continuous form (integral_rate): P, I, D on the rate error, feed-forward, saturation,
    integration stopped while saturated and resumed when not, against the closed form."""
    ref = solve_reference(load_scenario(controller_scenario(tmp_path)))
    exact = np.array([pi_closed_form(t) for t in ref.time])
    assert np.max(np.abs(ref["ctrl.I[1]"] - exact[:, 0])) < 1e-12  # rad.s; measured 1e-16 (switches located)
    assert np.max(np.abs(ref["ctrl.u[1]"] - exact[:, 1])) < 1e-18  # m2 of 1.5e-6; measured 4e-22
    assert ref.stats["switches"] == 3  # into the limit at 0.5 s, out at 1 s, in again at 1.125 s
    assert ref["ctrl.I[1]"][-1] == pytest.approx(0.25, abs=1e-6)


def test_controller_slides_along_its_limit_as_filippov_says(tmp_path):
    """Where holding I would take v back within the limit and integrating push it out again, v stays at u_max
    and I grows just fast enough (a Filippov sliding mode; the co-simulation alternates hold and integrate).
    Held joint, q_ref = 1 - 0.1 t, Kp = Ki = 1e-6, u_max = 1.5e-6: I = t - t^2/20 until v = u_max at
    t_s = 9 - sqrt(71) (t^2 - 18 t + 10 = 0); after it v' = 0 needs I' = 0.1 Kp / Ki = 0.1 (< e: a slide)."""
    text = controller_scenario(tmp_path).read_text()
    for old, new in (("stop_time = 1.5", "stop_time = 2.0"), ("table_t = [0.0, 1.0, 2.0]", "table_t = [0.0, 10.0]"),
                     ("table_q = [[0.0, 1.0, 1.0]]", "table_q = [[1.0, 0.0]]"), ("Ki = [2e-6]", "Ki = [1e-6]"),
                     ("Kd = [0.5e-6]", "Kd = [0.0]"), ("Kff = [0.25e-6]", "Kff = [0.0]")):
        assert old in text
        text = text.replace(old, new)
    path = tmp_path / "slide.toml"
    path.write_text(text)
    ref = solve_reference(load_scenario(path))
    t_s = 9.0 - math.sqrt(71.0)
    t = ref.time
    exact = np.where(t <= t_s, t - t * t / 20, t_s - t_s * t_s / 20 + 0.1 * (t - t_s))
    assert np.max(np.abs(ref["ctrl.I[1]"] - exact)) < 1e-10  # rad.s; measured 1e-14
    assert np.max(np.abs(ref["ctrl.u[1]"][t > t_s] - 1.5e-6)) < 1e-15  # measured 1e-20
    assert ref.stats["switches"] == 1  # straight into the slide, no chattering between hold and integrate


def bench_scenario(tmp_path, order):
    """A cylinder on a held joint with external leakage and spool dynamics; its valve commanded closed, then
    at t = 0.2 s (within 1 ns) to 2e-8 m2."""
    path = tmp_path / "bench.toml"
    path.write_text(f"""
connections = [["valve.u[1]", "G.u"]]
[simulation]
stop_time = 0.4
step = 1e-3
algorithm = "jacobi"
extrapolation = 0
[instances.G]
model = "HydraulicCylinder"
inputs = {{ q = 1.396, qd = 0.0 }}
[instances.G.parameters]
p1_0 = 1.0e6
p2_0 = 6.0e5
G_ext1 = 1e-13
G_ext2 = 2e-13
valve_order = {order}
tau_valve = 0.02
omega_valve = 150.0
zeta_valve = 0.3
[instances.valve]
model = "ValveProgram"
channels = 1
[instances.valve.parameters]
program = 2
table_t = [0.0, 0.2, 0.200000001, 1.0]
table_u = [[0.0, 0.0, 2e-8, 2e-8]]
sign = [1.0]
[reference]
rtol = 1e-8
""")
    return path


@pytest.mark.parametrize("order", [1, 2])
def test_spool_and_leakage_against_their_closed_forms(tmp_path, order):
    """The general chamber balance and the spool states: with the valve closed each chamber leaks to tank as
    p - p_t = (p0 - p_t) exp(-E G t / V) (held joint: fixed volumes); the spool answers the step as the exact
    solution valve.spool_response (first order: 1 - exp(-t/tau))."""
    sc = load_scenario(bench_scenario(tmp_path, order))
    ref = solve_reference(sc)
    g = sc.instances["G"].parameter
    closed = ref.time <= 0.2
    for i, p0 in ((1, 1.0e6), (2, 6.0e5)):
        vol = ref[f"G.vol{i}"][0]
        assert np.ptp(ref[f"G.vol{i}"]) == 0.0  # the joint is held
        exact = g("p_tank") + (p0 - g("p_tank")) * np.exp(-g("E") * g(f"G_ext{i}") * ref.time[closed] / vol)
        assert exact[-1] < p0 - 0.3 * (p0 - g("p_tank"))  # a third of the way down, at least: the decay shows
        assert np.max(np.abs(ref[f"G.p{i}"][closed] - exact)) < 1e-6 * g("p_supply")  # measured 1e-8
    assert np.all(ref["G.u_spool"][closed] == 0.0)
    late = ref.time > 0.2 + 1e-6
    exact = [valve.spool_response(0.0, 0.0, 2e-8, t - 0.2, order, g("tau_valve"), g("omega_valve"),
                                  g("zeta_valve"))[0] for t in ref.time[late]]
    assert np.max(np.abs(ref["G.u_spool"][late] - exact)) < 1e-5 * 2e-8  # measured 1e-7 of the step or less
    if order == 2:
        assert np.max(ref["G.u_spool"]) > 1.3 * 2e-8  # zeta 0.3: it overshoots by 37 %
    assert ref["G.p1"][-1] > 1.2e6  # the opened valve fills the piston chamber


def test_several_mechanisms(tmp_path):
    """The seed twice in one scenario (two Mechanisms, six cylinders, two programs): each copy is the seed's
    reference, to well within its tolerance."""
    single = load_scenario(SEED, stop_time=0.05)
    twin = copy.deepcopy(single)
    sc = copy.deepcopy(single)
    rename = {name: f"{name}_b" for name in single.instances}
    for name, inst in twin.instances.items():
        inst.name = rename[name]
        sc.instances[rename[name]] = inst
    sc.connections += [Connection((rename[c.src[0]], c.src[1]), (rename[c.dst[0]], c.dst[1]))
                       for c in twin.connections]
    sc.record += [(rename[i], v) for i, v in twin.record]
    both, alone = solve_reference(sc), solve_reference(single)
    for name in alone.names:
        assert np.max(np.abs(both[name] - both[f"{name.split('.')[0]}_b.{name.split('.', 1)[1]}"])) <= \
            1e-12 * np.max(np.abs(alone[name])), name
    assert max_error(both, alone, JOINTS) < 1e-9  # rtol 1e-10
    assert max_error(both, alone, ("G1.p1", "G2.p2")) < 1e-3  # Pa


def test_progress_is_told_up_to_the_stop_time():
    told = []
    solve_reference(load_scenario(SEED, stop_time=0.05), progress=lambda done, total: told.append((done, total)))
    assert len(told) > 10 and all(b[0] >= a[0] for a, b in zip(told, told[1:]))
    assert told[-1] == (pytest.approx(0.05), pytest.approx(0.05))


def test_an_external_fmu_is_refused_naming_the_instance(tmp_path, fmu_dir):
    """A scenario with an FMU file cannot have a monolithic reference: exit 2, one message naming the instance."""
    text = (ROOT / "scenarios" / "cylinder_bench.toml").read_text()
    text = text.replace('[instances.G]\nmodel = "HydraulicCylinder"\ninputs = { q = 1.396, qd = 0.0 }',
                        f'[instances.G]\nfmu = "{fmu_dir / "HydraulicCylinder.fmu"}"\n'
                        'inputs = { q = 1.396, qd = 0.0, Minv = 0.0, qdd_free = 0.0, p_s = 0.0, p_LS_max = 0.0 }')
    text = text.replace('["valve.channel[1]", "G.valve"]', '["valve.u[1]", "G.u"]')  # an FMU file has no ports
    assert "fmu = " in text
    path = tmp_path / "external.toml"
    path.write_text(text)
    for command in (["reference"], ["run", "--compare", "--fmu-dir", str(fmu_dir)]):
        proc = subprocess.run([sys.executable, "-m", "hydrocosim.cli", *command, str(path), "--out",
                               str(tmp_path / "out"), "--no-progress"], capture_output=True, text=True)
        assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
        assert "instances.G: an external FMU file (HydraulicCylinder.fmu) cannot be part of the monolithic " \
               "reference" in proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()  # refused before anything is simulated or written


def test_the_reference_conserves_the_lift_cylinders_fluid():
    """Fluid balance of the crane's lift cylinder (leakage, relief, hoses, air, spool; no cavitation reached):
    what flowed in through the valve, the leakage and the relief equals what the rod displaced plus what
    compressed, the integral of V/E_eff dp, over 2.5 s (trapezoidal rule on the reference's 1 ms grid)."""
    from hydrocosim.physics import fluid
    sc = load_scenario(CRANE, stop_time=2.5)
    sc.record = [("lift", v) for v in ("p1", "p2", "s", "vol1", "vol2", "Qv1", "Qv2", "Q_leak", "Q_relief1",
                                       "Q_relief2")]
    ref = solve_reference(sc)  # on the 1 ms grid
    g = sc.instances["lift"].parameter
    assert ref["lift.p1"].min() > 2 * g("p_vapor") and ref["lift.p2"].min() > 2 * g("p_vapor")

    def modulus(p):
        return np.array([fluid.effective_bulk_modulus(x, g("E"), g("air_fraction"), g("p_atm"), g("kappa"),
                                                      g("E_line")) for x in p])
    t = ref.time
    for i, sign in ((1, 1.0), (2, -1.0)):
        inflow = ref[f"lift.Qv{i}"] - sign * ref["lift.Q_leak"] - ref[f"lift.Q_relief{i}"]
        p, vol = ref[f"lift.p{i}"], ref[f"lift.vol{i}"]
        compressed = np.trapezoid(vol / modulus(p), p)
        displaced = sign * g(f"F{i}") * (ref["lift.s"][-1] - ref["lift.s"][0])
        total = np.trapezoid(np.abs(inflow), t)
        assert total > 1e-3  # a litre or more went through
        # the trapezoidal rule's O(dt^2) error: measured 1e-7 of the volume through at 1 ms, 5e-7 at 2 ms
        assert abs(np.trapezoid(inflow, t) - displaced - compressed) < 1e-6 * total
        assert compressed > 5e-3 * total  # and what compressed is far more than that (measured 1.0 and 1.3 %)


def test_an_unknown_solver_is_refused_naming_the_key(tmp_path, capsys):
    path = tmp_path / "bench.toml"
    path.write_text((ROOT / "scenarios" / "cylinder_bench.toml").read_text().replace("rtol = 1e-6", 'method = "Euler"'))
    assert main(["reference", str(path), "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    assert f"{path}: reference.method: must be one of Radau, BDF" in capsys.readouterr().err
