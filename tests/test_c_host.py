"""Hosts that are not Python, started with no environment: a minimal C FMI 2.0 host
(tests/c_host/fmi2_host.c), compiled with gcc against the FMI headers in fmpy's package data, run under
an empty environment (a minimal PATH only, as `env -i` gives), with nothing preloaded. Each FMU finds and
starts its Python itself (fmu_src/python_runtime.c)."""
import math
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException

from conftest import SEED
from fmu_helpers import Single
from hydrocosim.build import build_fmu, c_compiler, python_runtime_record
from hydrocosim.export import plan_export
from hydrocosim.master import co_simulate
from hydrocosim.models import MODELS as REGISTRY
from hydrocosim.physics.kinematics import cylinder_kinematics, rpy_matrix
from hydrocosim.scenario import load_scenario

HOST_SOURCE = Path(__file__).resolve().parent / "c_host" / "fmi2_host.c"
FMI_HEADERS = Path(fmpy.__file__).resolve().parent / "c-code"
BARE = {"PATH": "/usr/bin:/bin"}  # what `env -i PATH=/usr/bin:/bin` leaves: no venv, no Python variables

H = 1e-3
N_STEPS = 300
HELD = {"q": 1.396, "qd": 0.0, "u": 1e-8}  # held joint, valve opened towards the piston chamber
OUTPUTS = ("p1", "p2", "Q")
EXIT_FMI = 2  # fmi2_host's exit status when an FMI call fails
MODELS = [(name, spec.default_size) for name, spec in REGISTRY.items()]  # every model, built as by default

pytestmark = pytest.mark.skipif(c_compiler() is None, reason="no C compiler: the FMUs have no C layer")


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    """fmi2_host compiled with gcc."""
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.skip("gcc is not on PATH: cannot compile the C FMI 2.0 host")
    exe = tmp_path_factory.mktemp("c_host") / "fmi2_host"
    cmd = [gcc, "-std=c99", "-Wall", "-Wextra", "-Werror", "-O2", "-g", f"-I{FMI_HEADERS}", "-o", str(exe),
           str(HOST_SOURCE), "-ldl"]
    done = subprocess.run(cmd, capture_output=True, text=True)
    assert done.returncode == 0, f"{' '.join(cmd)} failed:\n{done.stdout}{done.stderr}"
    return exe


def unzipped(fmu, where):
    """The FMU unzipped into where, with its model description and value references."""
    with zipfile.ZipFile(fmu) as archive:
        archive.extractall(where)
    md = read_model_description(str(fmu))
    return {"fmu": fmu, "dir": where, "md": md, "vr": {v.name: v.valueReference for v in md.modelVariables},
            "start": {v.name: float(v.start) for v in md.modelVariables if v.start is not None and v.type == "Real"}}


@pytest.fixture(scope="module")
def units(fmu_dir, tmp_path_factory):
    """Every model's FMU, unzipped."""
    return {model: unzipped(build_fmu(model, size, fmu_dir), tmp_path_factory.mktemp(model))
            for model, size in MODELS}


@pytest.fixture(scope="module")
def cylinder(units):
    return units["HydraulicCylinder"]


def run_host(host, unit, values, outputs, cwd, n_steps=N_STEPS, name="unit", env=None, wrap=()):
    """fmi2_host on one unzipped FMU, in an empty environment unless told; values set in initialization mode."""
    md, vr = unit["md"], unit["vr"]
    cmd = [*wrap, str(host), str(unit["dir"]), md.coSimulation.modelIdentifier, md.guid, repr(H), str(n_steps),
           "--name", name]
    for key, value in values.items():
        cmd += ["--set", f"{vr[key]}={float(value)!r}"]
    if outputs:
        cmd += ["--out", ",".join(str(vr[key]) for key in outputs)]
    return subprocess.run(cmd, capture_output=True, text=True, env=BARE if env is None else env, cwd=cwd,
                          timeout=600)


def parse(stdout):
    return [[float(x) for x in line.split(",")] for line in stdout.splitlines()]


