"""An FMU this project did not build joins the bonds, the exported interface models, the stiffness check and the
energy residual once its ports are known: from a scenario's ports table or from an OSP-IS model description
beside it. The FMU here is this project's cylinder exported "by another tool": the same binary and code, every
port variable under another name in its modelDescription.xml (value references unchanged), another model name."""
import re
import zipfile

import numpy as np
import pytest

from conftest import SEED
from hydrocosim.cli import main
from hydrocosim.export import interface_connections
from hydrocosim.master import co_simulate
from hydrocosim.master.stiffness import bonds_of
from hydrocosim.master.topology import bonds, power_bonds, start_values
from hydrocosim.scenario import load_scenario

RENAMED = {"q": "theta", "qd": "omega", "Q": "tau", "u": "opening", "dQ_dq": "dtau_dtheta", "dQ_dqd": "dtau_domega",
           "dQ_dt": "dtau_dt", "Minv": "joint_compliance", "qdd_free": "alpha_free"}
PORTS_TABLE = """
[instances.G1.ports.rod]
kind = "rotational flange"
torque = "tau"
rate = "omega"
angle = "theta"
stiffness = "dtau_dtheta"
damping = "dtau_domega"
torque_rate = "dtau_dt"
compliance = "joint_compliance"
free_acceleration = "alpha_free"
[instances.G1.ports.valve]
kind = "signal"
opening = "opening"
"""
OSP = """<?xml version="1.0" encoding="utf-8"?>
<OspModelDescription xmlns="https://open-simulation-platform.com/OspModelDescription/1.0.1" version="1.0.1">
  <VariableGroups>
    <AngularMechanicalPort name="rod">
      <Torque name="rod.torque"><Variable ref="tau" unit="N.m"/></Torque>
      <AngularVelocity name="rod.rate"><Variable ref="omega" unit="rad/s"/></AngularVelocity>
    </AngularMechanicalPort>
    <AngularDisplacement name="rod.angle"><Variable ref="theta" unit="rad"/></AngularDisplacement>
    <Generic name="rod.stiffness"><Variable ref="dtau_dtheta"/></Generic>
    <Generic name="rod.damping"><Variable ref="dtau_domega"/></Generic>
    <Generic name="rod.torque_rate"><Variable ref="dtau_dt"/></Generic>
    <Generic name="rod.compliance"><Variable ref="joint_compliance"/></Generic>
    <Generic name="rod.free_acceleration"><Variable ref="alpha_free"/></Generic>
  </VariableGroups>
</OspModelDescription>
"""


def renamed_fmu(fmu_dir, folder):
    """The built HydraulicCylinder.fmu with its port variables renamed and the model name OtherCylinder."""
    source, target = fmu_dir / "HydraulicCylinder.fmu", folder / "OtherCylinder.fmu"
    with zipfile.ZipFile(source) as old, zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as new:
        for info in old.infolist():
            data = old.read(info)
            if info.filename == "modelDescription.xml":
                text = data.decode()
                for a, b in RENAMED.items():
                    text = text.replace(f'name="{a}"', f'name="{b}"')
                data = re.sub(r'modelName="[^"]*"', 'modelName="OtherCylinder"', text, count=1).encode()
            new.writestr(info, data)
    return target


def external_seed(tmp_path, fmu_dir, ports="table"):
    """The seed with G1 the renamed FMU, its ports from a table or from an OSP-IS file beside it."""
    fmu = renamed_fmu(fmu_dir, tmp_path)
    if ports == "osp":
        (tmp_path / "OtherCylinder_OspModelDescription.xml").write_text(OSP)
    text = SEED.read_text().replace('[instances.G1]\nmodel = "HydraulicCylinder"',
                                    f'[instances.G1]\nfmu = "{fmu.name}"')
    text = text.replace('["program.channel[1]", "G1.valve"]', '["program.u[1]", "G1.opening"]') if ports == "osp" \
        else text
    text += "\n[instances.G1.inputs]\np_s = 0.0\np_LS_max = 0.0\n" + (PORTS_TABLE if ports == "table" else "")
    path = tmp_path / "seed_external.toml"
    path.write_text(text)
    return path


def rename(text):
    for a, b in RENAMED.items():
        text = re.sub(rf"\bG1\.{re.escape(a)}\b", f"G1.{b}", text)
    return text


