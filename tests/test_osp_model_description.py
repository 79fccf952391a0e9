"""OSP-IS 1.0.1 port descriptions (<modelName>_OspModelDescription.xml) of every FMU the shipped scenarios
build, checked against the FMU's own modelDescription.xml; the OSP export connected by those groups runs in
libcosim bit for bit as the export connected variable by variable; libcosim's ECCO runs the seed's ECCO export."""
import os
import stat
import sys
from xml.etree import ElementTree

import numpy as np
import pytest

from conftest import ROOT, SEED
from hydrocosim.build import build_fmu
from hydrocosim.models import MODELS
from hydrocosim.osp_model_description import NAMESPACE, SCHEMA_ORDER, ports_from_osp
from hydrocosim.scenario import _fmu_variables, load_scenario, required_fmus

SHIPPED = sorted((ROOT / "scenarios").glob("*.toml"))
REQUIRED = sorted({ms for p in SHIPPED for ms in required_fmus(load_scenario(p))}, key=lambda ms: (ms[0], ms[1] or 0))
NS = "{" + NAMESPACE + "}"
# each power port's group: its effort's and its flow's group, in the schema's order
POWER = {"AngularMechanicalPort": ("Torque", "AngularVelocity"), "HydraulicPort": ("Pressure", "VolumeFlowRate")}


def problems(osp_path, fmu_path):
    """What is wrong with an OSP-IS model description of an FMU: [] if nothing."""
    out = []
    try:
        root = ElementTree.parse(osp_path).getroot()
    except ElementTree.ParseError as error:
        return [f"not XML: {error}"]
    variables, model_name = _fmu_variables(fmu_path)
    if osp_path.name != f"{model_name}_OspModelDescription.xml":
        out.append(f"named {osp_path.name}, not after the modelName {model_name}")
    if root.tag != f"{NS}OspModelDescription" or root.get("version") != "1.0":
        out.append(f"root {root.tag} version {root.get('version')}")
    children = [c.tag.removeprefix(NS) for c in root]
    if children != ["UnitDefinitions", "VariableGroups"]:
        out.append(f"children {children}, not UnitDefinitions then VariableGroups")
    defined = {u.get("name") for u in root.iter(f"{NS}Unit")}
    groups = list(root.find(f"{NS}VariableGroups") or [])
    kinds = [g.tag.removeprefix(NS) for g in groups]
    if any(k not in SCHEMA_ORDER for k in kinds):
        out.append(f"group types not in the schema: {sorted(set(kinds) - set(SCHEMA_ORDER))}")
    elif [SCHEMA_ORDER.index(k) for k in kinds] != sorted(SCHEMA_ORDER.index(k) for k in kinds):
        out.append(f"groups not in the schema's order: {kinds}")
    names = [g.get("name") for g in root.iter() if g.tag.removeprefix(NS) in SCHEMA_ORDER]
    if len(names) != len(set(names)) or not all(names):
        out.append(f"group names not unique: {names}")
    for var in root.iter(f"{NS}Variable"):
        ref, unit = var.get("ref"), var.get("unit")
        if ref not in variables:
            out.append(f"ref {ref!r} is not a variable of the FMU")
        elif unit != (variables[ref].unit or None):
            out.append(f"{ref}: unit {unit!r}, the FMU's is {variables[ref].unit!r}")
        elif unit is not None and unit not in defined:
            out.append(f"{ref}: unit {unit!r} not in UnitDefinitions")
    for group in groups:
        kind = group.tag.removeprefix(NS)
        if kind not in POWER:
            continue
        inner = [g.tag.removeprefix(NS) for g in group]
        if tuple(inner) != POWER[kind]:
            out.append(f"{kind} {group.get('name')}: holds {inner}, not {list(POWER[kind])}")
            continue
        refs = [[v.get("ref") for v in g.iter(f"{NS}Variable")] for g in group]
        if any(len(r) != 1 or r[0] not in variables for r in refs):
            out.append(f"{kind} {group.get('name')}: each inner group must hold one variable of the FMU, has {refs}")
            continue
        causalities = sorted(variables[r[0]].causality for r in refs)
        if causalities != ["input", "output"]:
            out.append(f"{kind} {group.get('name')}: effort and flow are {causalities}, not one input and one output")
    return out


@pytest.fixture(scope="module")
def described(fmu_dir):
    """{(model, size): FMU} of every FMU the shipped scenarios build, each with its description beside it."""
    return {ms: build_fmu(ms[0], ms[1], out_dir=fmu_dir) for ms in REQUIRED}


