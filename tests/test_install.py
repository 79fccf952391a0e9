"""hydrocosim as users install it: the wheel built from this tree, installed into a fresh venv, run from a folder
outside the checkout with no scenario argument (the seed travels in the wheel), and its shipped-scenario list."""
import importlib.util
import os
import subprocess
import sys
import sysconfig
from pathlib import Path

from conftest import ROOT


def _run(cmd, cwd, env=None, timeout=300):
    """A command that must succeed; its output in the assertion when it does not."""
    done = subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, f"{cmd}:\n{done.stdout[-3000:]}{done.stderr[-3000:]}"
    return done.stdout


def _wheel(out):
    """The wheel of this tree; with the build backend at hand, no isolated build environment to download."""
    isolation = [] if importlib.util.find_spec("hatchling") is None else ["--no-build-isolation"]
    _run([sys.executable, "-m", "pip", "wheel", ROOT, "--no-deps", "-q", *isolation, "-w", out], cwd=out)
    (wheel,) = out.glob("hydrocosim-*.whl")
    return wheel


def _venv(folder, wheel):
    """A fresh venv with the wheel alone installed; the dependencies come from this environment's site-packages
    through a .pth line. Not --system-site-packages: they are not in the base interpreter, and a path line does
    not run this environment's .pth files, so the editable install's path to src/ stays out."""
    _run([sys.executable, "-m", "venv", "--without-pip", folder], cwd=folder.parent)
    python = folder / "bin" / "python"
    _run([sys.executable, "-m", "pip", "--python", python, "install", "--no-deps", "--no-index", "-q", wheel],
         cwd=folder.parent)
    site = Path(_run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], cwd=folder).strip())
    outer = dict.fromkeys(sysconfig.get_paths()[k] for k in ("purelib", "platlib"))
    (site / "zz_outer_environment.pth").write_text("".join(f"{p}\n" for p in outer))
    return folder / "bin"


def test_the_installed_tool_runs_the_seed_from_any_folder(tmp_path):
    wheels, work = tmp_path / "wheels", tmp_path / "elsewhere"
    wheels.mkdir()
    work.mkdir()
    bin_dir = _venv(tmp_path / "venv", _wheel(wheels))
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
    env["PATH"] = f"{bin_dir}{os.pathsep}{env.get('PATH', '')}"
    where = _run([bin_dir / "python", "-c", "import hydrocosim; print(hydrocosim.__file__)"], cwd=work, env=env)
    assert Path(where.strip()).is_relative_to(tmp_path / "venv"), where  # the wheel's, not the checkout's

    out = tmp_path / "out"
    _run([bin_dir / "hydrocosim", "run", "--stop", "0.05", "--no-plots", "--no-progress", "--out", out,
          "--fmu-dir", tmp_path / "fmus"], cwd=work, env=env)
    assert (out / "results.csv").stat().st_size > 0

    listed = _run([bin_dir / "hydrocosim", "scenarios"], cwd=work, env=env)
    names = [line.split()[0] for line in listed.splitlines()]
    assert names == sorted(p.stem for p in (ROOT / "scenarios").glob("*.toml"))
    seed = _run([bin_dir / "hydrocosim", "scenarios", "seed_three_link"], cwd=work, env=env).strip()
    assert Path(seed).is_relative_to(tmp_path / "venv") and Path(seed).read_bytes() == \
        (ROOT / "scenarios" / "seed_three_link.toml").read_bytes()
