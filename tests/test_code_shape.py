"""The shape the code base promises its readers: no function outside the physics core longer than 60 lines
(the core's integrators and dynamics are exempt: long arithmetic is clearer in one piece), the model list in
one registry, and lint-clean sources (ruff, configured in pyproject.toml)."""
import ast
import shutil
import subprocess
import sys

import pytest

from conftest import ROOT

LIMIT = 60
CHECKED = ["src/hydrocosim", "fmu_src", "build_fmu.py", "benchmarks"]
EXEMPT = ["src/hydrocosim/physics"]


def functions(path):
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            yield node.name, node.lineno, node.end_lineno - node.lineno + 1


def test_no_function_outside_the_physics_core_is_longer_than_60_lines():
    files = [p for c in CHECKED for p in ((ROOT / c).rglob("*.py") if (ROOT / c).is_dir() else [ROOT / c])]
    files = [p for p in files if not any(p.is_relative_to(ROOT / e) for e in EXEMPT)]
    assert len(files) > 20
    long = [f"{p.relative_to(ROOT)}:{line} {name} ({n} lines)" for p in files for name, line, n in functions(p)
            if n > LIMIT]
    assert not long, "\n".join(long)


def test_every_model_is_declared_once_and_built_from_its_declaration():
    """The registry names each model's FMU script; nothing else keeps a list of models."""
    from hydrocosim.models import MODELS
    for spec in MODELS.values():
        script = ROOT / "fmu_src" / spec.script
        assert f"class {spec.name}(" in script.read_text(), spec.name
    names = sorted(MODELS)
    for path in [*(ROOT / "src" / "hydrocosim").rglob("*.py"), ROOT / "build_fmu.py", *(ROOT / "tests").glob("*.py")]:
        if path.is_relative_to(ROOT / "src" / "hydrocosim" / "models"):
            continue
        for line_no, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            listed = [n for n in names if f'"{n}"' in line]
            assert len(listed) < 3, f"{path.relative_to(ROOT)}:{line_no} lists models: {listed}"


@pytest.mark.skipif(shutil.which("ruff") is None and not (ROOT / ".venv").exists(), reason="ruff not installed")
def test_ruff_is_clean():
    done = subprocess.run([sys.executable, "-m", "ruff", "check", str(ROOT)], capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 0, done.stdout + done.stderr