def in_process(fmu, values, outputs, n_steps=N_STEPS):
    """The same run through fmpy in this process: rows of (t, outputs...)."""
    rows = []
    with Single(fmu, inputs=values) as unit:
        for _ in range(n_steps):
            unit.step(H)
            rows.append([unit.time, *unit.get(*outputs)])
    return rows


def kinematics(par, q):
    """(s, s') of the cylinder with parameters par at joint angle q."""
    vec = lambda p: tuple(par[f"{p}[{i}]"] for i in (1, 2, 3))  # noqa: E731
    return cylinder_kinematics(q, vec("a"), vec("L"), vec("b"), par["d"], rpy_matrix(vec("rpy")))


def chamber_volume(par, q):
    """V = V1 + F1 s(q): the piston chamber volume."""
    return par["V1"] + par["F1"] * kinematics(par, q)[0]


def fill_time(par, q, u):
    """Time for the piston chamber to fill from p1_0 to p_supply through the opening u, joint held.

    With sd = 0, dp1/dt = (E/V) k sqrt(p_supply - p1), V = V1 + F1 s(q), k = mu |u| sqrt(2/rho):
    sqrt(p_supply - p1) falls linearly at E k / (2 V), so t_fill = 2 V sqrt(p_supply - p1_0) / (E k)
    (p1_0 = p_tank by default) and p1(t) = p_supply - (sqrt(p_supply - p1_0) - E k t / (2 V))^2.
    """
    v = chamber_volume(par, q)
    k = par["mu"] * abs(u) * math.sqrt(2.0 / par["rho"])
    rate = par["E"] * k / (2.0 * v)
    root0 = math.sqrt(par["p_supply"] - par["p1_0"])
    return root0 / rate, lambda t: par["p_supply"] - max(root0 - rate * t, 0.0) ** 2


def test_c_host_runs_cylinder_like_fmpy(host, cylinder, tmp_path):
    done = run_host(host, cylinder, HELD, OUTPUTS, tmp_path)
    assert done.returncode == 0, f"fmi2_host exited with {done.returncode}:\n{done.stderr}"
    c_rows = parse(done.stdout)
    assert len(c_rows) == N_STEPS and all(len(r) == 1 + len(OUTPUTS) for r in c_rows)
    py_rows = in_process(cylinder["fmu"], HELD, OUTPUTS)
    worst = max(abs(c - p) / max(abs(p), 1e-300) for cr, pr in zip(c_rows, py_rows) for c, p in zip(cr, pr))
    print(f"C host vs fmpy in-process: max relative difference {worst:.3g} over {N_STEPS} steps")
    assert worst <= 1e-12

    par = cylinder["start"]
    p_supply, p_tank = par["p_supply"], par["p_tank"]
    t, p1, p2 = ([r[i] for r in c_rows] for i in (0, 1, 2))
    assert t[-1] == pytest.approx(N_STEPS * H, rel=1e-12)
    # The working chamber fills to supply: analytic fill time about 0.3 s for these numbers.
    t_fill, exact = fill_time(par, HELD["q"], HELD["u"])
    assert 0.25 < t_fill < N_STEPS * H, t_fill
    assert all(b >= a for a, b in zip(p1, p1[1:])), "p1 must rise monotonically"
    assert max(p1) <= p_supply + 1.0 and abs(p1[-1] - p_supply) <= 1.0, p1[-1]
    first_full = next(ti for ti, p in zip(t, p1) if abs(p - p_supply) <= 1.0)
    assert abs(first_full - t_fill) <= H, (first_full, t_fill)
    # The whole trajectory matches the closed form (measured: 3e-8 Pa; the FMU's local error
    # bound is tolerance * p_supply = 1.5e-4 Pa per substep).
    assert max(abs(p - exact(ti)) for ti, p in zip(t, p1)) <= 100 * par["tolerance"] * p_supply
    assert all(p == pytest.approx(p_tank, abs=1e-6) for p in p2)  # the rod chamber stays at tank
    _, s_prime = kinematics(par, HELD["q"])
    for _, a, b, q_force in c_rows:  # Q = N s'(q), N = p1 F1 - p2 F2
        assert q_force == pytest.approx((a * par["F1"] - b * par["F2"]) * s_prime, rel=1e-12)


