"""The exported system in FMI hosts this project did not write: libcosim (OSP and SSP), fmpy's SSP
runner and fmpy's container FMU, each against this project's master under the same algorithm.

The hosts run fixed-step Jacobi with held inputs, which amplifies the undamped stiff coupling of this
system, so the comparison covers the first 0.1 s of the seed scenario at a 1e-4 s step."""
import sys

import numpy as np
import pytest

from conftest import IMPEDANCE, ROOT, SEED
from hydrocosim.cli import main
from hydrocosim.export import ssp_parameter_set
from hydrocosim.scenario import load_scenario
from hydrocosim.simulation import co_simulate

JACOBI = dict(stop_time=0.1, step=1e-4, algorithm="jacobi", extrapolation=0)
FLAGS = ["--stop", "0.1", "--step", "1e-4", "--algorithm", "jacobi", "--extrapolation", "0"]
STATES = ["arm.q[1]", "arm.q[2]", "arm.q[3]", "G1.p1", "G1.p2", "G2.p1", "G2.p2", "G3.p1", "G3.p2"]
AGREE = 1e-8  # measured: 1.2e-9 (pressures), 1e-12 (angles); the hosts' own time stepping differs in the last bits


def relative(a, b):
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / np.max(np.abs(b)))


@pytest.fixture(scope="module")
def after_step(fmu_dir):
    return co_simulate(load_scenario(SEED, propagation="after-step", **JACOBI), fmu_dir=fmu_dir)


@pytest.fixture(scope="module")
def feedthrough(fmu_dir):
    return co_simulate(load_scenario(SEED, **JACOBI), fmu_dir=fmu_dir)


@pytest.fixture
def keep_sys_path():
    """Hosts that load pythonfmu FMUs leave the FMUs' resources on sys.path."""
    saved = list(sys.path)
    yield
    sys.path[:] = saved


def run_libcosim(execution, names, steps):
    """Step a libcosim execution, reading the named variables after every step."""
    from libcosimpy.CosimObserver import CosimObserver
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    slaves = {}
    for name in {n.split(".", 1)[0] for n in names}:
        index = execution.slave_index_from_instance_name(name)
        slaves[name] = (index, {v.name.decode(): v.reference for v in execution.slave_variables(index)})
    rows = []
    for i in range(steps):
        assert execution.step(), f"libcosim could not complete step {i + 1}"
        rows.append([observer.last_real_values(slaves[n.split(".")[0]][0],
                                               [slaves[n.split(".")[0]][1][n.split(".", 1)[1]]])[0] for n in names])
    return {n: np.array(col) for n, col in zip(names, zip(*rows))}


@pytest.fixture(scope="module")
def libcosim():
    pytest.importorskip("libcosimpy")
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    log_output_level(CosimLogLevel.ERROR)
    from libcosimpy.CosimExecution import CosimExecution
    return CosimExecution


