"""Runs cut short lose nothing (issue 22): SIGTERM is taken like Ctrl-C (partial results, a message, rc 143, no
temporary folders left), and earlier results are replaced only once the new ones are complete, so that a write
failure names its file and keeps both the earlier results and the finished run."""
import os
import resource
import signal
import subprocess
import sys
import time

import pytest

from conftest import SEED
from hydrocosim.cli import main
from hydrocosim.results import read_csv

STOP = 20.0  # s simulated: several seconds of stepping on any machine
EARLIER = {"results.csv": b"time,x\n0,1\n", "fig3_joint_angles_arm.png": b"an earlier figure"}


def earlier_results(out):
    """An output folder holding an earlier run's files."""
    out.mkdir()
    for name, data in EARLIER.items():
        (out / name).write_bytes(data)


def assert_earlier_results_untouched(out):
    for name, data in EARLIER.items():
        assert (out / name).read_bytes() == data, name


def start_run(tmp_path, fmu_dir, out, stop=STOP):
    """hydrocosim run on the seed in a subprocess whose temporary directory is a fresh empty folder; returns once
    it has said it runs (the FMUs are built: the fmu_dir fixture)."""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    proc = subprocess.Popen([sys.executable, "-m", "hydrocosim.cli", "run", str(SEED), "--out", str(out),
                             "--stop", str(stop), "--no-progress", "--fmu-dir", str(fmu_dir)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "TMPDIR": str(tmp)})
    line = proc.stdout.readline()  # blocks until the run has its FMUs (or ends)
    assert line.startswith("running "), (line, proc.communicate())
    return proc, tmp


def test_sigterm_while_stepping_keeps_partial_results_and_leaves_no_temporary_folder(tmp_path, fmu_dir):
    """Before: rc 143 with no message and no partial file, the earlier results already deleted, and about 1 MB
    of unpacked FMUs left in the temporary directory."""
    out = tmp_path / "out"
    earlier_results(out)
    proc, tmp = start_run(tmp_path, fmu_dir, out)
    time.sleep(1.5)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert "hydrocosim: terminated (SIGTERM) at t = " in err and "results up to then in" in err, err
    assert "Traceback" not in err
    partial = read_csv(out / "results.partial.csv")
    assert not partial.complete and 0.0 < partial.time[-1] < STOP
    assert_earlier_results_untouched(out)
    assert sorted(p.name for p in out.iterdir()) == sorted([*EARLIER, "results.partial.csv"])
    assert list(tmp.iterdir()) == []


def test_sigterm_before_stepping_leaves_no_temporary_folder(tmp_path, fmu_dir):
    """Outside the stepping loop (the FMUs being unpacked and instantiated) SIGTERM unwinds like Ctrl-C: every
    temporary folder is removed and the earlier results stay."""
    out = tmp_path / "out"
    earlier_results(out)
    proc, tmp = start_run(tmp_path, fmu_dir, out)
    proc.send_signal(signal.SIGTERM)  # at once: while the FMUs are unpacked and instantiated, or just after
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert "hydrocosim: terminated (SIGTERM)" in err and "Traceback" not in err, err
    assert_earlier_results_untouched(out)
    assert not [p for p in out.iterdir() if p.name.startswith("partial-")]
    assert list(tmp.iterdir()) == []


def test_sigint_keeps_its_exit_code_and_the_earlier_results(tmp_path, fmu_dir):
    out = tmp_path / "out"
    earlier_results(out)
    proc, tmp = start_run(tmp_path, fmu_dir, out)
    time.sleep(1.5)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "hydrocosim: interrupted at t = " in err and "Traceback" not in err, err
    assert_earlier_results_untouched(out)
    assert not read_csv(out / "results.partial.csv").complete
    assert list(tmp.iterdir()) == []


def limited_to(size):
    """preexec_fn: files of at most size bytes (ulimit -f), a write beyond failing with EFBIG, not SIGXFSZ."""
    def limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (size, size))
    return limit


