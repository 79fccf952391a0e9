"""Each FMU alone: modelDescription quality, and physics against closed forms and scipy."""
import math
import zipfile
from xml.etree import ElementTree

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu
from scipy.integrate import solve_ivp

from fmu_helpers import Single
from hydrocosim.build import build_fmu
from hydrocosim.fmi2 import FmuArchive, FmuInstance
from hydrocosim.models import MODELS as REGISTRY
from hydrocosim.physics import dynamics as dyn
from hydrocosim.physics import kinematics as kin

MODELS = [(name, spec.default_size) for name, spec in REGISTRY.items()] + [("Mechanism", 1), ("Mechanism", 10)]


@pytest.mark.parametrize("model,size", MODELS)
def test_fmu_validates_with_units_and_descriptions(tmp_path_factory, fmu_dir, model, size):
    path = build_fmu(model, size, fmu_dir)
    assert validate_fmu(str(path)) == []
    with zipfile.ZipFile(path) as z:
        root = ElementTree.fromstring(z.read("modelDescription.xml"))
        names = set(z.namelist())
    units = {u.get("name") for u in root.iter("Unit")}
    variables = list(root.find("ModelVariables"))
    assert variables
    for var in variables:
        assert var.get("description"), var.get("name")
        real = var.find("Real")
        if real is not None:
            assert real.get("unit") in units, var.get("name")
    # the physics core travels inside the FMU, so that it runs with a bare Python runtime
    assert "resources/hydrocosim_fmu_core/physics/dynamics.py" in names
    assert "resources/hydrocosim_fmu_core/physics/hydraulics.py" in names
    assert not any(n.startswith("resources/hydrocosim/") for n in names)  # never shadows the package


def test_structured_names_and_size(fmu_dir):
    path = build_fmu("Mechanism", 10, fmu_dir)
    with zipfile.ZipFile(path) as z:
        root = ElementTree.fromstring(z.read("modelDescription.xml"))
    names = [v.get("name") for v in root.find("ModelVariables")]
    assert root.get("variableNamingConvention") == "structured"
    assert "Q[10]" in names and "Q[11]" not in names and "q[10]" in names and "L[10,3]" in names


def test_fmu_runtime_imports_only_the_standard_library(fmu_dir):
    """The bundled sources import nothing outside the standard library, pythonfmu and themselves
    (hydrocosim_fmu_*: the core, the common part and the model modules)."""
    import ast
    import sys
    allowed = set(sys.stdlib_module_names) | {"pythonfmu"}
    for model, size in MODELS:
        with zipfile.ZipFile(build_fmu(model, size, fmu_dir)) as z:
            for name in z.namelist():
                if not name.endswith(".py") or "/pythonfmu/" in name:
                    continue
                for node in ast.walk(ast.parse(z.read(name))):
                    mods = []
                    if isinstance(node, ast.Import):
                        mods = [a.name for a in node.names]
                    elif isinstance(node, ast.ImportFrom) and node.level == 0:
                        mods = [node.module]
                    for mod in mods:
                        top = mod.split(".")[0]
                        assert top in allowed or top.startswith("hydrocosim_fmu_"), (name, mod)


def _filling_time_pressure(p0, ps, rate, k, t):
    """Closed form of dp/dt = rate k sqrt(ps - p) from p0: sqrt(ps - p) = sqrt(ps - p0) - rate k t / 2."""
    root = max(0.0, math.sqrt(ps - p0) - 0.5 * rate * k * t)
    return ps - root * root


