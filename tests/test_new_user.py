"""What a new user hits (issue 15): every path ends in one message and a documented exit code, a diverging
run is stopped within a few steps with advice, scenario gaps are refused, nothing stale is left behind."""
import os
import re
import subprocess
import sys
import zipfile

import pytest

from conftest import ROOT, SEED, variable_lines
from hydrocosim.cli import main
from hydrocosim.models import MODELS
from hydrocosim.results import read_csv
from hydrocosim.scenario import load_scenario

UNWRITABLE = "/proc/hydrocosim_cannot_write_here"  # not even root can create it


def cli(*args, env=None, cwd=None, timeout=600):
    return subprocess.run([sys.executable, "-m", "hydrocosim.cli", *map(str, args)], capture_output=True, text=True,
                          env=env, cwd=cwd, timeout=timeout)


def one_message(done):
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    return len(lines) == 1 and "Traceback" not in done.stderr


# -- 2: a blow-up found at once ------------------------------------------------------------------------------

def test_a_diverging_run_stops_within_a_few_steps_with_advice(tmp_path, fmu_dir):
    """The stiffness check warns at the start, naming the stiffest bond and a step that would hold (the seed
    holds at 2 ms); the divergence monitor then stops the run with one message."""
    done = cli("run", SEED, "--step", "0.02", "--out", tmp_path / "o", "--fmu-dir", fmu_dir, "--no-progress")
    warning, *rest = [line for line in done.stderr.splitlines() if line.strip()]
    assert re.match(r"hydrocosim: warning: stiffness: bond G3\.Q -> arm\.Q\[3\]: K Minv h\^2 = [0-9.]+ at t = 0 s",
                    warning)
    step = float(re.search(r"--step ([0-9.e-]+)", warning).group(1))
    assert 1e-3 <= step <= 2.5e-3, warning  # the seed runs at 2 ms and diverges at 3 ms
    done.stderr = "\n".join(rest)
    assert done.returncode == 1 and one_message(done), done.stderr
    found = re.search(r"the coupling diverges at t = ([0-9.]+) s: (\S+) -> (\S+) grew ([0-9.e+]+) times", done.stderr)
    assert found and float(found.group(1)) <= 0.1, done.stderr  # within 5 of its 200 steps
    for advice in ("--step", "interface models", "--algorithm iterative"):
        assert advice in done.stderr
    partial = read_csv(tmp_path / "o" / "results.partial.csv")
    assert not partial.complete and partial.time[-1] <= 0.1


# -- 4: no traceback, results never computed to be lost --------------------------------------------------------

@pytest.mark.parametrize("args,option", [
    (["run", SEED, "--out", UNWRITABLE], "--out"),
    (["reference", SEED, "--out", UNWRITABLE], "--out"),
    (["export", "osp", SEED, "--out", UNWRITABLE], "--out"),
    (["export", "ssp", SEED, "--out", f"{UNWRITABLE}/x.ssp"], "--out"),
    (["sweep", ROOT / "scenarios" / "seed_study.toml", "--out", UNWRITABLE], "--out"),
])
def test_an_output_folder_that_cannot_be_written_is_refused_before_simulating(tmp_path, fmu_dir, args, option):
    extra = ["--fmu-dir", fmu_dir] if args[0] != "reference" else []
    done = cli(*args, *extra)
    assert done.returncode == 2 and one_message(done) and option in done.stderr and "cannot write" in done.stderr
    assert "running" not in done.stdout  # refused before anything was simulated


def test_an_fmu_folder_that_cannot_be_written_is_refused(tmp_path):
    done = cli("run", SEED, "--out", tmp_path / "o", "--fmu-dir", UNWRITABLE)
    assert done.returncode == 2 and one_message(done) and "--fmu-dir" in done.stderr, done.stderr


def test_a_build_that_cannot_compile_is_one_message_with_exit_1(tmp_path):
    env = dict(os.environ, CC="false")  # a compiler that always fails
    done = cli("build", SEED, "--fmu-dir", tmp_path / "fmus", env=env)
    assert done.returncode == 1 and one_message(done) and "compiling fmu_src/fmi2_functions.c failed" in done.stderr


def test_a_failing_reference_solver_is_one_message_with_exit_1(tmp_path, monkeypatch, capsys):
    from hydrocosim.reference import events

    class Failed:
        success, message, nfev = False, "Required step size is less than spacing between numbers.", 1

    monkeypatch.setattr(events, "solve_ivp", lambda *a, **k: Failed())
    assert main(["reference", str(SEED), "--out", str(tmp_path / "r"), "--stop", "0.01"]) == 1
    err = capsys.readouterr().err
    assert "reference: the solver failed on" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "r" / "reference.csv").exists()


# -- 5: the cause named is the failing call's ----------------------------------------------------------------------

