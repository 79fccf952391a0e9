"""The example scenarios beyond the paper, run as a user runs them (the CLI, with plots): they complete,
the joints follow their targets, and the physical limits hold."""
import numpy as np
import pytest

from conftest import ROOT
from hydrocosim.cli import main
from hydrocosim.results import read_csv
from hydrocosim.scenario import load_scenario

# (scenario, max |q - q_ref| per joint over the run, rad; measured 0.018/0.054/0.24 and 0.017/0.021/0.031)
CASES = [("excavator_dig_cycle.toml", (0.04, 0.1, 0.35)), ("forestry_crane_lift.toml", (0.04, 0.04, 0.06))]


@pytest.mark.parametrize("name,bounds", CASES, ids=[c[0].split(".")[0] for c in CASES])
def test_example_scenario_tracks_its_targets_within_the_limits(tmp_path, fmu_dir, name, bounds):
    path = ROOT / "scenarios" / name
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--no-progress", "--fmu-dir", str(fmu_dir)]) == 0
    assert (out / "tracking.png").stat().st_size > 10000 and (out / "tool_path_arm.png").stat().st_size > 10000
    res = read_csv(out / "results.csv")
    sc = load_scenario(path)
    for k, bound in enumerate(bounds, start=1):
        err = np.abs(res[f"arm.q[{k}]"] - res[f"traj.q_ref[{k}]"])
        assert err.max() < bound, (k, err.max())
        assert err[-1] < 0.02  # settled near the last target
        assert np.ptp(res[f"arm.q[{k}]"]) > 0.3  # every joint took part in the cycle
    ctrl = sc.instances["ctrl"]
    for k in (1, 2, 3):
        assert np.max(np.abs(res[f"ctrl.u[{k}]"])) <= ctrl.parameter(f"u_max[{k}]")
    for inst in sc.instances.values():
        if inst.model != "HydraulicCylinder":
            continue
        p = inst.parameter
        s = res[f"{inst.name}.s"]
        # elastic end stops: at most a few millimetres past the stroke under the full pressure force
        assert p("s_min") - 5e-3 < s.min() and s.max() < p("s_max") + 5e-3
        for chamber in ("p1", "p2"):
            pressure = res[f"{inst.name}.{chamber}"]
            assert pressure.min() >= p("p_vapor") - 1e-6  # the cavitation floor
            assert pressure.max() < 1.1 * max(p("p_relief1"), p("p_relief2"))  # relief valves cap it
