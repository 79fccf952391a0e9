"""The commands of docs/exports.md, pasted as they are: each ```sh and ```python block runs, in order, in a
scratch copy of the repository's scenarios and C host, with this environment's `hydrocosim` and `fmpy`."""
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

from conftest import ROOT

DOC = ROOT / "docs" / "exports.md"


def blocks(path):
    """(language, code) of every fenced block tagged sh or python."""
    return re.findall(r"^```(sh|python)\n(.*?)^```", path.read_text(), re.M | re.S)


def test_every_command_of_the_exports_page_runs(tmp_path, seed_reference):
    found = blocks(DOC)
    assert [lang for lang, _ in found].count("python") == 3 and len(found) >= 6
    for folder in ("scenarios", "tests/c_host"):
        shutil.copytree(ROOT / folder, tmp_path / folder)
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}")
    for lang, code in found:
        if lang == "sh" and "valgrind" in code and shutil.which("valgrind") is None:
            continue
        if lang == "sh" and "--parameterSet" in code:
            continue  # tests/test_ecos.py runs it and checks it against the reference: the seed's 4 s in ecos once
        cmd = ["bash", "-e", "-o", "pipefail", "-c", code] if lang == "sh" else [sys.executable, "-c", code]
        done = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900)
        assert done.returncode == 0, f"{lang} block failed:\n{code}\n{done.stdout[-2000:]}{done.stderr[-2000:]}"
        if lang == "python":
            q = [float(x) for x in re.findall(r"-?\d+\.\d+(?:e-?\d+)?", done.stdout.split("q at 4 s:")[1])][-3:]
            final = [seed_reference[f"arm.q[{k}]"][-1] for k in (1, 2, 3)]
            assert max(abs(a - b) for a, b in zip(q, final)) < 1e-3, (q, final)
    for name in ("cylinder.csv", "cylinder_c.csv", "cylinder_preload.csv"):
        assert (tmp_path / name).stat().st_size > 0, name
    assert (tmp_path / "cylinder_c.csv").read_text() == (tmp_path / "cylinder_preload.csv").read_text()


def layout():
    readme = (ROOT / "README.md").read_text()
    return readme[readme.index("## Layout"):]


def test_readme_is_short_links_every_docs_page_and_each_page_says_what_it_is_for():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 150
    for page in sorted((ROOT / "docs").glob("*.md")):
        assert f"docs/{page.name}" in readme, f"README does not link docs/{page.name}"
        if page.name not in ("bench_masters.md", "convergence_table.md"):  # generated tables, linked from pages
            assert "What this page is for" in page.read_text().split("\n\n")[1], page.name


def test_readme_layout_names_every_source_file():
    text = layout()
    names = [p.name for p in (ROOT / "fmu_src").iterdir() if p.suffix in (".py", ".c", ".h")]
    names += [p.name for p in (ROOT / "src" / "hydrocosim").glob("*.py") if p.name != "__init__.py"]
    names += [p.stem for p in (ROOT / "src" / "hydrocosim" / "master").glob("*.py") if p.name != "__init__.py"]
    names += [p.stem for p in (ROOT / "src" / "hydrocosim" / "physics").glob("*.py") if p.name != "__init__.py"]
    missing = [n for n in names if n not in text]
    assert not missing, missing
    for folder in ("fmu_src/", "src/hydrocosim/", "physics/", "models/", "master/", "scenarios/", "benchmarks/",
                   "docs/", "tests/"):
        assert folder in text


def test_nothing_a_user_needs_points_outside_the_project():
    tracked = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True).stdout.split()
    for name in tracked:
        path = ROOT / name
        if path.suffix in (".md", ".py", ".toml", ".c", ".h") and path.is_file():
            assert "../" + "shared" not in path.read_text(errors="replace"), name
