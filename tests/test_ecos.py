"""The SSP export in ecos (Ecos-platform/ecos, `pip install ecospy`): its engine in this process and its command line
under an empty environment.

The export binds every component's values in one parameter set, which ecos applies by name. Each shipped scenario
then runs its first 0.1 s in ecos exchanging, at every step, the values this project's master exchanges on the
planned scenario (as libcosim does, tests/test_hosts.py), and the exports page's ecos command runs the seed's 4 s
within 1e-3 rad of the monolithic reference."""
import dataclasses
import importlib.util
import os
import re
import shutil
import subprocess
import sys
import time
import tomllib
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest

from conftest import ROOT, SEED
from hydrocosim.cli import main
from hydrocosim.export import SSD, SSP_PARAMETER_SET, SSV, plan_export
from hydrocosim.master import co_simulate
from hydrocosim.scenario import load_scenario

BRIEF = 0.1  # s of each shipped scenario: 100 steps keep the suite's time small
SHIPPED = sorted(p for p in (ROOT / "scenarios").glob("*.toml") if "study" not in tomllib.loads(p.read_text()))
AGREE = 1e-8  # relative, as libcosim against the master (tests/test_hosts.py)
CSV_DIGITS = 5e-7  # ecos's CSV writes 6 decimals (std::to_string)
ACCURATE = 1e-3  # rad over 0-4 s at 1 ms against the reference; measured 4.6e-4
DOC = ROOT / "docs" / "exports.md"
JOINTS = ["arm.q[1]", "arm.q[2]", "arm.q[3]"]
NO_ECOS = "(pip install ecospy; it needs libtbb.so.12, on Debian apt-get install libtbb12)"


@pytest.fixture(scope="module")
def ecospy():
    """ecospy in this process, or a skip saying why it cannot load."""
    saved = os.environ.get("PATH", "")
    try:
        import ecospy
    except (ImportError, OSError) as error:  # OSError: libecosc.so found without libtbb.so.12
        pytest.skip(f"ecospy cannot be imported: {error} {NO_ECOS}")
    finally:
        os.environ["PATH"] = saved  # ecospy puts its binaries first on PATH, for a proxyfmu not used here
    ecospy.EcosLib.set_log_level("warn")
    return ecospy


@pytest.fixture(scope="module")
def ecos_cli(tmp_path_factory):
    """The ecos command line ecospy ships (ecospy/binaries/ecos, installed without its execute bit) as an executable
    copy, or a skip saying why it cannot run under an empty environment."""
    spec = importlib.util.find_spec("ecospy")
    shipped = spec and Path(spec.submodule_search_locations[0]) / "binaries" / "ecos"
    if not shipped or not shipped.is_file():
        pytest.skip(f"no ecos command line: ecospy is not installed {NO_ECOS}")
    exe = tmp_path_factory.mktemp("ecos") / "ecos"
    shutil.copy(shipped, exe)
    exe.chmod(0o755)
    done = subprocess.run(["env", "-i", str(exe), "--version"], capture_output=True, text=True, timeout=60)
    if done.returncode != 0:
        pytest.skip(f"the ecos command line cannot run: {(done.stderr or done.stdout).strip()[-300:]} {NO_ECOS}")
    return exe


@pytest.fixture
def keep_sys_path():
    """ecos running pythonfmu FMUs in this process leaves their resources on sys.path."""
    saved = list(sys.path)
    yield
    sys.path[:] = saved


def export_ssp(capsys, scenario, out, fmu_dir, *flags):
    """hydrocosim export ssp; returns what it printed on stderr."""
    assert main(["export", "ssp", str(scenario), "--out", str(out), "--fmu-dir", str(fmu_dir), *map(str, flags)]) == 0
    return capsys.readouterr().err


def read_ecos_csv(path):
    """ecos's CSV ('instance::variable[REAL]' columns after 'iterations, time') as {instance.variable: values}."""
    with open(path) as f:
        header = f.readline().rstrip("\n").split(", ")  # names hold commas (table[3,2]); the separator is ", "
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {re.sub(r"\[[A-Z]+\]$", "", h).replace("::", ".", 1): data[:, i] for i, h in enumerate(header)}