def description_of(fmu):
    """The OSP-IS file beside an FMU, named after its modelName."""
    return fmu.with_name(f"{_fmu_variables(fmu)[1]}_OspModelDescription.xml")


@pytest.mark.parametrize("model_size", REQUIRED, ids=lambda ms: f"{ms[0]}{ms[1] or ''}")
def test_every_fmu_has_a_valid_osp_is_file_with_the_models_ports(described, model_size):
    fmu = described[model_size]
    osp = description_of(fmu)
    assert osp.is_file(), f"no {osp.name} beside {fmu}"
    assert problems(osp, fmu) == []
    variables, _ = _fmu_variables(fmu)
    declared = MODELS[model_size[0]].ports(model_size[1])
    assert declared, "every shipped model declares ports"
    read = ports_from_osp(osp, variables)
    assert len(read) == len(declared)
    assert ({p.name: (p.kind, p.side, dict(p.roles)) for p in read}
            == {p.name: (p.kind, p.side, dict(p.roles)) for p in declared})  # a port's roles in any order
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(osp.stat().st_mode) == 0o666 & ~umask == stat.S_IMODE(fmu.stat().st_mode) & 0o666
    assert not [p.name for p in osp.parent.iterdir() if p.name.startswith(f".{osp.name}")]  # no partial file left


def test_the_checker_fails_on_wrong_files(described, tmp_path):
    """Each mutation of a good file is one fault the checker must name."""
    fmu = described[("HydraulicCylinder", None)]
    text = description_of(fmu).read_text()
    assert problems(description_of(fmu), fmu) == []

    def check(mutated, expected):
        path = tmp_path / description_of(fmu).name
        path.write_text(mutated)
        found = problems(path, fmu)
        assert any(expected in p for p in found), (expected, found)

    # the AngularDisplacement group moved after the HydraulicPort: the schema's order broken
    root = ElementTree.fromstring(text)
    groups = root.find(f"{NS}VariableGroups")
    angle = groups.find(f"{NS}AngularDisplacement")
    groups.remove(angle)
    groups.append(angle)
    check(ElementTree.tostring(root, encoding="unicode"), "not in the schema's order")
    # the torque and rate groups swapped inside the port
    check(text.replace("<Torque name=\"rod.torque\">", "<X>").replace("<AngularVelocity name=\"rod.rate\">",
                                                                      "<Torque name=\"rod.torque\">")
          .replace("<X>", "<AngularVelocity name=\"rod.rate\">").replace("</Torque>", "</X>")
          .replace("</AngularVelocity>", "</Torque>").replace("</X>", "</AngularVelocity>"), "not ['Torque'")
    # an output (the stiffness) as the port's flow: effort and flow both outputs
    check(text.replace('ref="qd" unit="rad/s"', 'ref="dQ_dq" unit="N.m/rad"'), "not one input and one output")
    check(text.replace('ref="Q" unit="N.m"', 'ref="Q" unit="kN.m"'), "the FMU's is 'N.m'")
    check(text.replace('ref="Q" unit="N.m"', 'ref="Q_rod" unit="N.m"'), "not a variable of the FMU")
    check(text.replace("<UnitDefinitions>", "<VariableGroups/><UnitDefinitions>", 1), "not UnitDefinitions then")
    check(text.replace(NAMESPACE, NAMESPACE.replace("1.0.1", "1.0.0")), "root")
    check(text.replace('<Unit name="rad/s">', '<Unit name="rad/min">'), "not in UnitDefinitions")


# ---------------------------------------------------------------------------------------------- in libcosim

@pytest.fixture
def libcosim(monkeypatch):
    """libcosimpy at its error log level; hosts that load pythonfmu FMUs leave the FMUs' resources on sys.path."""
    pytest.importorskip("libcosimpy")
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    log_output_level(CosimLogLevel.ERROR)
    monkeypatch.setattr(sys, "path", list(sys.path))


def export(capsys, *args):
    from hydrocosim.cli import main
    assert main(["export", *map(str, args)]) == 0
    return capsys.readouterr().out


def every_real(execution, steps):
    """Every real variable of every simulator after each of `steps` steps: {simulator: array (steps, its reals)},
    and {simulator: {variable: column}}."""
    from libcosimpy.CosimObserver import CosimObserver
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    reals = {info.name.decode(): (info.index, [v for v in execution.slave_variables(info.index) if v.type == 0])
             for info in execution.slave_infos()}
    rows = {name: [] for name in reals}
    for k in range(steps):
        assert execution.step(), f"libcosim could not complete step {k + 1}"
        for name, (index, variables) in reals.items():
            rows[name].append(observer.last_real_values(index, [v.reference for v in variables]))
    columns = {name: {v.name.decode(): c for c, v in enumerate(variables)} for name, (_, variables) in reals.items()}
    return {name: np.array(r) for name, r in rows.items()}, columns