@pytest.mark.parametrize("u,working", [(1e-8, 1), (-1e-8, 2)])
def test_cylinder_with_held_joint_fills_working_chamber_to_supply(fmu_dir, u, working):
    q = 1.396
    par = dict(p1_0=1e5, p2_0=1e5, p_supply=1.5e6, p_tank=1e5)
    with Single(build_fmu("HydraulicCylinder", None, fmu_dir), parameters=par, inputs={"q": q, "qd": 0.0}) as cyl:
        cyl.set({"u": u})
        s, _ = kin.cylinder_kinematics(q, (0.25, 0, 0), (0, 0, 0), (0.25, 0, 0), 0.395)
        vol = 8.06e-5 + 3.14e-4 * s if working == 1 else 7.28e-5 - 2.34e-4 * s
        rate, k = 1.3e9 / vol, 0.7 * abs(u) * math.sqrt(2 / 800)
        t_fill = 2 * math.sqrt(1.4e6) / (rate * k)
        h, worst, last = 1e-3, 0.0, 1e5
        for _ in range(int(1.5 * t_fill / h)):
            cyl.step(h)
            p = cyl.get(f"p{working}")
            assert p >= last - 1e-6  # fills monotonically
            last = p
            worst = max(worst, abs(p - _filling_time_pressure(1e5, 1.5e6, rate, k, cyl.time)))
        assert worst < 1.0  # Pa, against the closed form, through the sqrt singularity at p = p_supply
        assert abs(cyl.get(f"p{working}") - 1.5e6) < 1e-6 * 1.5e6
        assert cyl.get(f"p{3 - working}") == pytest.approx(1e5, abs=1e-9)  # draining chamber at tank
        n = cyl.get("N")
        assert n == pytest.approx(cyl.get("p1") * 3.14e-4 - cyl.get("p2") * 2.34e-4)
        assert cyl.get("Q") == pytest.approx(n * cyl.get("s_prime"), rel=1e-14)


def test_cylinder_outputs_follow_the_core(fmu_dir):
    a, L, b = (0.55, 0.0, 0.0), (0.8, 0.0, 0.0), (0.25, 0.0, 0.0)
    par = {"a[1]": a[0], "L[1]": L[0], "b[1]": b[0], "p1_0": 2e5, "p2_0": 3e5}
    with Single(build_fmu("HydraulicCylinder", None, fmu_dir), parameters=par) as cyl:
        for q in (-0.3, -0.524, -1.0):
            cyl.set({"q": q, "qd": 0.2, "u": 0.0})
            s, sp = kin.cylinder_kinematics(q, a, L, b, 0.395)
            assert cyl.get("s") == pytest.approx(s, rel=1e-14)
            assert cyl.get("s_prime") == pytest.approx(sp, rel=1e-14)
            assert cyl.get("sd") == pytest.approx(0.2 * sp, rel=1e-14)
            assert cyl.get("Q") == pytest.approx((2e5 * 3.14e-4 - 3e5 * 2.34e-4) * sp, rel=1e-13)


def test_cylinder_locked_chambers_follow_volume_change(fmu_dir):
    """With the valve closed each chamber obeys dp = -E F ds / V exactly over a held step."""
    with Single(build_fmu("HydraulicCylinder", None, fmu_dir), parameters={"p1_0": 5e5, "p2_0": 5e5},
                inputs={"q": 1.396, "qd": 0.1, "u": 0.0}) as cyl:
        sd, vol1, vol2 = cyl.get("sd", "vol1", "vol2")
        cyl.step(1e-4)
        assert cyl.get("p1") == pytest.approx(5e5 - 1.3e9 * 3.14e-4 * sd * 1e-4 / vol1, rel=1e-12)
        assert cyl.get("p2") == pytest.approx(5e5 + 1.3e9 * 2.34e-4 * sd * 1e-4 / vol2, rel=1e-12)


def test_cylinder_interface_stiffness_predicts_Q_across_a_step(fmu_dir):
    """dQ_dq with the valve closed: the change of Q over a small step, the joint moving by qd h, over qd h."""
    q0, qd, h = 1.396, 0.02, 1e-5
    with Single(build_fmu("HydraulicCylinder", None, fmu_dir), parameters={"p1_0": 6e5, "p2_0": 4e5},
                inputs={"q": q0, "qd": qd, "u": 0.0}) as cyl:
        k, q_start = cyl.get("dQ_dq", "Q")
        cyl.step(h)
        cyl.set({"q": q0 + qd * h})
        assert (cyl.get("Q") - q_start) / (qd * h) == pytest.approx(k, rel=1e-4)
        assert k < 0 and cyl.get("dQ_dqd") == 0.0  # a restoring spring; a closed valve does not damp