@pytest.mark.parametrize("ports", ["table", "osp"])
def test_a_renamed_cylinder_fmu_bonds_exports_and_balances_as_the_built_in_one(tmp_path, fmu_dir, ports):
    own, other = load_scenario(SEED), load_scenario(external_seed(tmp_path, fmu_dir, ports))
    assert other.instances["G1"].model is None and [p.name for p in other.instances["G1"].ports][0] == "rod"
    assert power_bonds(other) == power_bonds(own) and start_values(other) == start_values(own) == []
    assert [rename(str(other.connections[b.effort])) for b in bonds(other)] == \
        [rename(str(own.connections[b.effort])) for b in bonds(own)]
    assert [str(c) for c in interface_connections(other)] == [rename(str(c)) for c in interface_connections(own)]
    assert [(b.name, b.reads) for b in bonds_of(other)][1:] == [(b.name, b.reads) for b in bonds_of(own)][1:]
    assert bonds_of(other)[0].reads["K"] == ("G1", "dtau_dtheta")
    # the same physics: the same joint angles and the same energy residual at the power bonds, to the bit
    a, b = co_simulate(own, fmu_dir=fmu_dir), co_simulate(other, fmu_dir=fmu_dir)
    for k in (1, 2, 3):
        assert np.array_equal(a[f"arm.q[{k}]"], b[f"arm.q[{k}]"])
    assert a.stats["energy_residual"] == b.stats["energy_residual"] != 0.0
    assert b.stats["stiffness"]["bonds"]["G1.tau -> arm.Q[1]"] == a.stats["stiffness"]["bonds"]["G1.Q -> arm.Q[1]"]


def test_the_external_cylinder_takes_the_interface_models_of_an_export(tmp_path, fmu_dir, capsys):
    path = external_seed(tmp_path, fmu_dir)
    assert main(["export", "osp", str(path), "--out", str(tmp_path / "osp"), "--fmu-dir", str(fmu_dir)]) == 0
    out = capsys.readouterr().out
    assert "interface models connected across 3 cylinder-joint bond(s) (15 connections" in out, out
    xml = (tmp_path / "osp" / "OspSystemStructure.xml").read_text()
    for var in ("dtau_dtheta", "dtau_domega", "dtau_dt", "joint_compliance", "alpha_free"):
        assert f'name="{var}"' in xml


BAD_PORTS = [
    ('kind = "rotational flange"\ntorque = "no_such"', "instances.G1.ports", "the FMU has no variable 'no_such'"),
    ('kind = "gearbox"\ntorque = "tau"', "instances.G1.ports", "rod.kind: must be one of"),
    ('kind = "rotational flange"\nside = "flow"\ntorque = "tau"', "instances.G1.ports", "the effort side"),
    ('kind = "rotational flange"\ntorque = "tau"\nvoltage = "omega"', "instances.G1.ports", "has no role 'voltage'"),
]


@pytest.mark.parametrize("table,key,said", BAD_PORTS)
def test_a_ports_table_that_does_not_fit_the_fmu_is_refused(tmp_path, fmu_dir, capsys, table, key, said):
    path = external_seed(tmp_path, fmu_dir)
    text = path.read_text()
    start = text.index("[instances.G1.ports.rod]\n") + len("[instances.G1.ports.rod]\n")
    end = text.index("[instances.G1.ports.valve]")
    path.write_text(text[:start] + table + "\n" + text[end:])
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--fmu-dir", str(fmu_dir), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert key in err and said in err and len(err.strip().splitlines()) == 1, err


PORT_LINES = [
    ('["G1.rod", "program.channel[1]"]', "is a rotational flange, program.channel[1] a signal"),
    ('["G1.rod", "G2.rod"]', "are both the effort side of a rotational flange"),
    ('["G1.rod", "arm.nothing"]', "Mechanism3 has no port 'nothing'"),
    ('["G1.rod", "arm.joint[1]", "models"]', "third element may only be 'interface models'"),
]


@pytest.mark.parametrize("line,said", PORT_LINES)
def test_a_port_line_that_joins_no_bond_is_refused_naming_both_ports(tmp_path, capsys, line, said):
    text = SEED.read_text().replace('["G1.rod", "arm.joint[1]"]', line)
    path = tmp_path / "seed.toml"
    path.write_text(text)
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "connections[0]" in err and said in err and len(err.strip().splitlines()) == 1, err


def test_a_port_line_is_the_variable_connections_it_stands_for(tmp_path):
    """The seed's port lines and the same connections written variable by variable load to the same scenario."""
    lines = SEED.read_text()
    variables = lines
    for k in (1, 2, 3):
        variables = variables.replace(f'["G{k}.rod", "arm.joint[{k}]"]',
                                      f'["arm.q[{k}]", "G{k}.q"], ["arm.qd[{k}]", "G{k}.qd"], ["G{k}.Q", "arm.Q[{k}]"]')
        variables = variables.replace(f'["program.channel[{k}]", "G{k}.valve"]', f'["program.u[{k}]", "G{k}.u"]')
    path = tmp_path / "variables.toml"
    path.write_text(variables)
    assert [str(c) for c in load_scenario(path).connections] == [str(c) for c in load_scenario(SEED).connections]