@pytest.mark.parametrize("model", [m for m, _ in MODELS])
def test_every_fmu_runs_with_its_defaults_in_an_empty_environment(host, units, tmp_path, model):
    """Nothing set, nothing in the environment: 100 steps of 1 ms with every real output finite and equal to
    what fmpy computes in this process; the start values are a valid operating point of each model."""
    unit = units[model]
    outputs = [v.name for v in unit["md"].modelVariables if v.causality == "output" and v.type == "Real"]
    done = run_host(host, unit, {}, outputs, tmp_path, n_steps=100)
    assert done.returncode == 0, f"{model}: fmi2_host exited with {done.returncode}:\n{done.stderr}"
    assert "[fmi2Error]" not in done.stderr and "[fmi2Warning]" not in done.stderr, done.stderr
    rows = np.array(parse(done.stdout))
    assert rows.shape == (100, 1 + len(outputs)) and np.all(np.isfinite(rows))
    fmpy_rows = np.array(in_process(unit["fmu"], {}, outputs, n_steps=100))
    # equal but for the clock: the C host steps from n h, fmpy's loop from a running sum of h
    assert np.allclose(rows, fmpy_rows, rtol=1e-12, atol=0.0)
    got = dict(zip(outputs, rows[-1, 1:]))
    start = unit["start"]
    if model == "HydraulicCylinder":  # closed valve at G1's q0: the chambers keep p1_0, p2_0 in positive volumes
        assert got["vol1"] > 0 and got["vol2"] > 0 and got["p1"] == start["p1_0"] and got["p2"] == start["p2_0"]
    elif model == "Mechanism":  # no torque, gravity normal to the plane: the arm rests at q0
        assert [got[f"q[{k}]"] for k in (1, 2, 3)] == [start[f"q0[{k}]"] for k in (1, 2, 3)]
    elif model == "ValveProgram":  # the paper's triangle at t = 0.1 s: u = 2 U t / tau
        assert got["u[1]"] == pytest.approx(2 * start["U"] * 0.1 / start["tau"], rel=1e-12)


def test_c_host_runs_the_seed_connected_in_an_empty_environment(host, units, tmp_path, fmu_dir, seed_reference):
    """The seed as its OSP export plans it (Jacobi with held inputs, the interface models connected), as a
    system of five FMU instances in the C host: the same as this project's master under the same
    semantics, and within 1e-3 rad of the monolithic reference over all 4 s at 1 ms."""
    scenario = plan_export(load_scenario(SEED), "osp").scenario
    outputs = ["arm.q[1]", "arm.q[2]", "arm.q[3]", "G1.p1", "G1.p2"]
    system = system_file(scenario, units, outputs, tmp_path / "seed.system")
    done = subprocess.run([str(host), "--system", str(system), repr(H), "4000"], capture_output=True, text=True,
                          env=BARE, cwd=tmp_path, timeout=600)
    assert done.returncode == 0, done.stderr
    rows = np.array(parse(done.stdout))
    assert rows.shape == (4000, 1 + len(outputs))
    master = co_simulate(scenario, fmu_dir=fmu_dir)
    for j, name in enumerate(outputs):
        diff = np.max(np.abs(rows[:, 1 + j] - master[name][1:])) / np.max(np.abs(master[name]))
        assert diff < 1e-8, (name, diff)
    err = max(np.max(np.abs(rows[:, 1 + k] - seed_reference[f"arm.q[{k + 1}]"][1:])) for k in range(3))
    print(f"C host, seed with interface models, 4 s at 1 ms: {err:.3g} rad from the reference")
    assert err < 1e-3


