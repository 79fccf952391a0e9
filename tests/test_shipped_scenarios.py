"""The shipped scenarios by name: a path that exists wins, then a shipped name; `hydrocosim scenarios` lists them,
prints one's path and copies one out, never over an existing file without --force."""
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from conftest import ROOT, SEED
from hydrocosim.cli import main, scenario_path
from hydrocosim.errors import InputError

SHIPPED = sorted(p.stem for p in (ROOT / "scenarios").glob("*.toml"))


def test_no_argument_is_the_seed_and_a_name_is_the_shipped_file(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert scenario_path(None) == SEED
    for text in ("excavator_swing", "excavator_swing.toml"):
        assert scenario_path(text) == ROOT / "scenarios" / "excavator_swing.toml"


def test_a_path_that_exists_wins_over_a_shipped_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("excavator_swing.toml").write_text("")
    assert scenario_path("excavator_swing.toml") == Path("excavator_swing.toml")
    assert scenario_path("excavator_swing") == ROOT / "scenarios" / "excavator_swing.toml"  # no such file here


@pytest.mark.parametrize("text", ["nope", "nope.toml", "elsewhere/excavator_swing.toml"])
def test_neither_a_file_nor_a_shipped_name_is_refused_with_the_shipped_names(tmp_path, monkeypatch, text):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(InputError) as error:
        scenario_path(text)
    message = error.value.args[0]
    assert message.startswith(f"{text}: no such scenario file, nor a shipped scenario")
    assert all(name in message for name in SHIPPED)


def test_a_command_takes_a_shipped_name(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["reference", "cylinder_bench", "--stop", "0.01", "--out", "out", "--no-progress"]) == 0
    assert Path("out/reference.csv").stat().st_size > 0
    assert main(["run", "nope", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "nope: no such scenario file" in err and "seed_three_link" in err
    assert not Path("results").exists()


def test_scenarios_lists_each_name_with_its_description(capsys):
    assert main(["scenarios"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == SHIPPED
    for name, line in zip(SHIPPED, lines):
        description = tomllib.loads((ROOT / "scenarios" / f"{name}.toml").read_text())["description"]
        assert line.split(None, 1)[1] == description


def test_scenarios_name_prints_the_shipped_path(capsys):
    assert main(["scenarios", "seed_three_link.toml"]) == 0
    assert capsys.readouterr().out.strip() == str(SEED)


def test_copy_writes_a_loadable_copy_and_refuses_to_overwrite_without_force(tmp_path, monkeypatch, capsys):
    from hydrocosim.scenario import load_scenario
    monkeypatch.chdir(tmp_path)
    assert main(["scenarios", "seed_three_link", "--copy"]) == 0
    copy = tmp_path / "seed_three_link.toml"
    assert copy.read_bytes() == SEED.read_bytes() and "wrote seed_three_link.toml" in capsys.readouterr().out
    load_scenario(copy)
    copy.write_text("# mine\n")
    assert main(["scenarios", "seed_three_link", "--copy", "."]) == 2
    assert "--copy seed_three_link.toml: exists; --force overwrites it" in capsys.readouterr().err
    assert copy.read_text() == "# mine\n"
    assert main(["scenarios", "seed_three_link", "--copy", "--force"]) == 0
    assert copy.read_bytes() == SEED.read_bytes()


def test_copy_to_a_file_or_a_new_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["scenarios", "excavator_swing", "--copy", "mine.toml"]) == 0
    assert main(["scenarios", "excavator_swing", "--copy", "new/folder/"]) == 0
    shipped = (ROOT / "scenarios" / "excavator_swing.toml").read_bytes()
    assert Path("mine.toml").read_bytes() == shipped == Path("new/folder/excavator_swing.toml").read_bytes()


@pytest.mark.parametrize("argv, message", [
    (["nope"], "nope: not a shipped scenario; the shipped scenarios are cylinder_bench, "),
    (["nope", "--copy"], "nope: not a shipped scenario"),
    (["--copy", "x.toml"], "--copy x.toml: name the scenario first"),
    (["seed_three_link", "--force"], "--force: applies to --copy only"),
    (["seed_three_link", "--copy", str(ROOT / "scenarios"), "--force"], "is the shipped file itself"),
])
def test_bad_scenarios_input_is_exit_2_with_one_message(tmp_path, monkeypatch, capsys, argv, message):
    monkeypatch.chdir(tmp_path)
    before = SEED.read_bytes()
    assert main(["scenarios", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("hydrocosim: error: ") and message in err and err.count("\n") == 1
    assert SEED.read_bytes() == before and not list(tmp_path.iterdir())


def test_a_bad_name_from_the_shell_has_no_traceback(tmp_path):
    done = subprocess.run([sys.executable, "-m", "hydrocosim.cli", "scenarios", "nope"], cwd=tmp_path,
                          capture_output=True, text=True)
    assert done.returncode == 2 and "Traceback" not in done.stderr and "excavator_swing" in done.stderr
