"""Bad scenario input stops before simulating: one message naming file and key, exit code 2."""
import json
import math
import subprocess
import sys

import pytest

from hydrocosim.cli import main

G1_F1 = "F1 = 3.14e-4\nF2 = 2.34e-4\nV1 = 8.06e-5\nV2 = 7.28e-5\nmu = 0.7\nE = 1.3e9\nrho = 800.0"

# (id, old text, new text, a fragment the message must contain)
MUTATIONS = [
    ("unknown-top-key", "[simulation]", "colour = 1\n[simulation]", "colour"),
    ("unknown-sim-key", "stop_time = 4.0", "stop_time = 4.0\nstoptime = 4.0", "simulation.stoptime"),
    ("unknown-instance-key", 'model = "Mechanism"', 'model = "Mechanism"\nmass = 3', "instances.arm.mass"),
    ("unknown-parameter", "d = 0.395\nF1", "diameter = 0.395\nF1", "instances.G1.parameters.diameter"),
    ("unknown-model", 'model = "Mechanism"', 'model = "Mechanismus"', "instances.arm.model"),
    ("missing-fmu", 'model = "ValveProgram"\nchannels = 3', 'fmu = "missing/ValveProgram3.fmu"',
     "instances.program.fmu"),
    ("wrong-type", "d = 0.395\nF1", 'd = "long"\nF1', "instances.G1.parameters.d"),
    ("nan", "d = 0.395\nF1", "d = nan\nF1", "instances.G1.parameters.d"),
    ("inf", "E = 1.3e9", "E = inf", "instances.G1.parameters.E"),
    ("negative-area", "F1 = 3.14e-4", "F1 = -3.14e-4", "instances.G1.parameters.F1"),
    ("zero-volume", "V2 = 7.28e-5", "V2 = 0.0", "instances.G1.parameters.V2"),
    ("zero-bulk-modulus", "E = 1.3e9", "E = 0.0", "instances.G1.parameters.E"),
    ("negative-density", "rho = 800.0", "rho = -800.0", "instances.G1.parameters.rho"),
    ("zero-d", "d = 0.395\nF1", "d = 0.0\nF1", "instances.G1.parameters.d"),
    ("mu-above-one", "mu = 0.7", "mu = 1.5", "instances.G1.parameters.mu"),
    ("mu-zero", "mu = 0.7", "mu = 0.0", "instances.G1.parameters.mu"),
    ("volume-nonpositive-at-start", "V1 = 8.06e-5", "V1 = 1.0e-6", "instances.G1.parameters"),
    ("stop-time-zero", "stop_time = 4.0", "stop_time = 0.0", "simulation.stop_time"),
    ("step-negative", "step = 1e-3", "step = -1e-3", "simulation.step"),
    ("step-above-stop", "step = 1e-3", "step = 10.0", "simulation.step"),
    ("step-string", "step = 1e-3", 'step = "fast"', "simulation.step"),
    ("bad-algorithm", 'algorithm = "gauss-seidel"', 'algorithm = "newton"', "simulation.algorithm"),
    ("bad-extrapolation", "extrapolation = 2", "extrapolation = 3", "simulation.extrapolation"),
    ("unconnected-input", '["program.u[3]", "G3.u"],', "", "G3"),
    ("output-to-output", '["G1.Q", "arm.Q[1]"]', '["G1.Q", "arm.q[1]"]', "connections[2]"),
    ("input-connected-twice", '["program.u[3]", "G3.u"],', '["program.u[3]", "G3.u"], ["program.u[2]", "G3.u"],',
     "already connected"),
    ("unit-mismatch", '["arm.qd[1]", "G1.qd"]', '["arm.q[1]", "G1.qd"]', "unit"),
    ("unknown-instance-in-connection", '["arm.q[1]", "G1.q"]', '["arm.q[1]", "G7.q"]', "G7"),
    ("unknown-variable-in-connection", '["arm.q[1]", "G1.q"]', '["arm.q[9]", "G1.q"]', "q[9]"),
    ("bad-links", "links = 3", "links = 0", "instances.arm.links"),
    ("order-incomplete", 'order = ["program", "G1", "G2", "G3", "arm"]', 'order = ["program", "G1"]',
     "simulation.order"),
    ("mass-negative", "m = [6.0, 6.0, 6.0]", "m = [6.0, -6.0, 6.0]", "instances.arm.parameters.m[2]"),
    ("not-toml", "[simulation]", "[simulation", "TOML"),
]