def test_group_connected_osp_export_runs_bit_identical_to_the_variable_connected_one(tmp_path, fmu_dir, libcosim,
                                                                                    capsys):
    from libcosimpy.CosimExecution import CosimExecution
    groups, variables = tmp_path / "groups", tmp_path / "variables"
    export(capsys, "osp", SEED, "--out", groups, "--stop", 0.5, "--fmu-dir", fmu_dir)
    export(capsys, "osp", SEED, "--out", variables, "--stop", 0.5, "--variable-connections", "--fmu-dir", fmu_dir)
    by_groups = ElementTree.parse(groups / "OspSystemStructure.xml").getroot()
    by_variables = ElementTree.parse(variables / "OspSystemStructure.xml").getroot()
    # each of the 3 bonds one VariableGroupConnection of its ports, for its 2 connections; the other 21 as they are
    assert len([c for c in by_groups.iter() if c.tag.endswith("}VariableGroupConnection")]) == 3
    assert len([c for c in by_groups.iter() if c.tag.endswith("}VariableConnection")]) == 12 + 15 - 3 * 2
    assert len([c for c in by_variables.iter() if c.tag.endswith("}VariableGroupConnection")]) == 0
    assert len([c for c in by_variables.iter() if c.tag.endswith("}VariableConnection")]) == 12 + 15
    for name in ("HydraulicCylinder", "Mechanism3", "ValveProgram3"):
        assert (groups / f"{name}_OspModelDescription.xml").is_file(), name
    a, columns = every_real(CosimExecution.from_osp_config_file(str(groups / "OspSystemStructure.xml")), 500)
    b, columns_b = every_real(CosimExecution.from_osp_config_file(str(variables / "OspSystemStructure.xml")), 500)
    assert columns == columns_b and set(a) == {"arm", "G1", "G2", "G3", "program"}
    for name in a:
        assert a[name].shape == b[name].shape == (500, len(columns[name])), name
        assert np.isfinite(a[name]).all(), name
        assert (a[name] == b[name]).all(), f"{name}: {int(np.sum(a[name] != b[name]))} of {a[name].size} values differ"
    q1 = a["arm"][:, columns["arm"]["q[1]"]]
    assert abs(q1[-1] - q1[0]) > 1e-2  # it moved
    # the bond is connected: arm's input in a step is G1's output after the step before
    assert (a["arm"][1:, columns["arm"]["Q[1]"]] == a["G1"][:-1, columns["G1"]["Q"]]).all()


# ECCO at its default parameters on the seed over 0-0.2 s: measured in this test, see docs/exports.md
ECCO_ERROR = 2e-4  # rad against the reference; measured 5.6e-5 (539 steps of 0.24 to 1 ms)


def test_ecco_export_runs_in_libcosim_and_adapts_its_step(tmp_path, fmu_dir, libcosim, capsys):
    from hydrocosim.libcosim_ecco import ecco_execution, record
    from hydrocosim.reference import solve_reference
    out = tmp_path / "ecco"
    note = export(capsys, "osp", SEED, "--out", out, "--algorithm", "ecco", "--fmu-dir", fmu_dir)
    assert "runs ECCO" in note and "3 power bond(s)" in note
    root = ElementTree.parse(out / "OspSystemStructure.xml").getroot()
    assert root.find("{*}Algorithm").text == "ecco" and root.find("{*}EccoConfiguration") is not None
    run = ecco_execution(out / "OspSystemStructure.xml")
    assert run.bonds == 3
    joints = ["arm.q[1]", "arm.q[2]", "arm.q[3]"]
    got = record(run.execution, run.simulators, joints, 0.2)
    steps = np.diff(np.concatenate([[0.0], got["time"]]))
    assert got["time"][-1] >= 0.2 - 1e-12
    assert all(np.isfinite(got[j]).all() for j in joints)
    base = load_scenario(SEED).settings.step
    assert np.ptp(steps) > 0.1 * base and len(steps) != round(0.2 / base), (len(steps), steps.min(), steps.max())
    within = got["time"] <= 0.2 + 1e-12  # ECCO's last step may end past 0.2 s, where the reference is not solved
    assert within.sum() >= len(steps) - 1
    reference = solve_reference(load_scenario(SEED, stop_time=0.2), rtol=1e-9, times=got["time"][within])
    error = max(float(np.max(np.abs(got[j][within] - reference[j]))) for j in joints)
    print(f"libcosim ECCO, seed, 0.2 s: {len(steps)} steps of {steps.min():.3g} to {steps.max():.3g} s, "
          f"{error:.3g} rad from the reference")
    assert abs(got["arm.q[1]"][-1] - got["arm.q[1]"][0]) > 1e-3  # it moved
    assert error < ECCO_ERROR, error


