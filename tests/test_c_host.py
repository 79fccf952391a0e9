"""A host that is not Python: a minimal C FMI 2.0 host (tests/c_host/fmi2_host.c), compiled with
gcc against the FMI headers in fmpy's package data, runs the HydraulicCylinder FMU with nothing
but libpython preloaded, as the README documents for such hosts."""
import math
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import fmpy
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException

from fmu_helpers import Single
from hydrocosim.build import c_compiler
from hydrocosim.physics.kinematics import cylinder_kinematics, rpy_matrix

HOST_SOURCE = Path(__file__).resolve().parent / "c_host" / "fmi2_host.c"
FMI_HEADERS = Path(fmpy.__file__).resolve().parent / "c-code"

H = 1e-3
N_STEPS = 300
HELD = {"q": 1.396, "qd": 0.0, "u": 1e-8}  # held joint, valve opened towards the piston chamber
OUTPUTS = ("p1", "p2", "Q")
EXIT_FMI = 2  # fmi2_host's exit status when an FMI call fails


def libpython():
    """libpython's path, built exactly like the README's LD_PRELOAD line."""
    return os.path.join(sysconfig.get_config_var("LIBDIR"), sysconfig.get_config_var("LDLIBRARY"))


def host_env(preload=True):
    """The inherited environment plus what a non-Python host needs for a pythonfmu FMU."""
    env = dict(os.environ)
    if preload:
        env["LD_PRELOAD"] = libpython()
    # PYTHONHOME: pythonfmu's binary calls Py_Initialize without naming a program, so the embedded
    # interpreter derives its prefix (stdlib, lib-dynload) from the first `python3` on PATH, not
    # from the libpython that is loaded. When that is another installation (e.g. /usr/bin/python3
    # while the tests run as /work/venv/bin/python without an activated venv) the preloaded
    # libpython imports a foreign stdlib and instantiation fails ("No module named 'math'").
    # Pointing PYTHONHOME at the installation that owns the preloaded libpython makes the host
    # independent of PATH. (The FMU bundles pythonfmu and its physics core in its resources and needs
    # only the stdlib, so the venv's site-packages are not needed.)
    env["PYTHONHOME"] = sys.base_prefix
    return env


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    """fmi2_host compiled with gcc."""
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.skip("gcc is not on PATH: cannot compile the C FMI 2.0 host")
    exe = tmp_path_factory.mktemp("c_host") / "fmi2_host"
    cmd = [gcc, "-std=c99", "-Wall", "-Wextra", "-Werror", "-O2", f"-I{FMI_HEADERS}", "-o", str(exe),
           str(HOST_SOURCE), "-ldl"]
    done = subprocess.run(cmd, capture_output=True, text=True)
    assert done.returncode == 0, f"{' '.join(cmd)} failed:\n{done.stdout}{done.stderr}"
    return exe


@pytest.fixture(scope="module")
def cylinder(fmu_dir, tmp_path_factory):
    """The HydraulicCylinder FMU, unzipped, with its model description."""
    fmu = fmu_dir / "HydraulicCylinder.fmu"
    unzipped = tmp_path_factory.mktemp("HydraulicCylinder")
    with zipfile.ZipFile(fmu) as archive:
        archive.extractall(unzipped)
    md = read_model_description(str(fmu))
    return {"fmu": fmu, "dir": unzipped, "md": md,
            "vr": {v.name: v.valueReference for v in md.modelVariables},
            "start": {v.name: float(v.start) for v in md.modelVariables if v.start is not None}}


def run_host(host, cylinder, values, outputs, cwd, n_steps=N_STEPS, preload=True, name="unit"):
    """Run fmi2_host on the unzipped cylinder; values by name are set in initialization mode."""
    md, vr = cylinder["md"], cylinder["vr"]
    cmd = [str(host), str(cylinder["dir"]), md.coSimulation.modelIdentifier, md.guid, repr(H),
           str(n_steps), "--name", name]
    for key, value in values.items():
        cmd += ["--set", f"{vr[key]}={float(value)!r}"]
    cmd += ["--out", ",".join(str(vr[key]) for key in outputs)]
    return subprocess.run(cmd, capture_output=True, text=True, env=host_env(preload), cwd=cwd,
                          timeout=300)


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


def kinematics(par, q):
    """(s, s') of the cylinder with parameters par at joint angle q."""
    vec = lambda p: tuple(par[f"{p}[{i}]"] for i in (1, 2, 3))
    return cylinder_kinematics(q, vec("a"), vec("L"), vec("b"), par["d"], rpy_matrix(vec("rpy")))


def chamber_volume(par, q):
    """V = V1 + F1 s(q): the piston chamber volume."""
    return par["V1"] + par["F1"] * kinematics(par, q)[0]