def mutate(path, old, new):
    text = path.read_text()
    assert old in text, old
    path.write_text(text.replace(old, new, 1))


@pytest.mark.parametrize("case", MUTATIONS, ids=[m[0] for m in MUTATIONS])
def test_bad_scenario_is_refused_before_simulating(seed_variables, tmp_path, capsys, case):
    _, old, new, fragment = case
    mutate(seed_variables, old, new)
    out = tmp_path / "out"
    code = main(["run", str(seed_variables), "--out", str(out), "--no-progress", "--fmu-dir", str(tmp_path / "fmus")])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and "Traceback" not in err
    assert str(seed_variables) in err and fragment in err, err
    assert not out.exists() or not any(out.iterdir())


def test_algebraic_loop_is_refused():
    """Feedthrough outputs feeding each other's inputs form an algebraic loop (built-in FMUs have none
    with matching units, so the graph is made by hand)."""
    from pathlib import Path

    from hydrocosim.errors import InputError
    from hydrocosim.master import propagation_levels
    from hydrocosim.scenario import Connection, Instance, Scenario, Settings, Variable

    def unit(name):
        return Instance(name, None, None, Path(f"{name}.fmu"),
                        {"x": Variable("x", "input", "1"), "y": Variable("y", "output", "1", depends=("x",))})

    chain = [Connection(("A", "y"), ("B", "x")), Connection(("B", "y"), ("C", "x"))]
    sc = Scenario(Path("loop.toml"), "", {n: unit(n) for n in "ABC"}, chain, Settings(), [], {})
    assert [len(level) for level in propagation_levels(sc)] == [1, 1]  # B after A, C after B
    sc.connections = chain + [Connection(("C", "y"), ("A", "x"))]
    with pytest.raises(InputError, match="algebraic loop through direct feedthrough: .*A.y"):
        propagation_levels(sc)


