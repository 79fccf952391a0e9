"""A user's own algorithm, as docs/algorithms.md shows it: one file in the user's package, registered under
the entry-point group hydrocosim.algorithms (here as pip would install it: a module and its dist-info on the
path), named by a scenario file, run by the command line; and the same class named module:Class."""
import os
import re
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT, SEED
from hydrocosim import plugins
from hydrocosim.results import read_csv

DOC = ROOT / "docs" / "algorithms.md"
STOP = 0.1


@pytest.fixture(scope="module")
def plugin(tmp_path_factory):
    """docs/algorithms.md's example installed into a folder: relaxed_jacobi.py and its entry point."""
    code = re.search(r"^```python\n(.*?)^```", DOC.read_text(), re.M | re.S).group(1)
    assert len(code.strip().splitlines()) < 40
    folder = tmp_path_factory.mktemp("plugin")
    (folder / "relaxed_jacobi.py").write_text(code)
    info = folder / "relaxed_jacobi-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: relaxed-jacobi\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[{plugins.GROUP}]\nrelaxed-jacobi = relaxed_jacobi:RelaxedJacobi\n")
    return folder


def scenario(tmp_path, simulation):
    """The seed with its [simulation] table replaced."""
    text = SEED.read_text()
    start = text.index("[simulation]")
    end = text.index("\n[", start + 1)
    path = tmp_path / "seed_plugin.toml"
    path.write_text(text[:start] + "[simulation]\n" + simulation + text[end:])
    return path


def run(plugin, fmu_dir, tmp_path, path, *flags, out="out"):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(plugin), os.environ.get("PYTHONPATH", "")]))
    return subprocess.run([sys.executable, "-m", "hydrocosim.cli", "run", str(path), "--out", str(tmp_path / out),
                           "--fmu-dir", str(fmu_dir), "--no-progress", "--no-plots", *flags],
                          capture_output=True, text=True, env=env, timeout=600)


def test_the_documented_algorithm_runs_from_a_scenario_file(plugin, fmu_dir, tmp_path):
    common = f"stop_time = {STOP}\nstep = 1e-3\nextrapolation = 1\n"
    mine = scenario(tmp_path, common + 'algorithm = "relaxed-jacobi"\n[simulation.algorithm_options]\nomega = 0.7\n')
    done = run(plugin, fmu_dir, tmp_path, mine)
    assert done.returncode == 0, done.stderr
    iterations = int(re.search(r"coupling iterations (\d+) \(unconverged steps 0\)", done.stdout).group(1))
    assert iterations > 2 * round(STOP / 1e-3)  # it iterates, and every step converged
    # the same fixed point as the built-in strong coupling, within the coupling tolerance
    builtin = scenario(tmp_path, common + 'algorithm = "iterative"\ncoupling = "aitken"\n')
    assert run(plugin, fmu_dir, tmp_path, builtin, out="builtin").returncode == 0
    a, b = read_csv(tmp_path / "out" / "results.csv"), read_csv(tmp_path / "builtin" / "results.csv")
    for k in (1, 2, 3):
        assert np.max(np.abs(a[f"arm.q[{k}]"] - b[f"arm.q[{k}]"])) < 1e-9
    # the pressures agree to the coupling tolerance (1e-8) of the 1.5 MPa supply (measured: 2.5e-3 Pa)
    assert np.max(np.abs(a["G1.p1"] - b["G1.p1"])) < 1e-8 * 1.5e6
    # the command line may name the class itself for an experiment, and pass its options
    direct = run(plugin, fmu_dir, tmp_path, SEED, "--stop", str(STOP), "--extrapolation", "1",
                 "--algorithm", "relaxed_jacobi:RelaxedJacobi", "--algorithm-option", "omega=0.7", out="direct")
    assert direct.returncode == 0, direct.stderr
    assert (tmp_path / "direct" / "results.csv").read_bytes() == (tmp_path / "out" / "results.csv").read_bytes()


@pytest.mark.parametrize("value,says", [
    ('"relaxed_jacobi:RelaxedJacobi"', "a scenario file names no module to import"),
    ('"no-such-algorithm"', "must be a registered algorithm (auto, gauss-seidel, iterative, jacobi, relaxed-jacobi)"),
])
def test_a_scenario_names_registered_algorithms_only(plugin, fmu_dir, tmp_path, value, says):
    done = run(plugin, fmu_dir, tmp_path, scenario(tmp_path, f"algorithm = {value}\n"))
    assert done.returncode == 2 and says in done.stderr and "Traceback" not in done.stderr, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
