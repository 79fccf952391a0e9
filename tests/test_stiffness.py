"""The stiffness check (master/stiffness.py) and the inputs held at the step's start: every shipped scenario passes
the check or says why not; the friction seed is warned about at 1 ms, with a step that holds, and not at 0.2 ms;
the frictionless seed is not; an export warns for the plan it writes; interface models under Gauss-Seidel with a
second-order hold (the plan that was 5.3e-2 rad off) are as accurate as the plans around them."""
import re
import warnings

import numpy as np
import pytest

from conftest import IMPEDANCE, ROOT
from hydrocosim.cli import main
from hydrocosim.master import co_simulate
from hydrocosim.master.stiffness import EXPLICIT_DAMPING, StiffnessWarning
from hydrocosim.master.system import CoupledSystem
from hydrocosim.master.topology import start_values
from hydrocosim.scenario import load_scenario

FRICTION = ROOT / "scenarios" / "seed_three_link_friction.toml"
SHIPPED = sorted(p.name for p in (ROOT / "scenarios").glob("*.toml"))
JOINTS = ["arm.q[1]", "arm.q[2]", "arm.q[3]"]


def run_warnings(path, fmu_dir, **overrides):
    """(results, the stiffness warnings) of a co-simulation."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", StiffnessWarning)
        res = co_simulate(load_scenario(path, **overrides), fmu_dir=fmu_dir)
    return res, [str(w.message) for w in caught if issubclass(w.category, StiffnessWarning)]


@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_scenario_passes_the_stiffness_check_or_says_why(example_run, name):
    sc, _, _, out, err = example_run(name)
    assert "warning: stiffness" not in err, err
    accepted = sc.settings.stiffness_accepted
    if accepted:  # the reason is printed with what the check found, and it is not stale: the check did find it
        line = next(line for line in out.splitlines() if "accepted by the scenario" in line)
        assert line.startswith("stiffness: bond ") and accepted in line
    else:
        assert "accepted by the scenario" not in out


def test_the_friction_seed_is_warned_about_at_1_ms_with_a_step_that_holds(fmu_dir):
    res, said = run_warnings(FRICTION, fmu_dir, algorithm="gauss-seidel", extrapolation=2, stop_time=0.05)
    assert len(said) == 1  # once
    found = re.match(r"stiffness: bond G3\.Q -> arm\.Q\[3\]: D Minv h = ([0-9.]+) at t = 0 s, above 0\.5, where "
                     r"gauss-seidel is accurate .*a plan that would hold: --step ([0-9.e-]+), --algorithm iterative",
                     said[0])
    assert found, said[0]
    assert float(found.group(1)) == pytest.approx(res.stats["stiffness"]["bonds"]["G3.Q -> arm.Q[3]"]["D Minv h"][0],
                                                  rel=5e-3)  # as printed, to 3 digits
    step = float(found.group(2))
    assert 2e-4 < step < 0.5e-3
    _, at_step = run_warnings(FRICTION, fmu_dir, algorithm="gauss-seidel", extrapolation=2, step=step, stop_time=0.05)
    assert not at_step


def test_the_friction_seed_at_0_2_ms_and_the_frictionless_seed_are_not_warned_about(example_run, fmu_dir):
    # D Minv h goes with h: the largest over the friction seed's run at 1 ms (under auto: the numbers are the
    # bonds', whatever the plan), times 0.2, is inside Gauss-Seidel's region; a run at 0.2 ms through the start,
    # where it is largest, is not warned about
    sc, _, _, out, err = example_run("seed_three_link_friction.toml")
    assert sc.settings.algorithm == "auto" and "stiffness" not in err
    worst = max(map(float, re.findall(r"D Minv h ([0-9.e-]+)", out)))
    assert 1.0 < worst and 0.2 * worst < EXPLICIT_DAMPING[1]
    _, plain = run_warnings(FRICTION, fmu_dir, algorithm="gauss-seidel", extrapolation=2, step=2e-4, stop_time=0.1)
    assert not plain
    _, _, _, seed_out, seed_err = example_run("seed_three_link.toml")
    assert "stiffness" not in seed_err
    largest = re.findall(r"D Minv h ([0-9.e-]+)", seed_out)
    assert largest and max(map(float, largest)) < 0.01  # the valves' throttling alone: far inside


def test_an_export_warns_for_the_plan_it_writes(tmp_path, capsys, fmu_dir):
    args = ["export", "osp", str(FRICTION), "--fmu-dir", str(fmu_dir)]
    assert main(args + ["--out", str(tmp_path / "models")]) == 0
    assert "warning" not in capsys.readouterr().err  # the interface models hold it
    assert main(args + ["--out", str(tmp_path / "plain"), "--no-interface-models"]) == 0
    err = capsys.readouterr().err
    assert re.search(r"hydrocosim: warning: stiffness: bond G3\.Q -> arm\.Q\[3\]: K Minv h\^2 = [0-9.]+ at t = 0 s, "
                     r"above [0-9.e-]+, where jacobi is accurate .*; 2 more bonds outside it; a plan that would "
                     r"hold: the interface models across the bond",
                     err), err


def test_scenario_accepting_its_plan_loses_the_acceptance_with_another_plan():
    name = ROOT / "scenarios" / "excavator_dig_cycle.toml"
    assert load_scenario(name).settings.stiffness_accepted
    assert load_scenario(name, extrapolation=0).settings.stiffness_accepted  # the same plan
    assert not load_scenario(name, algorithm="jacobi").settings.stiffness_accepted
    assert not load_scenario(name, step=2e-3).settings.stiffness_accepted


def test_inputs_read_at_the_step_start_are_held_at_their_latest_value(fmu_dir):
    """q, qd of a cylinder with its joint model and Q of a joint with its actuator model are initial conditions of
    the unit's model across the step: no hold rule applies to them, whatever the extrapolation."""
    sc = load_scenario(IMPEDANCE, extrapolation=2)
    starts = {str(sc.connections[i]) for i in start_values(sc)}
    assert starts == {f"arm.{v}[{j}] -> G{j}.{v}" for v in ("q", "qd") for j in (1, 2, 3)} | \
        {f"G{j}.Q -> arm.Q[{j}]" for j in (1, 2, 3)}
    assert start_values(load_scenario(ROOT / "scenarios" / "seed_three_link.toml")) == []
    from hydrocosim.build import fmu_paths
    system = CoupledSystem(sc, fmu_paths(sc, fmu_dir))
    try:
        values = system.initialize(0.0, 4.0, 2)
        for k in (1, 2):  # a history with a trend in every connection
            system.history.push(values + k * (1.0 + np.abs(values)), k * 1e-3)
        held = system.extrapolated(2e-3, 1e-3)
        latest, hold = system.history.latest, system.history.combine(system.history.weights(2e-3, 1e-3, fresh=False))
        at_start = np.zeros(len(values), bool)
        at_start[system.at_start] = True
        assert np.array_equal(held[at_start], latest[at_start])
        assert np.array_equal(held[~at_start], hold[~at_start]) and not np.allclose(hold, latest)
    finally:
        system.close()


def test_gauss_seidel_with_interface_models_and_a_second_order_hold(seed_reference, fmu_dir):
    """The plan that was 5.3e-2 rad off (the hold rule's mean applied to the start values of the joint and actuator
    models): now within the seed's own bound, and second order with the rest of the hold."""
    res = co_simulate(load_scenario(IMPEDANCE, algorithm="gauss-seidel", extrapolation=2), fmu_dir=fmu_dir)
    err = max(float(np.max(np.abs(res[j] - seed_reference[j]))) for j in JOINTS)
    assert err < 5e-5, err  # measured 1.5e-5 (jacobi, extrapolation 0: 3.9e-4)
