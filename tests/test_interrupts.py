"""An interrupted run (Ctrl-C, kill) leaves no results file, or one marked incomplete; never a half-written
file that looks complete."""
import os
import signal
import subprocess
import sys
import time

import pytest

from conftest import SEED
from hydrocosim.results import read_csv


STOP = 40.0  # s simulated: minutes of stepping, however fast the FMUs get


def start_run(tmp_path, fmu_dir):
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "hydrocosim.cli", "run", str(SEED), "--out", str(out),
                             "--stop", str(STOP), "--no-progress", "--fmu-dir", str(fmu_dir)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(4.0)  # past start-up, inside the simulation
    assert proc.poll() is None, proc.communicate()
    return proc, out


def leftovers(out):
    return sorted(p.name for p in out.iterdir()) if out.exists() else []


@pytest.mark.parametrize("sig,code", [(signal.SIGINT, 130), (signal.SIGKILL, -signal.SIGKILL)])
def test_an_interrupted_run_leaves_no_complete_looking_results(tmp_path, fmu_dir, sig, code):
    proc, out = start_run(tmp_path, fmu_dir)
    os.kill(proc.pid, sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    names = leftovers(out)
    assert "results.csv" not in names and not any(n.endswith(".tmp") for n in names), names
    if sig == signal.SIGINT:  # taken between steps: what was computed is kept, marked incomplete
        assert "interrupted at t = " in err and "Traceback" not in err
        partial = read_csv(out / "results.partial.csv")
        assert not partial.complete and 1.0 < partial.time[-1] < STOP