def test_a_file_too_large_names_the_file_and_keeps_both_runs(tmp_path, fmu_dir):
    """Before: "hydrocosim: error: : File too large", the earlier results.csv and plots deleted before the run and
    the finished run thrown away. The limit lets the FMUs unpack (their largest file is well below 600 kB) but not
    results.csv of 1 s (about 1.3 MB)."""
    out = tmp_path / "out"
    assert main(["run", str(SEED), "--stop", "1", "--out", str(out), "--no-progress", "--no-plots",
                 "--fmu-dir", str(fmu_dir)]) == 0
    earlier = {p.name: (p.read_bytes(), p.stat().st_ino) for p in out.iterdir()}
    assert set(earlier) == {"results.csv"} and len(earlier["results.csv"][0]) > 700_000
    proc = subprocess.run([sys.executable, "-m", "hydrocosim.cli", "run", str(SEED), "--stop", "1", "--out",
                           str(out), "--no-progress", "--fmu-dir", str(fmu_dir)], capture_output=True, text=True,
                          preexec_fn=limited_to(600_000))
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr and proc.stderr.count("\n") == 1, proc.stderr
    assert f"could not write {out / 'results.csv'}: File too large" in proc.stderr, proc.stderr
    assert {p.name: (p.read_bytes(), p.stat().st_ino) for p in out.iterdir() if p.is_file()} == earlier
    kept = [p for p in out.iterdir() if p.is_dir()]  # the finished run, compressed: a third of the size
    assert len(kept) == 1 and kept[0].name.startswith("partial-"), kept
    assert str(kept[0] / "results.csv.bz2") in proc.stderr, proc.stderr
    import bz2
    with bz2.open(kept[0] / "results.csv.bz2", "rt") as f:
        assert f.read() == earlier["results.csv"][0].decode()  # the same run as the earlier one: the same bytes


def test_a_failed_figure_keeps_the_finished_results_and_the_earlier_ones(tmp_path, fmu_dir, capsys, monkeypatch):
    """A figure that cannot be written (a full disk: the write names no file) after results.csv was: the message
    names the figure and where the finished results.csv is; nothing of the earlier run is replaced."""
    import errno

    from hydrocosim import plots
    out = tmp_path / "out"
    earlier_results(out)

    def full_disk(results, scenario, folder, reference=None):
        with open(folder / "fig3_joint_angles_arm.png", "wb") as f:
            f.write(b"half a figure")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    monkeypatch.setattr(plots, "scenario_figures", full_disk)
    code = main(["run", str(SEED), "--stop", "0.05", "--out", str(out), "--no-progress", "--fmu-dir", str(fmu_dir)])
    err = capsys.readouterr().err
    assert code == 1 and err.count("\n") == 1, err
    staging = out / f"partial-{os.getpid()}"
    assert f"could not write {out / 'fig3_joint_angles_arm.png'}: No space left on device" in err, err
    assert f"the finished run's results are in {staging / 'results.csv'}" in err, err
    assert_earlier_results_untouched(out)
    assert sorted(p.name for p in staging.iterdir()) == ["results.csv"]  # the half-written figure removed
    assert read_csv(staging / "results.csv").time[-1] == pytest.approx(0.05)


def test_a_complete_run_replaces_the_earlier_results_with_the_usual_modes(tmp_path, fmu_dir, capsys):
    out = tmp_path / "out"
    earlier_results(out)
    (out / "results.partial.csv").write_text("time\n0\n")  # an earlier interrupted run's
    (out / "notes.txt").write_text("mine")  # not a run's: stays
    assert main(["run", str(SEED), "--stop", "0.05", "--out", str(out), "--no-progress", "--fmu-dir",
                 str(fmu_dir)]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ["fig3_joint_angles_arm.png", "fig4_pressures_G1.png", "fig4_pressures_G2.png",
                     "fig4_pressures_G3.png", "notes.txt", "results.csv"], names
    assert read_csv(out / "results.csv").complete and (out / "fig3_joint_angles_arm.png").read_bytes()[:4] == \
        b"\x89PNG"
    umask = os.umask(0)
    os.umask(umask)
    for name in names:
        assert (out / name).stat().st_mode & 0o777 == 0o666 & ~umask, name
    assert f"wrote {out / 'results.csv'}" in capsys.readouterr().out


def test_sigterm_while_plotting_keeps_the_finished_run_beside_the_earlier_results(tmp_path, fmu_dir, capsys,
                                                                                   monkeypatch):
    """SIGTERM after the stepping (the run's handler raises it, as the signal would, in the plotting): rc 143,
    the finished results.csv kept where the message says, the earlier results untouched."""
    from hydrocosim import plots
    from hydrocosim.cli import Terminated
    out = tmp_path / "out"
    earlier_results(out)

    def terminated(results, scenario, folder, reference=None):
        (folder / "fig3_joint_angles_arm.png").write_bytes(b"half a figure")
        raise Terminated()
    monkeypatch.setattr(plots, "scenario_figures", terminated)
    code = main(["run", str(SEED), "--stop", "0.05", "--out", str(out), "--no-progress", "--fmu-dir", str(fmu_dir)])
    err = capsys.readouterr().err
    staging = out / f"partial-{os.getpid()}"
    assert code == 128 + signal.SIGTERM, err
    assert f"terminated (SIGTERM) while writing the outputs; the finished run's results are in " \
           f"{staging / 'results.csv'}" in err, err
    assert_earlier_results_untouched(out)
    assert sorted(p.name for p in staging.iterdir()) == ["results.csv"]
    assert read_csv(staging / "results.csv").complete