def system_file(scenario, units, outputs, path, overrides=None):
    """fmi2_host's system file of a scenario: its units with their values (and overrides {instance: {name:
    value}}), its connections and the outputs printed."""
    by_model = {inst.identifier: inst.model for inst in scenario.instances.values()}
    lines = []
    for inst in scenario.instances.values():
        unit = units[by_model[inst.identifier]]
        lines.append(f"unit {inst.name} {unit['dir']} {inst.identifier} {unit['md'].guid}")
        for name, value in {**inst.parameters, **inst.inputs, **(overrides or {}).get(inst.name, {})}.items():
            kind = "seti" if inst.variables[name].type == "Integer" else "set"
            lines.append(f"{kind} {inst.name} {unit['vr'][name]} {value!r}")
    vr = {inst.name: units[by_model[inst.identifier]]["vr"] for inst in scenario.instances.values()}
    lines += [f"connect {c.src[0]} {vr[c.src[0]][c.src[1]]} {c.dst[0]} {vr[c.dst[0]][c.dst[1]]}"
              for c in scenario.connections]
    lines += [f"out {o.split('.')[0]} {vr[o.split('.')[0]][o.split('.', 1)[1]]}" for o in outputs]
    path.write_text("\n".join(lines) + "\n")
    return path


def ignored(stderr):
    """(fmi2Discard, fmi2Error, fmi2Fatal) counts of fmi2_host --ignore-status's summary line."""
    found = re.search(r"ignored: (\d+) fmi2Discard, (\d+) fmi2Error, (\d+) fmi2Fatal", stderr)
    assert found, stderr[-2000:]
    return tuple(int(x) for x in found.groups())


def test_the_diverging_seed_stepped_on_to_4_s_with_every_status_ignored(host, units, tmp_path):
    """G2 and G3 with G1's geometry: the seed leaves its physics and a cylinder refuses a step. A host that
    ignores every status steps all five units on to 4 s and reads every output: the process lives, each
    instance in error answers each call with fmi2Error at once, and no value read is NaN."""
    scenario = plan_export(load_scenario(SEED), "osp").scenario
    g1 = scenario.instances["G1"].parameters
    geometry = {k: v for k, v in g1.items() if k.startswith(("a[", "b[", "L[")) or k == "d"}
    outputs = ["arm.q[1]", "arm.q[2]", "arm.q[3]", "G2.p1", "G3.p2", "G2.Q"]
    system = system_file(scenario, units, outputs, tmp_path / "diverging.system", {"G2": geometry, "G3": geometry})
    done = subprocess.run([str(host), "--system", str(system), repr(H), "4000", "--ignore-status"],
                          capture_output=True, text=True, env=BARE, cwd=tmp_path, timeout=600)
    assert done.returncode == 0, f"exit status {done.returncode} (negative = signal):\n{done.stderr[-3000:]}"
    rows = np.array(parse(done.stdout))
    assert rows.shape == (4000, 1 + len(outputs)) and np.all(np.isfinite(rows))
    discard, error, fatal = ignored(done.stderr)
    assert error > 4000 and discard == 0 and fatal == 0  # in error for most of the run, never fatal
    assert "the instance is in error since" in done.stderr and "Fatal py exception" not in done.stderr


def calls_command(host, unit):
    md, vr = unit["md"], unit["vr"]
    return [str(host), str(unit["dir"]), md.coSimulation.modelIdentifier, md.guid, repr(H), "200", "--name", "broken",
            "--set", f"{vr['V1']}=1e-06", *[x for k, v in HELD.items() for x in ("--set", f"{vr[k]}={v!r}")],
            "--out", ",".join(str(vr[k]) for k in OUTPUTS), "--ignore-status"]


def test_200_steps_after_the_first_error_each_refused_at_once(host, cylinder, tmp_path):
    """Every call after the refused initialization returns fmi2Error at once (200 doStep, 600 getReal), the last
    good values are read, and the process ends normally."""
    done = subprocess.run(calls_command(host, cylinder), capture_output=True, text=True, env=BARE, cwd=tmp_path,
                          timeout=600)
    assert done.returncode == 0, f"exit status {done.returncode} (negative = signal):\n{done.stderr[-3000:]}"
    rows = np.array(parse(done.stdout))
    assert rows.shape == (200, 1 + len(OUTPUTS)) and np.all(np.isfinite(rows))
    assert ignored(done.stderr) == (0, 1 + 200 + 200 * len(OUTPUTS), 0)
    assert done.stderr.count("doStep refused: the instance is in error since t = 0 s") == 200