@pytest.mark.parametrize("args,fragment", [
    (["run", "--step", "-1"], "--step"),
    (["run", "--stop", "nan"], "--stop"),
    (["run", "--algorithm", "euler"], "--algorithm"),
    (["run", "no/such/file.toml"], "no/such/file.toml"),
])
def test_cli_usage_errors_exit_2_without_traceback(tmp_path, args, fragment):
    proc = subprocess.run([sys.executable, "-m", "hydrocosim.cli", *args, "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and fragment in proc.stderr
    assert not (tmp_path / "o").exists()


# -- issue 22: names, depth and step counts are checked before anything runs ---------------------------------------

def rename_g1(path, name):
    """The seed copy with its cylinder G1 renamed, everywhere it is named (table, port lines, order)."""
    key = json.dumps(name, ensure_ascii=False)
    text = path.read_text()
    for old, new in [("[instances.G1]", f"[instances.{key}]"),
                     ("[instances.G1.parameters]", f"[instances.{key}.parameters]"),
                     ('"G1.rod"', json.dumps(f"{name}.rod")), ('"G1.valve"', json.dumps(f"{name}.valve")),
                     ('"G1", "G2"', f'{key}, "G2"')]:
        assert old in text, old
        text = text.replace(old, new)
    path.write_text(text)


def refused(args, capsys):
    """main(args) exits 2 with one line on stderr and no traceback; that line."""
    code = main(args)
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


@pytest.mark.parametrize("name", ["G,1", "a/b", "../../x", "", "a b", "1G", "G.1"])
def test_an_instance_name_that_is_no_identifier_is_refused_before_anything_runs(seed_copy, tmp_path, capsys, name):
    """Before: "G,1" wrote a results.csv of 106 header fields over 86 data fields with exit 0; "a/b" ran 4 s and
    failed at plotting, leaving a half-written folder; "../../x" was refused as "unknown instance ''"."""
    rename_g1(seed_copy, name)
    out = tmp_path / "out"
    err = refused(["run", str(seed_copy), "--out", str(out), "--no-progress", "--fmu-dir", str(tmp_path / "fmus")],
                  capsys)
    assert f"{seed_copy}: instances.{json.dumps(name)}: an instance name must be an identifier" in err, err
    assert not out.exists() and not (tmp_path / "fmus").exists()  # nothing built, run or written


def test_unicode_letters_make_an_instance_name(seed_copy):
    from hydrocosim.scenario import load_scenario
    rename_g1(seed_copy, "Zylinder_Ä1")
    scenario = load_scenario(seed_copy)
    assert "Zylinder_Ä1" in scenario.instances
    assert any(c.src == ("Zylinder_Ä1", "Q") for c in scenario.connections)


def test_a_reference_to_no_instance_is_quoted_whole(seed_copy, capsys):
    text = seed_copy.read_text()
    seed_copy.write_text(text.replace('["program.channel[1]", "G1.valve"]', '["program.channel[1]", "../../x.valve"]'))
    err = refused(["run", str(seed_copy), "--no-progress"], capsys)
    assert "../../x.valve" in err and "unknown instance" in err and "the instances are arm, G1" in err, err


def test_a_3000_deep_nested_array_is_refused(seed_copy, capsys):
    """Before: "internal error: RecursionError" (tomllib parses nested arrays recursively)."""
    text = seed_copy.read_text()
    seed_copy.write_text("a = " + "[" * 3000 + "]" * 3000 + "\n" + text)
    err = refused(["run", str(seed_copy), "--no-progress"], capsys)
    assert f"{seed_copy}: nested deeper than" in err and "64 levels" in err, err


def test_a_table_nested_past_the_limit_is_refused_with_its_key(seed_copy, capsys):
    """Dotted tables nest without recursion in the reader: the depth check of the parsed data names the key."""
    seed_copy.write_text(seed_copy.read_text() + "\n[description_of." + ".".join(["x"] * 70) + "]\ny = 1\n")
    err = refused(["build", str(seed_copy)], capsys)
    assert f"{seed_copy}: description_of.x.x." in err and "nested deeper than 64 levels" in err, err


def test_a_step_count_above_the_limit_needs_force(seed_copy, capsys):
    err = refused(["run", str(seed_copy), "--step", "1e-9", "--no-progress"], capsys)
    assert "--step 1e-9 over 4 s is 4e9 steps, above the limit of 1e8; --force runs it anyway" in err, err
    seed_copy.write_text(seed_copy.read_text().replace("step = 1e-3", "step = 1e-9"))
    err = refused(["run", str(seed_copy), "--no-progress"], capsys)
    assert "simulation.step = 1e-9 over 4 s is 4e9 steps" in err and "--force" in err, err
    from hydrocosim.cli import _parser, _run_scenario
    forced = _run_scenario(_parser().parse_args(["run", str(seed_copy), "--force"]))  # checked, not run
    assert forced.settings.step == 1e-9


@pytest.mark.parametrize("command", [["reference", "S", "--step", "1e-9"], ["export", "ssp", "S", "--step", "1e-9"],
                                     ["sweep", "S"], ["reference", "STUDY"]])
def test_other_commands_refuse_the_step_count_without_force(tmp_path, capsys, command):
    """reference and export take the count from --step, sweep and every command from the file's step."""
    from conftest import ROOT
    from hydrocosim.scenario import load_scenario
    study = tmp_path / "study.toml"
    study.write_text((ROOT / "scenarios" / "seed_study.toml").read_text().replace("step = 1e-3", "step = 2e-8"))
    names = {"S": str(ROOT / "scenarios" / "seed_study.toml"), "STUDY": str(study)}
    if command[0] == "sweep":
        names["S"] = str(study)
    err = refused([names.get(a, a) for a in command] + ["--out", str(tmp_path / "o.ssp")], capsys)
    assert "steps, above the limit of 1e8" in err and "--force" not in err, err
    assert load_scenario(study, max_steps=math.inf).settings.step == 2e-8
    assert not (tmp_path / "o.ssp").exists()
