import shutil
from pathlib import Path

import pytest

from hydrocosim.build import build_all

ROOT = Path(__file__).resolve().parents[1]
SEED = ROOT / "scenarios" / "seed_three_link.toml"
IMPEDANCE = ROOT / "scenarios" / "seed_three_link_impedance.toml"


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory):
    """Every model's FMU at its default size, built once per test session into a private folder."""
    out = tmp_path_factory.mktemp("fmus")
    build_all(out_dir=out)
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