def test_the_failure_names_the_call_that_failed_not_an_earlier_message(fmu_dir):
    from hydrocosim.fmi2 import FmuArchive, FmuCallError, FmuInstance
    archive = FmuArchive(fmu_dir / "HydraulicCylinder.fmu")
    unit = FmuInstance(archive, "G5")
    try:
        unit.enter_initialization(0.0, None)
        unit.exit_initialization()
        with pytest.raises(FmuCallError):  # an earlier refusal, recovered from
            unit.set_real([1_000_000], [1.0])
        unit.set_real(unit.vr(["q"]), [0.4])  # the piston chamber volume is negative at q = 0.4
        with pytest.raises(FmuCallError) as info:
            unit.do_step(0.0, 1e-3)
        text = str(info.value)
        assert text.startswith("fmi2DoStep of G5 failed with status 3 (error): G5: t = 0 s: chamber volume")
        assert "value reference 1000000" not in text
    finally:
        unit.free()
        archive.close()


def test_a_bug_of_the_master_is_not_reported_as_an_fmu_failure(tmp_path, fmu_dir, capsys, monkeypatch):
    from hydrocosim.master import algorithms

    def broken(self, system, t, h):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(algorithms.GaussSeidel, "step", broken)
    assert main(["run", str(SEED), "--stop", "0.01", "--out", str(tmp_path / "o"), "--fmu-dir", str(fmu_dir),
                 "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert "internal error: ZeroDivisionError: a bug" in err and "failed" not in err and "Traceback" not in err


# -- 6, 7: scenario gaps --------------------------------------------------------------------------------------

def seed_with(tmp_path, old, new):
    text = variable_lines(SEED)
    assert old in text
    path = tmp_path / "seed.toml"
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize("old,new,says", [
    ("q0 = [1.396, -0.524, -1.222]", "q0 = [1.396, -0.524]", "q0 has 3 entries for links = 3, got 2"),
    ("q0 = [1.396, -0.524, -1.222]", "q0 = [1.396, -0.524, -1.222, 0.0]", "q0 has 3 entries for links = 3, got 4"),
    ("m = [6.0, 6.0, 6.0]", "m = [[6.0, 6.0, 6.0]]", "m is indexed m[k]: give it as one flat list"),
    ("L = [[0.0, 0.0, 0.0], [0.8, 0.0, 0.0], [0.8, 0.0, 0.0]]", "L = [0.0, 0.0, 0.0]",
     "L is indexed L[k,j]: give it nested"),
])
def test_arrays_of_the_wrong_length_or_shape_are_refused(tmp_path, capsys, old, new, says):
    code = main(["run", str(seed_with(tmp_path, old, new)), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and says in err and len(err.strip().splitlines()) == 1, err


def test_a_one_link_arm_takes_its_nested_arrays(tmp_path):
    from fmu_helpers import one_link_arm
    text = one_link_arm(0.3).replace("c = [[0.4, 0.0, 0.0]]", "c = [[0.4, 0.0, 0.0]]\nL = [[0.0, 0.0, 0.0]]")
    text = text.replace("links = 1\n", "links = 1\ninputs = { Q = [0.0] }\n")
    path = tmp_path / "one.toml"
    path.write_text('[simulation]\nstop_time = 0.01\n\n' + text)
    inst = load_scenario(path).instances["arm"]
    assert [inst.parameters[f"L[1,{j}]"] for j in (1, 2, 3)] == [0.0, 0.0, 0.0]


def test_a_cylinder_takes_its_joints_frame_and_refuses_another(tmp_path, capsys):
    sc = load_scenario(SEED)
    for k, name in enumerate(("G1", "G2", "G3"), start=1):
        g, arm = sc.instances[name], sc.instances["arm"]
        assert [g.parameter(f"L[{j}]") for j in (1, 2, 3)] == [arm.parameter(f"L[{k},{j}]") for j in (1, 2, 3)]
    # the seed gives G1's L as the arm's; another is refused, naming both
    path = seed_with(tmp_path, "[instances.G1.parameters]\n", "[instances.G1.parameters]\nL = [0.05, 0.0, 0.0]\n")
    text = path.read_text()
    pattern = r"(\[instances\.G1\.parameters\]\nL = \[0\.05, 0\.0, 0\.0\]\n(?:.*\n)*?)L = \[[^\]]*\]\n"
    text = re.sub(pattern, r"\1", text, count=1)
    path.write_text(text)
    code = main(["run", str(path), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and "instances.G1.parameters.L" in err and "arm.L[1,1..3]" in err, err


# -- 8: messages and docs ------------------------------------------------------------------------------------------

def test_an_output_named_as_an_input_reads_well(tmp_path, capsys):
    path = seed_with(tmp_path, '["G1.Q", "arm.Q[1]"]', '["G1.Q", "arm.q[1]"]')
    assert main(["run", str(path), "--out", str(tmp_path / "o")]) == 2
    assert "arm.q[1] is an output, not an input" in capsys.readouterr().err


def test_every_optional_input_is_documented_with_its_default():
    page = (ROOT / "docs" / "scenarios.md").read_text()
    for spec in MODELS.values():
        for var in spec.declare(spec.default_size):
            if var.causality == "input" and var.optional:
                base = var.name.split("[")[0]
                assert f"`{base}" in page and spec.name in page, var.name


# -- 9: nothing stale ----------------------------------------------------------------------------------------------

def test_a_run_removes_every_plot_an_earlier_run_wrote(tmp_path, fmu_dir):
    out = tmp_path / "o"
    out.mkdir()
    stale = ["tracking.png", "tool_path_arm.png", "fig3_joint_angles_old.png", "fig4_pressures_old.png"]
    for name in stale:
        (out / name).write_bytes(b"old")
    assert main(["run", str(SEED), "--stop", "0.005", "--out", str(out), "--fmu-dir", str(fmu_dir),
                 "--no-progress"]) == 0
    left = sorted(p.name for p in out.iterdir())
    assert not set(stale) & set(left) and "fig4_pressures_G1.png" in left, left


# -- 15: the container's platforms are its FMUs' ---------------------------------------------------------------

def test_the_container_carries_only_the_platforms_its_fmus_have(tmp_path, fmu_dir):
    assert main(["export", "container", str(SEED), "--out", str(tmp_path / "c.fmu"), "--fmu-dir", str(fmu_dir)]) == 0
    with zipfile.ZipFile(tmp_path / "c.fmu") as z:
        platforms = {n.split("/")[1] for n in z.namelist() if n.startswith("binaries/") and n.count("/") >= 2}
    with zipfile.ZipFile(fmu_dir / "HydraulicCylinder.fmu") as z:
        inner = {n.split("/")[1] for n in z.namelist() if n.startswith("binaries/") and n.count("/") >= 2}
    assert platforms == inner and "darwin64" not in platforms, platforms


# -- no path a user can reach prints a traceback ---------------------------------------------------------------------

FUZZ = [
    [], ["--help"], ["run", "--help"], ["frobnicate"], ["run", "no_such.toml"], ["run", "."], ["run", "/dev/null"],
    ["run", "/etc/passwd"], ["run", SEED, "--step", "-1"], ["run", SEED, "--step", "nan"],
    ["run", SEED, "--step", "inf"],
    ["run", SEED, "--step", "fast"], ["run", SEED, "--stop", "0"], ["run", SEED, "--extrapolation", "5"],
    ["run", SEED, "--algorithm", "newton"], ["run", SEED, "--algorithm", "no_module:Class"],
    ["run", SEED, "--algorithm", "os:NoSuchClass"], ["run", SEED, "--algorithm-option", "omega"],
    ["run", SEED, "--algorithm-option", "omega=0.5"], ["run", SEED, "--max-iterations", "0"],
    ["run", SEED, "--min-step", "1", "--max-step", "0.1", "--adaptive"], ["run", SEED, "--out", "/etc/passwd"],
    ["run", SEED, "--out", UNWRITABLE], ["run", SEED, "--fmu-dir", "/etc/passwd"],
    ["run", SEED, "--algorithm", "iterative", "--energy-correction"], ["reference", "no_such.toml"],
    ["reference", SEED, "--rtol", "-1"], ["export", "osp", SEED], ["export", "xyz", SEED, "--out", "x"],
    ["export", "ssp", SEED, "--out", "/tmp"], ["export", "container", "no_such.toml", "--out", "x.fmu"],
    ["build", "no_such.toml"], ["build", SEED, "--fmu-dir", UNWRITABLE], ["sweep", SEED],
    ["sweep", ROOT / "scenarios" / "seed_study.toml", "--workers", "0"],
    ["sweep", ROOT / "scenarios" / "seed_study.toml", "--scheduler", "tcp://127.0.0.1:9"],
]


@pytest.mark.parametrize("args", FUZZ, ids=[" ".join(str(a).replace(str(ROOT), "") for a in f) or "none"
                                            for f in FUZZ])
def test_every_cli_path_ends_in_a_documented_code_and_no_traceback(tmp_path, fmu_dir, args):
    assert len(FUZZ) >= 30
    extra = ["--fmu-dir", str(fmu_dir)] if args[:1] in (["run"], ["build"], ["sweep"]) and "--fmu-dir" not in args \
        and "--help" not in args and len(args) > 1 else []
    done = cli(*args, *extra, "--out", tmp_path / "o") if args[:1] == ["run"] and "--out" not in args \
        and "--help" not in args else cli(*args, *extra, cwd=tmp_path)
    assert done.returncode in (0, 1, 2), (done.returncode, done.stderr[-500:])
    assert "Traceback" not in done.stderr, done.stderr[-2000:]
    if done.returncode:
        assert done.stderr.strip(), "a failure says why"