def test_cylinder_refuses_a_step_it_cannot_complete(fmu_dir):
    path = build_fmu("HydraulicCylinder", None, fmu_dir)
    with Single(path, inputs={"q": 1.396, "qd": 0.0, "u": 0.0}, name="G9") as cyl:
        p_before = cyl.get("p1")
        cyl.set({"q": 0.4})  # the piston chamber volume V1 + F1 s(0.4) is negative
        with pytest.raises(FMICallException) as info:
            cyl.step(1e-3)
        assert info.value.status == 3
        message = cyl.slave.last_error()
        assert "G9" in message and "t = 0" in message and "volume" in message and "q = 0.4 rad" in message
        status, (p1, q) = cyl.get_in_error("p1", "Q")  # in error: the last good values, with fmi2Error
        assert status == 3 and p1 == p_before and math.isfinite(q)


def test_inconsistent_initial_configuration_is_refused_at_initialization(fmu_dir):
    """A chamber volume that is not positive, or coinciding hinges, at the initial joint angle: the error
    comes from fmi2ExitInitializationMode, naming the cause, not from the first step."""
    path = build_fmu("HydraulicCylinder", None, fmu_dir)
    for values, cause in (({"V1": 1e-6}, "chamber volume is not positive"), ({"q": 0.0}, "hinges coincide")):
        log = []
        archive = FmuArchive(path)
        slave = FmuInstance(archive, "G7", log=log)
        try:
            slave.enter_initialization(0.0, None)
            slave.set_real(slave.vr(list(values)), list(values.values()))
            with pytest.raises(FMICallException) as info:
                slave.exit_initialization()
            assert info.value.status == 3
            assert "inconsistent initial configuration" in slave.last_error() and cause in slave.last_error()
        finally:
            slave.free()
            archive.close()


    with Single(path, inputs={"q": 1.396, "qd": 0.0, "u": 0.0}, name="G8") as cyl:
        cyl.set({"qd": float("nan")})
        with pytest.raises(FMICallException):
            cyl.step(1e-3)
        assert "qd" in cyl.slave.last_error() and "not finite" in cyl.slave.last_error()
        status, values = cyl.get_in_error("p1", "p2")
        assert status == 3 and all(math.isfinite(x) for x in values)


def test_mechanism_fmu_matches_scipy_on_the_core(fmu_dir):
    """A free 3-link chain with a constant torque: FMU steps against solve_ivp of eq. 7."""
    chain = dyn.Chain([(0, 0, 0), (0.8, 0, 0), (0.8, 0, 0)], [6.0] * 3, [(0.4, 0, 0)] * 3,
                      [((0.32, 0, 0), (0, 0.32, 0), (0, 0, 0.32))] * 3)
    q0, qd0, tau = [1.396, -0.524, -1.222], [0.3, -0.2, 0.5], [1.0, -2.0, 0.5]
    par = {f"q0[{k}]": q0[k - 1] for k in (1, 2, 3)} | {f"qd0[{k}]": qd0[k - 1] for k in (1, 2, 3)}
    with Single(build_fmu("Mechanism", 3, fmu_dir), parameters=par) as arm:
        arm.set({f"Q[{k}]": tau[k - 1] for k in (1, 2, 3)})
        for _ in range(200):
            arm.step(5e-3)
        got = arm.get(*[f"q[{k}]" for k in (1, 2, 3)], *[f"qd[{k}]" for k in (1, 2, 3)])
        energy = arm.get("E_kin")
    sol = solve_ivp(lambda t, y: list(y[3:]) + dyn.forward_dynamics(chain, list(y[:3]), list(y[3:]), tau),
                    (0, 1.0), q0 + qd0, method="DOP853", rtol=1e-12, atol=1e-12)
    assert np.max(np.abs(np.array(got) - sol.y[:, -1])) < 1e-8
    assert energy == pytest.approx(dyn.kinetic_energy(chain, list(sol.y[:3, -1]), list(sol.y[3:, -1])), rel=1e-8)