@pytest.mark.skipif(shutil.which("strace") is None, reason="strace is not on PATH")
def test_a_c_host_thread_keeps_one_python_thread_state(host, cylinder, tmp_path):
    """The host's thread gets a Python thread state once, not one per call: pythonfmu's PyGILState_Ensure on a
    thread without one makes one (its frame stack a fresh mmap) and its Release deletes it (munmap). 300 steps
    of 1 doStep and 20 fmi2GetReal: about 6300 munmap calls without the kept state, a few dozen with it."""
    vr = cylinder["vr"]
    trace = tmp_path / "strace.txt"
    done = run_host(host, cylinder, HELD, ["p1"] * 20, tmp_path,
                    wrap=("strace", "-f", "-c", "-e", "trace=munmap", "-o", str(trace)))
    assert done.returncode == 0, done.stderr[-3000:]
    assert len(parse(done.stdout)) == N_STEPS and vr["p1"] is not None
    calls = [int(line.split()[3]) for line in trace.read_text().splitlines() if line.rstrip().endswith("munmap")]
    assert calls and calls[0] < N_STEPS, trace.read_text()


def test_c_host_reports_an_inconsistent_start(host, cylinder, tmp_path):
    """V1 = 1e-6 makes the piston chamber volume negative at q = 1.396: fmi2ExitInitializationMode returns
    fmi2Error with the cause; the host says so and exits non-zero without crashing."""
    values = dict(HELD, V1=1e-6)
    assert chamber_volume(dict(cylinder["start"], V1=1e-6), HELD["q"]) < 0.0
    done = run_host(host, cylinder, values, OUTPUTS, tmp_path)
    assert done.returncode == EXIT_FMI, f"exit status {done.returncode} (negative = signal):\n{done.stderr}"
    assert done.stdout == ""  # not a single step
    assert "fmi2ExitInitializationMode returned fmi2Error (3) at t = 0" in done.stderr, done.stderr
    assert "inconsistent initial configuration: chamber volume is not positive" in done.stderr
    assert "[fmi2Fatal]" not in done.stderr
    with pytest.raises(FMICallException, match="status 3"):  # fmpy in-process sees the same refusal
        Single(cylinder["fmu"], inputs=values)


def runtime_copy(unit, tmp_path, record=None):
    """A copy of an unzipped FMU whose resources/python_runtime.txt says record (None: removed)."""
    copy = dict(unit, dir=tmp_path / "fmu")
    shutil.copytree(unit["dir"], copy["dir"])
    path = copy["dir"] / "resources" / "python_runtime.txt"
    if record is None:
        path.unlink()
    else:
        path.write_text(record)
    return copy


def libpython():
    """The shared libpython this test's Python records for its FMUs."""
    record, found = python_runtime_record()
    if not found:
        pytest.skip("this Python has no shared libpython")
    return re.search(r"^library = (.+)$", record, re.M).group(1)


BOGUS = "version = 3.11\nhome = /nonexistent\nlibrary = /nonexistent/libpython3.11.so.1.0\n"


def test_python_found_by_override_and_by_pythonhome(host, cylinder, tmp_path):
    """Where the recorded Python is gone: HYDROCOSIM_PYTHON naming the library or the prefix, or PYTHONHOME,
    point the FMU to a Python; the results are those of the recorded one, bit for bit."""
    expected = run_host(host, cylinder, HELD, OUTPUTS, tmp_path, n_steps=20)
    assert expected.returncode == 0, expected.stderr
    moved = runtime_copy(cylinder, tmp_path, BOGUS.replace("3.11", f"{sys.version_info[0]}.{sys.version_info[1]}"))
    for extra in ({"HYDROCOSIM_PYTHON": libpython()}, {"HYDROCOSIM_PYTHON": sys.base_prefix},
                  {"PYTHONHOME": sys.base_prefix}):
        done = run_host(host, moved, HELD, OUTPUTS, tmp_path, n_steps=20, env=dict(BARE, **extra))
        assert done.returncode == 0, (extra, done.stderr)
        assert done.stdout == expected.stdout, extra