def test_c_host_runs_cylinder_like_fmpy(host, cylinder, tmp_path):
    done = run_host(host, cylinder, HELD, OUTPUTS, tmp_path)
    assert done.returncode == 0, f"fmi2_host exited with {done.returncode}:\n{done.stderr}"
    c_rows = parse(done.stdout)
    assert len(c_rows) == N_STEPS and all(len(r) == 1 + len(OUTPUTS) for r in c_rows)

    py_rows = in_process(cylinder["fmu"], HELD, OUTPUTS)
    worst = 0.0
    for c_row, py_row in zip(c_rows, py_rows):
        for c, p in zip(c_row, py_row):
            worst = max(worst, abs(c - p) / max(abs(p), 1e-300))
    print(f"C host vs fmpy in-process: max relative difference {worst:.3g} over {N_STEPS} steps")
    assert worst <= 1e-9

    par = cylinder["start"]
    p_supply, p_tank = par["p_supply"], par["p_tank"]
    t = [r[0] for r in c_rows]
    p1 = [r[1] for r in c_rows]
    p2 = [r[2] for r in c_rows]
    assert t[-1] == pytest.approx(N_STEPS * H, rel=1e-12)

    # The working chamber fills to supply: analytic fill time about 0.3 s for these numbers.
    t_fill, exact = fill_time(par, HELD["q"], HELD["u"])
    assert chamber_volume(par, HELD["q"]) > 0.0
    assert 0.25 < t_fill < N_STEPS * H, t_fill
    assert p1[0] > par["p1_0"]
    assert all(b >= a for a, b in zip(p1, p1[1:])), "p1 must rise monotonically"
    assert all(b > a for a, b in zip(p1, p1[1:]) if b < p_supply - 1.0), \
        "p1 must rise strictly while below supply"
    assert max(p1) <= p_supply + 1.0
    assert abs(p1[-1] - p_supply) <= 1.0, p1[-1]
    first_full = next(ti for ti, p in zip(t, p1) if abs(p - p_supply) <= 1.0)
    assert abs(first_full - t_fill) <= H, (first_full, t_fill)
    # The whole trajectory matches the closed form (measured: 3e-8 Pa; the FMU's local error
    # bound is tolerance * p_supply = 1.5e-4 Pa per substep).
    assert max(abs(p - exact(ti)) for ti, p in zip(t, p1)) <= 100 * par["tolerance"] * p_supply
    # Rod chamber: connected to tank and starting at tank pressure, it stays there.
    assert all(p == pytest.approx(p_tank, abs=1e-6) for p in p2)
    # Q = N s'(q), N = p1 F1 - p2 F2.
    _, s_prime = kinematics(par, HELD["q"])
    for _, a, b, q_force in c_rows:
        assert q_force == pytest.approx((a * par["F1"] - b * par["F2"]) * s_prime, rel=1e-12)


def test_c_host_reports_refused_step(host, cylinder, tmp_path):
    """V1 = 1e-6 makes the piston chamber volume negative at q = 1.396: fmi2DoStep is refused
    with fmi2Error (fmi2Discard without the status layer) and a logged cause; the host says so and
    exits non-zero without crashing."""
    values = dict(HELD, V1=1e-6)
    assert chamber_volume(dict(cylinder["start"], V1=1e-6), HELD["q"]) < 0.0
    done = run_host(host, cylinder, values, OUTPUTS, tmp_path)
    assert done.returncode == EXIT_FMI, f"exit status {done.returncode} (negative = signal):\n{done.stderr}"
    assert done.stdout == ""  # not a single step completed
    status = "fmi2Error (3)" if c_compiler() else "fmi2Discard (2)"
    assert f"fmi2DoStep returned {status} at t = 0" in done.stderr, done.stderr
    assert "volume" in done.stderr
    assert "[fmi2Fatal]" not in done.stderr and "teardown" not in done.stderr, done.stderr

    # fmpy in-process sees the same refusal and the same message.
    with Single(cylinder["fmu"], inputs=values) as unit:
        with pytest.raises(FMICallException, match=f"status {3 if c_compiler() else 2}"):
            unit.step(H)
        message = unit.slave.last_error()
    assert "volume" in message
    assert message in done.stderr


def test_c_host_without_libpython_fails_to_load(host, cylinder, tmp_path):
    """Why the README's LD_PRELOAD is needed: pythonfmu's binary has undefined Python C API
    symbols and no DT_NEEDED entry for libpython, so a plain C host cannot even load it. With the
    status layer the FMU's library loads and fmi2Instantiate returns NULL, logging why."""
    env_preload = os.environ.get("LD_PRELOAD", "")
    if "libpython" in env_preload:
        pytest.skip("libpython is already preloaded into this test run")
    done = run_host(host, cylinder, HELD, OUTPUTS, tmp_path, n_steps=1, preload=False)
    assert done.returncode == (EXIT_FMI if c_compiler() else 1), done.stderr
    assert "cannot load" in done.stderr and "undefined symbol: " in done.stderr, done.stderr
