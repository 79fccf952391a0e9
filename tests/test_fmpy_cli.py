"""Each FMU in fmpy's command line, as a user first tries it: `fmpy simulate X.fmu` with nothing set.

Every run must exit 0, also at process exit: pythonfmu's binary used to free its interpreter state twice
there (a static-destruction-order use-after-free), which aborted with heap corruption depending on the heap
layout (argument lengths, stderr a pipe). Each FMU declares a DefaultExperiment and passes fmpy's
validation, which checks modelDescription.xml against the FMI 2.0 schema."""
import math
import subprocess
import sys
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from xml.etree import ElementTree

import pytest
from fmpy.validation import validate_fmu

from hydrocosim.build import build_fmu
from hydrocosim.models import MODELS as REGISTRY

MODELS = [(name, spec.default_size) for name, spec in REGISTRY.items()]  # every model, built as by default
SCRIPT = Path(sys.executable).parent / "fmpy"  # the command a user types, installed with fmpy
FMPY = [str(SCRIPT)] if SCRIPT.is_file() else [sys.executable, "-c", "import sys; from fmpy.cli import main; "
                                                                     "sys.exit(main())"]
RUNS = 20


@pytest.fixture(scope="module")
def fmus(fmu_dir):
    return {model: build_fmu(model, size, fmu_dir) for model, size in MODELS}


def fmpy_simulate(fmu, out, stop=0.1):
    """`fmpy simulate` with stderr a pipe, as `... 2>&1 | cat` has it."""
    cmd = [*FMPY, "simulate", str(fmu), "--stop-time", repr(stop), "--output-file", str(out)]
    return subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=300)


@pytest.mark.parametrize("model", [m for m, _ in MODELS])
def test_fmpy_command_line_runs_every_fmu_with_its_defaults_every_time(fmus, tmp_path, model):
    """20 runs of each FMU, output-file names of 1 to 58 characters: every one exits 0 with results."""
    names = [tmp_path / ("r" * (1 + 3 * i) + ".csv") for i in range(RUNS)]
    with ThreadPoolExecutor(max_workers=2) as pool:
        done = list(pool.map(lambda out: fmpy_simulate(fmus[model], out), names))
    failed = [(d.returncode, d.stdout[-500:]) for d in done if d.returncode != 0]
    assert not failed, f"{len(failed)} of {RUNS} runs failed: {failed[:2]}"
    for out in names:
        lines = Path(out).read_text().splitlines()
        assert len(lines) == 1 + 101, len(lines)  # the header, t = 0 and 100 steps of the default 1 ms
        assert all(math.isfinite(float(x)) for x in lines[-1].split(","))


@pytest.mark.parametrize("model", [m for m, _ in MODELS])
def test_every_fmu_declares_a_default_experiment_and_validates(fmus, model):
    with zipfile.ZipFile(fmus[model]) as z:
        root = ElementTree.fromstring(z.read("modelDescription.xml"))
    experiment = root.find("DefaultExperiment")
    assert experiment is not None
    assert {k: float(v) for k, v in experiment.attrib.items()} == {"startTime": 0.0, "stopTime": 4.0, "stepSize": 1e-3}
    assert validate_fmu(str(fmus[model])) == []


def test_fmpy_simulate_takes_the_default_experiment(fmus, tmp_path):
    """With no stop time, fmpy runs the declared experiment: the cylinder over 4 s (fmpy thins its output to
    about 1000 rows)."""
    out = tmp_path / "c.csv"
    cmd = [*FMPY, "simulate", str(fmus["HydraulicCylinder"]), "--output-file", str(out)]
    done = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=300)
    assert done.returncode == 0, done.stdout
    lines = out.read_text().splitlines()
    assert float(lines[1].split(",")[0]) == 0.0 and float(lines[-1].split(",")[0]) == pytest.approx(4.0)
