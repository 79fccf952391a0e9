"""Mutation suite: every shipped scenario, mutated in each of the ways a hand-edited file goes wrong, is
refused by `hydrocosim run` with one message naming the file and the key, exit code 2, no traceback and
no results written."""
import re

import pytest

from conftest import ROOT, variable_lines
from hydrocosim.cli import main
from hydrocosim.scenario import load_scenario

SCENARIOS = sorted((ROOT / "scenarios").glob("*.toml"))


def first_connection(text):
    return re.search(r'\["([^"]+)", "([^"]+)"\]', text)


def cylinder_of(path):
    """The first actuator of the scenario: an instance whose port gives a bond its effort (a cylinder, a motor)."""
    sc = load_scenario(path)
    return next(i.name for i in sc.instances.values() if any(p.side == "effort" for p in i.ports))


def add_parameter(text, cyl, line):
    """The line added to the cylinder's parameters table (created if the scenario has none)."""
    head = f"[instances.{cyl}.parameters]\n"
    if head in text:
        return text.replace(head, head + line + "\n", 1)
    return text + "\n" + head + line + "\n"


def mutate(kind, text, path):
    """(mutated text, a key or phrase the message must contain)."""
    cyl = cylinder_of(path)
    conn = first_connection(text)
    src, dst = conn.group(1), conn.group(2)
    if kind == "misspelt top key":
        return text.replace("[simulation]", "[simulaton]", 1), "simulaton"
    if kind == "misspelt parameter":
        return add_parameter(text, cyl, "p_suply = 1.0e6"), "p_suply"
    if kind == "wrong type":
        return re.sub(r"stop_time = [0-9.e+-]+", 'stop_time = "four"', text, count=1), "simulation.stop_time"
    if kind == "out of range":
        return re.sub(r"\nstep = [0-9.e+-]+", "\nstep = -1e-3", text, count=1), "simulation.step"
    if kind == "non-physical value":
        return add_parameter(text, cyl, "V_dead = -1.0"), f"instances.{cyl}.parameters.V_dead"
    if kind == "missing FMU file":
        return text + '\n[instances.extra]\nfmu = "no_such_unit.fmu"\n', "no_such_unit.fmu"
    if kind == "output to output":  # the first connection led into an output instead
        return text.replace(conn.group(0), f'["{src}", "{cyl}.Q"]', 1), "not an input"
    if kind == "input connected twice":
        return text.replace(conn.group(0), f"{conn.group(0)}, {conn.group(0)}", 1), "already connected"
    if kind == "unconnected input":
        return text.replace(conn.group(0) + ",", "", 1).replace(conn.group(0), "", 1), \
            f"input {dst.split('.', 1)[1]} is neither connected"
    if kind == "unit mismatch":  # a pressure into the first connection's input (an angle or an opening)
        return text.replace(conn.group(0), f'["{cyl}.p1", "{dst}"]', 1), "unit mismatch"
    raise ValueError(kind)


KINDS = ["misspelt top key", "misspelt parameter", "wrong type", "out of range", "non-physical value",
         "missing FMU file", "output to output", "input connected twice", "unconnected input", "unit mismatch"]


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("scenario", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_mutated_scenario_is_refused(tmp_path, capsys, scenario, kind):
    text = variable_lines(scenario)  # a hand-edited file's connections are variable by variable
    mutated, needle = mutate(kind, text, scenario)
    assert mutated != text
    path = tmp_path / scenario.name
    path.write_text(mutated)
    out = tmp_path / "out"
    code = main(["run", str(path), "--out", str(out), "--no-progress", "--no-plots", "--fmu-dir",
                 str(tmp_path / "fmus")])
    err = capsys.readouterr().err
    assert code == 2, err
    assert str(path) in err and needle in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not out.exists()


@pytest.mark.parametrize("scenario", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_every_shipped_scenario_loads_unmutated(scenario):
    """The refusals above are the mutations': each scenario as shipped loads, with every input fed."""
    sc = load_scenario(scenario)
    assert sc.instances and sc.connections and sc.record
