"""The command line as a user runs it: results, plots, reference, build, a failing run."""
import subprocess
import sys

import numpy as np

from conftest import SEED
from hydrocosim.cli import main
from hydrocosim.results import read_csv


def test_run_writes_results_and_paper_figures(tmp_path, fmu_dir, capsys):
    out = tmp_path / "out"
    assert main(["run", "--stop", "0.2", "--out", str(out), "--no-progress", "--fmu-dir", str(fmu_dir)]) == 0
    res = read_csv(out / "results.csv")
    assert res.time[0] == 0.0 and res.time[-1] == 0.2 and len(res.time) == 201
    assert "arm.q[1]" in res.names and "G1.p1" in res.names and "G1.p2" in res.names
    for fig in ("fig3_joint_angles_arm.png", "fig4_pressures_G1.png"):
        data = (out / fig).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10000
    assert "steps of 0.001 s" in capsys.readouterr().out


def test_options_override_the_scenario(tmp_path, fmu_dir):
    out = tmp_path / "o"
    assert main(["run", str(SEED), "--stop", "0.05", "--step", "5e-4", "--algorithm", "jacobi",
                 "--extrapolation", "0", "--out", str(out), "--no-progress", "--no-plots",
                 "--fmu-dir", str(fmu_dir)]) == 0
    res = read_csv(out / "results.csv")
    assert len(res.time) == 101 and not list(out.glob("*.png"))


def test_reference_command_writes_the_same_columns(tmp_path, fmu_dir):
    out = tmp_path / "r"
    assert main(["reference", str(SEED), "--stop", "0.2", "--out", str(out)]) == 0
    assert main(["run", str(SEED), "--stop", "0.2", "--out", str(out), "--no-progress", "--no-plots",
                 "--fmu-dir", str(fmu_dir)]) == 0
    ref, run = read_csv(out / "reference.csv"), read_csv(out / "results.csv")
    # every column but the co-simulation's interface Jacobian (dQ_dq, dQ_dqd, dQ_dt), in the same order; no NaN
    assert ref.names == [n for n in run.names if ".dQ_" not in n] and np.array_equal(ref.time, run.time)
    assert len(ref.names) == len(run.names) - 9 and np.all(np.isfinite(ref.values))
    assert np.max(np.abs(ref["arm.q[1]"] - run["arm.q[1]"])) < 1e-5


def test_build_prints_fmu_paths(tmp_path, capsys):
    assert main(["build", str(SEED), "--fmu-dir", str(tmp_path)]) == 0
    paths = capsys.readouterr().out.split()
    assert sorted(p.rsplit("/", 1)[-1] for p in paths) == ["HydraulicCylinder.fmu", "Mechanism3.fmu",
                                                             "ValveProgram3.fmu"]
    stamp = (tmp_path / "Mechanism3.fmu").stat().st_mtime_ns
    assert main(["build", str(SEED), "--fmu-dir", str(tmp_path)]) == 0  # up to date: not rebuilt
    assert (tmp_path / "Mechanism3.fmu").stat().st_mtime_ns == stamp


def test_failing_run_keeps_partial_results_marked_incomplete(tmp_path, fmu_dir):
    """G1 with a small rod chamber runs into its end: exit 1, results only as results.partial.csv (issue 22: the
    earlier results.csv stays as it was)."""
    text = SEED.read_text().replace("V2 = 7.28e-5", "V2 = 8.0e-6", 1)
    path = tmp_path / "end.toml"
    path.write_text(text)
    out = tmp_path / "out"
    out.mkdir()
    (out / "results.csv").write_text("stale")
    proc = subprocess.run([sys.executable, "-m", "hydrocosim.cli", "run", str(path), "--out", str(out),
                           "--no-progress", "--no-plots", "--fmu-dir", str(fmu_dir)], capture_output=True, text=True)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert "G1: t = 1.8" in proc.stderr and "chamber volume is not positive" in proc.stderr
    assert (out / "results.csv").read_text() == "stale"  # an earlier run's, replaced only by a complete run
    partial = read_csv(out / "results.partial.csv")
    assert not partial.complete and 1.0 < partial.time[-1] < 4.0
    assert np.all(np.isfinite(partial.values))
