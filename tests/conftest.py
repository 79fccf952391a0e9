import shutil
from pathlib import Path

import pytest

from hydrocosim.build import build_fmu

ROOT = Path(__file__).resolve().parents[1]
SEED = ROOT / "scenarios" / "seed_three_link.toml"
IMPEDANCE = ROOT / "scenarios" / "seed_three_link_impedance.toml"


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory):
    """The FMUs built once per test session into a private folder."""
    out = tmp_path_factory.mktemp("fmus")
    for model, size in (("HydraulicCylinder", None), ("Mechanism", 3), ("ValveProgram", 3)):
        build_fmu(model, size, out)
    return out


@pytest.fixture(scope="session")
def seed_reference():
    """The seed scenario solved monolithically (Radau, rtol 1e-9) on its 1 ms grid over 0-4 s."""
    from hydrocosim.reference import solve_reference
    from hydrocosim.scenario import load_scenario
    return solve_reference(load_scenario(SEED), rtol=1e-9)


@pytest.fixture
def seed_copy(tmp_path):
    """A writable copy of the seed scenario, to mutate."""
    path = tmp_path / "seed.toml"
    shutil.copy(SEED, path)
    return path


_exit_status = {}


def pytest_sessionfinish(session, exitstatus):
    _exit_status["code"] = int(exitstatus)


def pytest_unconfigure(config):
    """End the test process once pytest has reported, without the interpreter's teardown.

    pythonfmu's shared libraries, loaded and unloaded many times by the tests, have been seen (rarely)
    to corrupt the heap in their static destructors at interpreter exit, after every result was in;
    that must not turn a finished run into a crash. The exit status is pytest's own.
    """
    import os
    import sys
    if "code" in _exit_status and os.environ.get("HYDROCOSIM_NORMAL_EXIT") != "1":
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_exit_status["code"])
