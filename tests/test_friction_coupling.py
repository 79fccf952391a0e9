"""The stiff case: the seed with rod friction and leakage (scenarios/seed_three_link_friction.toml) under every
algorithm and under the exported plan in libcosim, at 1 and 2 ms, against the monolithic reference (Radau, rtol
1e-10). The bounds and the measured errors are in docs/verification.md ("The stiff case: rod friction").

Before the friction was taken implicitly in the cylinder's joint model (capped instead) and the inputs read at
the step's start were exempted from the hold rule, the same runs were: the seed's own plan 2.5e-4 to 4.0e-4 rad,
the export's plan 3.6e-4, Gauss-Seidel with interface models and a second-order hold 5.6e-2."""
import math
import warnings

import numpy as np
import pytest

from conftest import ROOT
from hydrocosim.export import export_osp, interface_connections, plan_export
from hydrocosim.master import co_simulate
from hydrocosim.master.stiffness import StiffnessWarning
from hydrocosim.reference import solve_reference
from hydrocosim.scenario import load_scenario

FRICTION = ROOT / "scenarios" / "seed_three_link_friction.toml"
JOINTS = ["arm.q[1]", "arm.q[2]", "arm.q[3]"]
STEPS = (1e-3, 2e-3)
# plan -> (overrides, interface models, bounds on max |q - q_ref| at 1 and 2 ms, least observed order, warned)
# measured: 4.0e-4 / 6.8e-4; 1.5e-5 / 6.1e-5; 4.0e-6 / 2.1e-5; 3.6e-4 / 7.1e-4; 2.0e-6 / 8.3e-6; 6.2e-6 / 1.7e-5
PLANS = {
    "gauss-seidel x2 (warned: outside its region)": (dict(algorithm="gauss-seidel", extrapolation=2), False,
                                                     (1e-3, 1.5e-3), None, True),
    "gauss-seidel x2, interface models": (dict(algorithm="gauss-seidel", extrapolation=2), True, (5e-5, 1.5e-4),
                                          1.5, False),
    "jacobi x2, interface models": (dict(algorithm="jacobi", extrapolation=2), True, (1e-5, 5e-5), 1.5, False),
    "jacobi x0, interface models (the export's plan)": (dict(algorithm="jacobi", extrapolation=0), True,
                                                        (4.6e-4, 9e-4), 0.9, False),
    "iterative x2": (dict(algorithm="iterative", extrapolation=2), False, (5e-6, 2e-5), 1.5, False),
    "auto": (dict(algorithm="auto"), False, (2e-5, 4e-5), None, False),
}


@pytest.fixture(scope="module")
def reference():
    refs = {}

    def get(step, path=FRICTION):
        if (step, path) not in refs:
            refs[(step, path)] = solve_reference(load_scenario(path, step=step), rtol=1e-10)
        return refs[(step, path)]
    return get


def error(res, ref, n=None):
    n = n or len(ref.time)
    return max(float(np.max(np.abs(np.asarray(res[j])[:n] - ref[j][:n]))) for j in JOINTS)


@pytest.mark.parametrize("plan", PLANS, ids=list(PLANS))
def test_every_plan_on_the_friction_seed_against_the_reference(plan, reference, fmu_dir):
    overrides, models, bounds, order, warned = PLANS[plan]
    errors = []
    for step, bound in zip(STEPS, bounds):
        sc = load_scenario(FRICTION, step=step, **overrides)
        if models:
            sc.connections += interface_connections(sc)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", StiffnessWarning)
            res = co_simulate(sc, fmu_dir=fmu_dir)
        said = [w for w in caught if issubclass(w.category, StiffnessWarning)]
        assert len(said) == (1 if warned else 0), [str(w.message) for w in said]
        errors.append(error(res, reference(step)))
        assert errors[-1] < bound, (step, errors[-1])
    if order is not None:  # converges: the error falls with the step at this order or better
        assert math.log(errors[1] / errors[0]) / math.log(2.0) > order, errors
    if plan == "auto":  # it took both plans, and says why
        assert "iterative" in res.stats["choices"][1] and any("gauss-seidel" in line for line in res.stats["choices"])
    if warned:  # the warning was due: this plan is far less accurate than those that hold
        assert errors[0] > 5 * PLANS["gauss-seidel x2, interface models"][2][0]


def test_the_exported_plan_in_libcosim_converges_and_is_as_accurate_as_without_friction(reference, fmu_dir,
                                                                                       tmp_path):
    """No less accurate than the frictionless seed in the same plan, 4.6e-4 rad (benchmarks/verify_impedance.py
    and verify_friction.py: 4.57e-4), and first order."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    log_output_level(CosimLogLevel.ERROR)

    def libcosim(path, step, tag):
        sc = plan_export(load_scenario(path, step=step), "osp").scenario
        osp = export_osp(sc, tmp_path / tag, fmu_dir=fmu_dir)
        execution = CosimExecution.from_osp_config_file(str(osp))
        observer = CosimObserver.create_last_value()
        execution.add_observer(observer)
        arm = execution.slave_index_from_instance_name("arm")
        refs = {v.name.decode(): v.reference for v in execution.slave_variables(arm)}
        vrs = [refs[j.split(".", 1)[1]] for j in JOINTS]
        rows = []
        for _ in range(int(round(4.0 / step))):
            assert execution.step()
            rows.append(observer.last_real_values(arm, vrs))
        ref = reference(step, path)
        got = {j: np.concatenate([[ref[j][0]], np.array(rows)[:, k]]) for k, j in enumerate(JOINTS)}
        return error(got, ref)
    friction = [libcosim(FRICTION, step, f"f{step:g}") for step in STEPS]
    assert friction[0] <= 4.6e-4, friction  # measured 4.44e-4
    assert math.log(friction[1] / friction[0]) / math.log(2.0) > 0.9, friction