def vector(name):
    """The vector a variable belongs to: 'arm.qd' of 'arm.qd[2]'."""
    return re.sub(r"\[\d+\]$", "", name)


def run_in_shell(args, cwd, ssp, **kw):
    """Run an ecos command line; removes the copy of the SSP that ecos 0.7 unpacks in /tmp and leaves there."""
    before = set(Path("/tmp").glob("ecos_ssp_*"))
    start = time.perf_counter()
    done = subprocess.run(args, cwd=cwd, capture_output=True, text=True, timeout=600, **kw)
    wall = time.perf_counter() - start
    ssd = zipfile.ZipFile(ssp).read("SystemStructure.ssd")
    for left in set(Path("/tmp").glob("ecos_ssp_*")) - before:
        if (left / "SystemStructure.ssd").is_file() and (left / "SystemStructure.ssd").read_bytes() == ssd:
            shutil.rmtree(left, ignore_errors=True)
    assert done.returncode == 0, (done.returncode, done.stdout[-2000:], done.stderr[-2000:])
    return wall


def run_ecos_cli(exe, ssp, step, steps, names):
    """`ecos simulate` on an SSP with the export's parameter set, under `env -i`, logging the named variables;
    {instance.variable: value after initialization and after each step}."""
    config = ssp.with_suffix(".csv.xml")
    components = {}
    for name in names:
        components.setdefault(name.split(".", 1)[0], []).append(name.split(".", 1)[1])
    listed = "".join(f'<ecos:component name="{c}">' + "".join(f'<ecos:variable name="{v}"/>' for v in vs)
                     + "</ecos:component>" for c, vs in components.items())
    config.write_text('<ecos:CsvConfig xmlns:ecos="http://github.com/Ecos-platform/libecos/resources/schema/CsvConfig">'
                      f"<ecos:components>{listed}</ecos:components></ecos:CsvConfig>")
    # ecos steps while time + step <= stop, its time a sum of steps: half a step more makes it take the last one
    run_in_shell(["env", "-i", str(exe), "simulate", "--path", ssp.name, "--stepSize", repr(step), "--stopTime",
                  repr((steps + 0.5) * step), "--parameterSet", SSP_PARAMETER_SET, "--csvConfig", config.name],
                 ssp.parent, ssp)
    return read_ecos_csv(ssp.with_suffix(".csv"))


def run_ecospy(ecospy, ssp, step, steps, names):
    """An SSP in ecospy's engine with the export's parameter set; {name: value after initialization and after each
    step}."""
    ids = [n.replace(".", "::", 1) for n in names]
    with ecospy.EcosSimulation(step_size=step, ssp_path=str(ssp)) as sim:
        assert sim.init(parameter_set=SSP_PARAMETER_SET), ecospy.EcosLib.get_last_error()
        rows = [[sim.get_real(i) for i in ids]]
        for _ in range(steps):
            sim.step()
            rows.append([sim.get_real(i) for i in ids])
        sim.terminate()
    return {n: np.array(col) for n, col in zip(names, zip(*rows))}


def test_the_ssp_export_binds_every_value_in_one_parameter_set_that_it_names(tmp_path, fmu_dir, capsys):
    ssp = tmp_path / "seed.ssp"
    said = export_ssp(capsys, SEED, ssp, fmu_dir)
    assert f"hydrocosim: parameter set '{SSP_PARAMETER_SET}'" in said and f"--parameterSet {SSP_PARAMETER_SET}" in said
    root = ElementTree.fromstring(zipfile.ZipFile(ssp).read("SystemStructure.ssd"))
    sets = {c.get("name"): [s.get("name") for s in c.iter(f"{{{SSV}}}ParameterSet")]
            for c in root.iter(f"{{{SSD}}}Component")}
    assert sets == {name: [SSP_PARAMETER_SET] for name in load_scenario(SEED).instances}
    assert f"--parameterSet {SSP_PARAMETER_SET}" in DOC.read_text()