def test_legacy_preload_still_works(host, cylinder, tmp_path):
    """The old recipe (libpython in LD_PRELOAD, PYTHONHOME set): the layer starts the preloaded Python."""
    expected = run_host(host, cylinder, HELD, OUTPUTS, tmp_path, n_steps=20)
    env = dict(BARE, LD_PRELOAD=libpython(), PYTHONHOME=sys.base_prefix)
    done = run_host(host, cylinder, HELD, OUTPUTS, tmp_path, n_steps=20, env=env)
    assert done.returncode == 0 and done.stdout == expected.stdout, done.stderr


@pytest.mark.parametrize("record,env,says", [
    ("version = 9.99\nlibrary = /nonexistent/libpython9.99.so.1.0\n", {},
     ["no Python runtime for this FMU (built with Python 9.99)", "/nonexistent/libpython9.99.so.1.0 (no such file)",
      "libpython9.99.so.1.0 (", "set HYDROCOSIM_PYTHON to its libpython9.99.so or its installation prefix"]),
    (None, {"HYDROCOSIM_PYTHON": "/nonexistent/libpython.so"},
     ["HYDROCOSIM_PYTHON=/nonexistent/libpython.so names no usable libpython"]),
    (BOGUS, {"PYTHONHOME": "/tmp"}, ["PYTHONHOME=/tmp has no standard library of Python"]),
])
def test_no_usable_python_is_one_message_and_null(host, cylinder, tmp_path, record, env, says):
    """fmi2Instantiate returns NULL and logs what was looked for and how to point the FMU to a Python; the
    host process is not aborted."""
    moved = runtime_copy(cylinder, tmp_path, record)
    done = run_host(host, moved, HELD, OUTPUTS, tmp_path, n_steps=1, env=dict(BARE, **env))
    assert done.returncode == EXIT_FMI, done.stderr
    assert "fmi2Instantiate of unit returned NULL" in done.stderr
    for text in says:
        assert text in done.stderr, (text, done.stderr)


VALGRIND = shutil.which("valgrind")


@pytest.mark.skipif(VALGRIND is None, reason="valgrind is not installed (apt-get install valgrind)")
def test_no_invalid_access_under_valgrind_through_exit(host, units, tmp_path):
    """A full lifecycle of every FMU (instantiate, initialize, 20 steps, terminate, free, unload) and the
    process exit, in the C host under valgrind: no invalid read, write or free, nothing definitely lost.
    The exit is where pythonfmu's binary freed its interpreter state twice (a static-destruction-order
    use-after-free) before the C layer took its finalization over."""
    for model, unit in units.items():
        log = tmp_path / f"{model}.valgrind"
        done = run_host(host, unit, {}, [], tmp_path, n_steps=20,
                        wrap=[VALGRIND, "--error-exitcode=99", "--leak-check=full", f"--log-file={log}"])
        report = log.read_text()
        assert done.returncode == 0, (model, done.stderr, report[-3000:])
        assert "ERROR SUMMARY: 0 errors" in report, (model, report[-3000:])
        assert re.search(r"definitely lost: 0 bytes", report) or "All heap blocks were freed" in report, model


@pytest.mark.skipif(VALGRIND is None, reason="valgrind is not installed (apt-get install valgrind)")
def test_calls_after_the_first_error_under_valgrind(host, cylinder, tmp_path):
    """The 200 refused steps and their reads, terminate and free after fmi2Error, and the exit: 0 valgrind errors."""
    log = tmp_path / "after_error.valgrind"
    done = subprocess.run([VALGRIND, "--error-exitcode=99", "--leak-check=full", f"--log-file={log}",
                           *calls_command(host, cylinder)], capture_output=True, text=True, env=BARE, cwd=tmp_path,
                          timeout=900)
    report = log.read_text()
    assert done.returncode == 0, (done.stderr[-2000:], report[-3000:])
    assert "ERROR SUMMARY: 0 errors" in report, report[-3000:]
    assert ignored(done.stderr)[1] == 1 + 200 + 200 * len(OUTPUTS)