# ---------------------------------------------------------------------------------------------- the command line

@pytest.mark.parametrize("flags, says", [
    (["--algorithm", "ecco", "--ecco", "gain=1"], "--ecco gain: not an ECCO parameter; allowed: safety_factor, "),
    (["--algorithm", "ecco", "--ecco", "p_gain"], "--ecco p_gain: give NAME=VALUE with a number, NAME one of "),
    (["--algorithm", "ecco", "--ecco", "p_gain=fast"], "--ecco p_gain=fast: give NAME=VALUE with a number"),
    (["--algorithm", "ecco", "--ecco", "step_size=-1e-3"], "--ecco step_size=-0.001: must be a positive number"),
    (["--algorithm", "ecco", "--ecco", "min_step_size=0.01"], "--ecco: min_step_size <= step_size <= max_step_size"),
    (["--algorithm", "ecco", "--ecco", "max_change_rate=0.5"], "--ecco: min_change_rate <= 1 <= max_change_rate"),
    (["--ecco", "p_gain=0.3"], "--ecco: ECCO's parameters, for --algorithm ecco only"),
])
def test_bad_ecco_options_exit_2_naming_the_option(tmp_path, fmu_dir, capsys, flags, says):
    from hydrocosim.cli import main
    out = tmp_path / "osp"
    assert main(["export", "osp", str(SEED), "--out", str(out), "--fmu-dir", str(fmu_dir), *flags]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"hydrocosim: error: {says}") and err.count("\n") == 1, err
    assert "Traceback" not in err and not out.exists()


@pytest.mark.parametrize("target, flags", [("ssp", ["--algorithm", "ecco"]), ("container", ["--variable-connections"]),
                                           ("ssp", ["--ecco", "p_gain=0.3"])])
def test_osp_options_are_refused_for_other_targets(tmp_path, fmu_dir, capsys, target, flags):
    from hydrocosim.cli import main
    out = tmp_path / f"x.{'ssp' if target == 'ssp' else 'fmu'}"
    assert main(["export", target, str(SEED), "--out", str(out), "--fmu-dir", str(fmu_dir), *flags]) == 2
    err = capsys.readouterr().err
    assert err.startswith("hydrocosim: error: --algorithm, --ecco, --variable-connections: options of an osp "
                          f"export, not of {target}") and not out.exists(), err


def test_ecco_needs_a_power_bond_and_takes_its_parameters(tmp_path, fmu_dir, capsys):
    from hydrocosim.cli import main
    bench = ROOT / "scenarios" / "cylinder_bench.toml"  # one cylinder on a held joint: no bond
    assert main(["export", "osp", str(bench), "--out", str(tmp_path / "b"), "--algorithm", "ecco",
                 "--fmu-dir", str(fmu_dir)]) == 2
    assert "--algorithm ecco: the scenario has no power bond" in capsys.readouterr().err
    with pytest.raises(SystemExit) as bad:
        main(["export", "osp", str(SEED), "--out", str(tmp_path / "c"), "--algorithm", "adaptive"])
    assert bad.value.code == 2 and "argument --algorithm: invalid choice: 'adaptive'" in capsys.readouterr().err
    export(capsys, "osp", SEED, "--out", tmp_path / "e", "--algorithm", "ecco", "--ecco", "step_size=5e-4",
           "--ecco", "rel_tolerance=1e-4", "--fmu-dir", fmu_dir)
    config = ElementTree.parse(tmp_path / "e" / "OspSystemStructure.xml").getroot().find("{*}EccoConfiguration")
    values = {e.tag.split("}")[-1]: float(e.text) for e in config}
    h = load_scenario(SEED).settings.step
    assert values == {"SafetyFactor": 0.99, "StepSize": 5e-4, "MinimumStepSize": 0.01 * h, "MaximumStepSize": 10 * h,
                      "MinimumChangeRate": 0.2, "MaximumChangeRate": 1.5, "ProportionalGain": 0.2,
                      "IntegralGain": 0.15, "RelativeTolerance": 1e-4, "AbsoluteTolerance": 1e-6}