def test_valve_program_triangular_and_table(fmu_dir):
    path = build_fmu("ValveProgram", 3, fmu_dir)
    with Single(path, parameters={"U": 2e-6, "tau": 1.0}) as prog:
        seen = []
        for _ in range(12):
            prog.step(0.1)
            seen.append(prog.get("u[1]", "u[2]", "u[3]"))
        for i, (u1, u2, u3) in enumerate(seen):
            t = 0.1 * (i + 1)
            expect = 2e-6 * (2 * t if t <= 0.5 else max(0.0, 2 * (1 - t)))
            assert u1 == pytest.approx(expect, abs=1e-18) and u2 == pytest.approx(-expect, abs=1e-18)
            assert u3 == u2
    table = {"program": 2, "table_n": 3, "table_t[1]": 0.0, "table_t[2]": 1.0, "table_t[3]": 2.0,
             "table_u[1,1]": 0.0, "table_u[1,2]": 1e-6, "table_u[1,3]": 1e-6, "sign[1]": 1.0}
    with Single(path, parameters=table) as prog:
        for _ in range(15):
            prog.step(0.1)
        assert prog.get("u[1]") == pytest.approx(1e-6)
    with Single(path, parameters=table) as prog:
        for _ in range(5):
            prog.step(0.1)
        assert prog.get("u[1]") == pytest.approx(0.5e-6)


def test_fmu_reference_tables_are_the_declared_interfaces():
    """docs/fmus.md's tables are printed from hydrocosim.models (python -m hydrocosim.fmu_reference): they must
    not drift, and every registered model has one."""
    from conftest import ROOT
    from hydrocosim.fmu_reference import tables
    page = (ROOT / "docs" / "fmus.md").read_text()
    assert len(tables()) == 7
    for head, (ports, variables) in tables().items():
        assert head in page and ports in page and variables in page, head


def test_the_write_check_leaves_a_folder_another_process_filled_meanwhile(tmp_path, monkeypatch):
    """writable_folder removes the folders it made for its check; where another process has put a file in one
    meanwhile (a build sharing the folder), it leaves it and does not fail (it raised 'Directory not empty',
    one of four side-by-side builds failing now and then)."""
    import tempfile

    from hydrocosim import build
    folder = tmp_path / "shared" / "fmus"
    check = tempfile.NamedTemporaryFile

    def while_checking(*args, **kwargs):  # the other process writes its FMU into the folder just made
        (folder / "Other.fmu").write_bytes(b"FMU")
        return check(*args, **kwargs)
    monkeypatch.setattr(build.tempfile, "NamedTemporaryFile", while_checking)
    assert build.writable_folder(folder, "--fmu-dir") == folder
    assert (folder / "Other.fmu").read_bytes() == b"FMU"


def test_builds_side_by_side_into_one_folder_all_succeed(tmp_path):
    """Four processes building the same FMU into one empty folder at once (two `hydrocosim run`s sharing
    build/fmus): each ends with a whole FMU, none with another's half-written file (before the fix two of four
    failed, renaming a partial file another process had already moved)."""
    import subprocess
    import sys
    import zipfile
    script = ("import sys, zipfile; from hydrocosim.build import build_fmu; "
              "p = build_fmu('ValveProgram', 3, sys.argv[1], force=True); "
              "assert zipfile.ZipFile(p).testzip() is None")
    jobs = [subprocess.Popen([sys.executable, "-c", script, str(tmp_path / "fmus")], stderr=subprocess.PIPE,
                             text=True) for _ in range(4)]
    said = [job.communicate()[1] for job in jobs]
    assert [job.returncode for job in jobs] == [0] * 4, said
    with zipfile.ZipFile(tmp_path / "fmus" / "ValveProgram3.fmu") as fmu:
        assert fmu.testzip() is None and "modelDescription.xml" in fmu.namelist()
    assert not [p.name for p in (tmp_path / "fmus").iterdir() if p.name.endswith(".part")]