@pytest.mark.parametrize("scenario", SHIPPED, ids=lambda p: p.stem)
def test_every_shipped_scenario_runs_in_ecos_as_in_libcosim(tmp_path, fmu_dir, scenario, ecospy, ecos_cli,
                                                            keep_sys_path, capsys, monkeypatch):
    """The default SSP export's first 0.1 s in ecospy and in the ecos command line. ecos reads the outputs again
    after it has set the next inputs, and a cylinder's pressures depend on its joint angle after a joint-model
    step; so each connection's input, which holds the output right after the step, is what is compared."""
    ssp = tmp_path / f"{scenario.stem}.ssp"
    export_ssp(capsys, scenario, ssp, fmu_dir, "--stop", BRIEF)
    sc = plan_export(load_scenario(scenario, stop_time=BRIEF), "ssp").scenario
    master = co_simulate(dataclasses.replace(sc, record=sorted({c.src for c in sc.connections})), fmu_dir=fmu_dir)
    steps = len(master.time) - 1
    pairs = {f"{c.dst[0]}.{c.dst[1]}": f"{c.src[0]}.{c.src[1]}" for c in sc.connections}
    monkeypatch.setenv("TMPDIR", str(tmp_path))  # where ecos unpacks the SSP, and leaves it
    got = run_ecospy(ecospy, ssp, sc.settings.step, steps, list(pairs))
    cli = run_ecos_cli(ecos_cli, ssp, sc.settings.step, steps, list(pairs))
    assert len(cli["time"]) == steps + 1
    for dst, src in pairs.items():
        # relative to the vector the value belongs to (arm.qd[1..3]): a joint at rest carries only the rounding
        # of the hosts' time sums (ecos adds the steps up)
        scale = max(max(np.max(np.abs(master[s])) for s in pairs.values() if vector(s) == vector(src)), 1e-12)
        assert np.max(np.abs(got[dst] - master[src])) <= AGREE * scale, (dst, src)
        assert np.max(np.abs(cli[dst] - master[src])) <= AGREE * scale + CSV_DIGITS, (dst, src)
    assert steps == round(BRIEF / sc.settings.step)


def test_the_ecos_command_of_the_exports_page_runs_the_seed_4s_near_the_reference(tmp_path, fmu_dir, ecos_cli,
                                                                                   seed_reference, capsys):
    """The page's ecos block, pasted as it is (tests/test_docs.py leaves it to this test: the seed's 4 s once)."""
    code = [c for _, c in re.findall(r"^```(sh)\n(.*?)^```", DOC.read_text(), re.M | re.S) if "--parameterSet" in c]
    assert len(code) == 1 and "env -i" in code[0] and f"--parameterSet {SSP_PARAMETER_SET}" in code[0]
    export_ssp(capsys, SEED, tmp_path / "seed.ssp", fmu_dir)
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}")
    wall = run_in_shell(["bash", "-e", "-o", "pipefail", "-c", code[0]], tmp_path, tmp_path / "seed.ssp", env=env)
    got = read_ecos_csv(tmp_path / "seed.csv")
    assert len(got["time"]) == len(seed_reference.time)
    err = max(float(np.max(np.abs(got[j] - seed_reference[j]))) for j in JOINTS)
    print(f"ecos command line, default SSP export of the seed, 4 s at 1 ms: {err:.3g} rad from the reference "
          f"({wall:.1f} s)")
    assert err < ACCURATE, err


def test_ecospy_runs_the_seed_4s_near_the_reference(tmp_path, fmu_dir, ecospy, keep_sys_path, seed_reference,
                                                   capsys, monkeypatch):
    """The seed's default SSP export, 4 s at 1 ms in ecospy's engine, with the export's one parameter set."""
    export_ssp(capsys, SEED, tmp_path / "seed.ssp", fmu_dir)
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    steps = len(seed_reference.time) - 1
    got = run_ecospy(ecospy, tmp_path / "seed.ssp", 1e-3, steps, JOINTS)
    err = max(float(np.max(np.abs(got[j] - seed_reference[j]))) for j in JOINTS)
    print(f"ecospy, default SSP export of the seed, 4 s at 1 ms: {err:.3g} rad from the reference")
    assert err < ACCURATE, err