def test_osp_export_runs_in_libcosim_as_the_master(tmp_path, fmu_dir, after_step, libcosim, keep_sys_path):
    out = tmp_path / "osp"
    assert main(["export", "osp", str(SEED), "--out", str(out), "--propagation", "after-step", *FLAGS,
                 "--fmu-dir", str(fmu_dir)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["HydraulicCylinder.fmu", "Mechanism3.fmu",
                                                     "OspSystemStructure.xml", "ValveProgram3.fmu"]
    got = run_libcosim(libcosim.from_osp_config_file(str(out / "OspSystemStructure.xml")), STATES + ["G1.Q"], 1000)
    for name in STATES + ["G1.Q"]:
        assert relative(got[name], after_step[name][1:]) < AGREE, name
    assert abs(after_step["arm.q[1]"][-1] - after_step["arm.q[1]"][0]) > 1e-3  # it moved


def test_ssp_export_runs_in_libcosim_as_the_master(tmp_path, fmu_dir, after_step, libcosim, keep_sys_path):
    ssp = tmp_path / "seed.ssp"
    assert main(["export", "ssp", str(SEED), "--out", str(ssp), "--propagation", "after-step", *FLAGS,
                 "--fmu-dir", str(fmu_dir)]) == 0
    got = run_libcosim(libcosim.from_ssp_file(str(ssp), step_size=int(round(1e-4 * 1e9))), STATES, 1000)
    for name in STATES:
        assert relative(got[name], after_step[name][1:]) < AGREE, name


def test_ssp_export_is_valid_ssp_and_runs_in_fmpy(tmp_path, fmu_dir, keep_sys_path):
    """fmpy's simulate_ssp starts every connection at 0.0 for its first step, where the seed's G1 has
    coinciding hinges (q1 = 0); the cylinder bench scenario is valid at that start and is run instead."""
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import read_ssd
    seed_ssp = tmp_path / "seed.ssp"
    assert main(["export", "ssp", str(SEED), "--out", str(seed_ssp), "--propagation", "after-step", *FLAGS,
                 "--fmu-dir", str(fmu_dir)]) == 0
    ssd = read_ssd(str(seed_ssp), validate=True)  # against the SSP 1.0 schema fmpy ships
    assert sorted(c.name for c in ssd.system.elements) == ["G1", "G2", "G3", "arm", "program"]
    assert len(ssd.system.connections) == 12
    bench = ROOT / "scenarios" / "cylinder_bench.toml"
    ssp = tmp_path / "bench.ssp"
    assert main(["export", "ssp", str(bench), "--out", str(ssp), "--propagation", "after-step",
                 "--fmu-dir", str(fmu_dir)]) == 0
    sc = load_scenario(bench, propagation="after-step")
    master = co_simulate(sc, fmu_dir=fmu_dir)
    rows = simulate_ssp(str(ssp), stop_time=sc.settings.stop_time, step_size=sc.settings.step,
                        parameter_set=ssp_parameter_set(ssp))
    # fmpy labels each row with the step's start time but records the values after the step
    for name in ("G.p1", "G.p2"):
        assert relative(rows[name][: len(master.time) - 1], master[name][1:]) < 1e-12, name
    assert np.max(rows["G.p1"]) > 1.4e6  # the piston chamber filled towards supply


def test_container_export_runs_in_fmpy_simulate_fmu(tmp_path, fmu_dir, feedthrough, keep_sys_path):
    import fmpy
    from fmpy.validation import validate_fmu
    fmu = tmp_path / "arm.fmu"
    assert main(["export", "container", str(SEED), "--out", str(fmu), *FLAGS, "--fmu-dir", str(fmu_dir)]) == 0
    assert validate_fmu(str(fmu)) == []
    got = fmpy.simulate_fmu(str(fmu), stop_time=0.1, output_interval=1e-4, output=STATES + ["G1.Q"])
    assert len(got) == len(feedthrough.time)
    for name in STATES + ["G1.Q"]:
        assert relative(got[name], feedthrough[name]) < AGREE, name


SEED_JOINTS = ["arm.q[1]", "arm.q[2]", "arm.q[3]"]
INTERFACE_MODELS = 1e-3  # rad over 0-4 s at 1 ms; measured 4.6e-4 (libcosim), 3.9e-4 (container)


def test_libcosim_runs_the_whole_seed_at_1ms_with_interface_models(tmp_path, fmu_dir, seed_reference, libcosim,
                                                                   keep_sys_path):
    """libcosim's fixed-step Jacobi diverges on the plain seed at 1 ms (step 225); with the interface
    models it completes all 4000 steps within 1e-3 rad of the monolithic reference."""
    out = tmp_path / "osp"
    assert main(["export", "osp", str(IMPEDANCE), "--out", str(out), "--propagation", "after-step",
                 "--fmu-dir", str(fmu_dir)]) == 0
    got = run_libcosim(libcosim.from_osp_config_file(str(out / "OspSystemStructure.xml")), SEED_JOINTS, 4000)
    err = max(float(np.max(np.abs(got[j] - seed_reference[j][1:]))) for j in SEED_JOINTS)
    assert err < INTERFACE_MODELS, err


def test_fmpy_container_runs_the_whole_seed_at_1ms_with_interface_models(tmp_path, fmu_dir, seed_reference,
                                                                         keep_sys_path):
    import fmpy
    fmu = tmp_path / "arm.fmu"
    assert main(["export", "container", str(IMPEDANCE), "--out", str(fmu), "--fmu-dir", str(fmu_dir)]) == 0
    got = fmpy.simulate_fmu(str(fmu), stop_time=4.0, output_interval=1e-3, output=SEED_JOINTS)
    assert len(got) == len(seed_reference.time)
    err = max(float(np.max(np.abs(got[j] - seed_reference[j]))) for j in SEED_JOINTS)
    assert err < INTERFACE_MODELS, err


@pytest.mark.parametrize("target,out", [("osp", "osp_dir"), ("ssp", "x.ssp"), ("container", "x.fmu")])
@pytest.mark.parametrize("flags,key", [
    ([], "simulation.algorithm"),
    (["--algorithm", "jacobi"], "simulation.extrapolation"),
    (["--algorithm", "jacobi", "--extrapolation", "0", "--propagation", "{wrong}"], "simulation.propagation"),
])
def test_export_refuses_what_the_target_cannot_express(tmp_path, capsys, target, out, flags, key):
    wrong = "feedthrough" if target != "container" else "after-step"
    flags = [f.format(wrong=wrong) for f in flags]
    code = main(["export", target, str(SEED), "--out", str(tmp_path / out), *flags,
                 "--fmu-dir", str(tmp_path / "fmus")])
    err = capsys.readouterr().err
    assert code == 2 and key in err and target in err and "Traceback" not in err
    assert not (tmp_path / out).exists()
