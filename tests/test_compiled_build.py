"""The compiled build of the physics core against the pure one: the compiled FMUs carry the extension modules and
run them, give the pure build's results, and fall back to the pure modules, saying so, where the compiled ones do
not import. Each run is a process of its own: the FMUs' core package is cached by name for the whole process."""
import hashlib
import importlib.util
import json
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from hydrocosim import build
from hydrocosim.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SEED = ROOT / "scenarios" / "seed_three_link.toml"
IMPEDANCE = ROOT / "scenarios" / "seed_three_link_impedance.toml"  # the same units, across interface models
STOP = 0.5

needs_compiler = pytest.mark.skipif(build.c_compiler() is None or importlib.util.find_spec("Cython") is None,
                                    reason="no C compiler or Cython: no compiled build")

RUN = r"""
import json, sys
import numpy as np
from hydrocosim import fmi2
from hydrocosim.master import co_simulate
from hydrocosim.scenario import load_scenario
seed, stop, fmus, out = sys.argv[1], float(sys.argv[2]), json.loads(sys.argv[3]), sys.argv[4]
archive = fmi2.FmuArchive(fmus["G1"])
probes = [fmi2.FmuInstance(archive, f"probe{i}") for i in range(2)]
for p in probes:  # pythonfmu hands on what an instance logged at its instantiation with its next call
    p.enter_initialization(0.0, stop)
logs = [list(p.messages) for p in probes]
for p in probes:
    p.free()
results = co_simulate(load_scenario(seed, stop_time=stop), fmus=fmus)
core = sys.modules["hydrocosim_fmu_core"]
physics = {n: m.__file__ for n, m in sys.modules.items() if n.startswith("hydrocosim_fmu_core.physics.")}
unrolled = sys.modules["hydrocosim_fmu_core.physics.unrolled"]
physics["planar3"] = unrolled.planar_mass_and_bias_for(3).__module__
physics["rate3"] = unrolled.planar_rate_and_terms_for(3).__module__
np.save(out, np.column_stack([results.time, results.values]))
print(json.dumps({"core": core.core, "fallback": core.fallback, "physics": physics, "logs": logs}))
"""


def _run(fmus, out, stop=STOP, scenario=SEED):
    """Run the seed on the FMU files in a fresh process: (its values, what it says of the core)."""
    done = subprocess.run([sys.executable, "-c", RUN, str(scenario), str(stop), json.dumps({k: str(v) for k, v in
                          fmus.items()}), str(out)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    return np.load(out), json.loads(done.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def builds(tmp_path_factory):
    scenario = load_scenario(SEED, stop_time=STOP)
    pure_dir, compiled_dir = tmp_path_factory.mktemp("pure"), tmp_path_factory.mktemp("compiled")
    pure = build.fmu_paths(scenario, pure_dir, pure=True)
    compiled = build.fmu_paths(scenario, compiled_dir, pure=False)
    return tmp_path_factory, pure, compiled


@pytest.fixture(scope="module")
def pure_run(builds):
    """The seed's values and what the run said, on the pure build."""
    tmp, pure, _ = builds
    return _run(pure, tmp.mktemp("run") / "pure.npy")


def _compiled_members(fmu):
    with zipfile.ZipFile(fmu) as z:
        return [n for n in z.namelist() if f"/{build.COMPILED}/" in n]


def test_digest_tells_pure_from_compiled(tmp_path):
    """A cached FMU of one kind is not reused for the other: the digests differ."""
    script, _ = build._stage("HydraulicCylinder", None, tmp_path)
    key = build.core_build(pure=False) or "a compiled build's key"
    assert build._digest(tmp_path, "HydraulicCylinder", None, None) != \
        build._digest(tmp_path, "HydraulicCylinder", None, key)
    assert build.core_build(pure=True) is None


@needs_compiler
def test_compiled_fmu_runs_the_compiled_core_like_the_pure_one(builds, pure_run):
    tmp, pure, compiled = builds
    names = build.compiled_modules()
    assert names and {"hydraulics", "kinematics"} <= set(names)
    for instance, fmu in compiled.items():
        members = _compiled_members(fmu)
        assert sorted(Path(m).name for m in members) == \
            sorted(["SHA256SUMS"] + [f"{name}{build._extension_suffix()}" for name in names]), instance
        assert not _compiled_members(pure[instance])
        assert fmu.stat().st_size > pure[instance].stat().st_size
    pure_values, pure_said = pure_run
    compiled_values, compiled_said = _run(compiled, tmp.mktemp("run") / "compiled.npy")
    assert pure_said["core"] == "pure" and pure_said["fallback"] is None
    assert compiled_said["core"] == "compiled" and compiled_said["fallback"] is None
    for name in names:  # the extension modules, not the .py beside them
        assert compiled_said["physics"][f"hydrocosim_fmu_core.physics.{name}"].endswith(build._extension_suffix())
        assert pure_said["physics"].get(f"hydrocosim_fmu_core.physics.{name}", ".py").endswith(".py")
    for generated in ("planar3", "rate3"):
        assert compiled_said["physics"][generated] == "hydrocosim_fmu_core.physics.unrolled_compiled"
        assert pure_said["physics"][generated] is None  # the generated Python of physics.unrolled
    assert not any("compiled physics" in text for log in compiled_said["logs"] for _, text in log)
    assert pure_values.shape == compiled_values.shape and pure_values.shape[0] == round(STOP / 1e-3) + 1
    scale = np.maximum(np.abs(pure_values), 1e-300)
    assert np.max(np.abs(compiled_values - pure_values) / scale) <= 1e-12
    assert np.array_equal(compiled_values, pure_values)  # bit for bit, as measured (docs/fmus.md)


SCALARS = r"""
import json, math, random, sys, types, zipfile
folder = sys.argv[2]
zipfile.ZipFile(sys.argv[1]).extractall(folder)
sys.path.insert(0, folder + "/resources")
import hydrocosim_fmu_core as core
from hydrocosim_fmu_core.physics import chambers, fluid, kinematics, rod, stiff, valve
from hydrocosim.physics import fluid as pure_fluid, kinematics as pure_kinematics, rod as pure_rod, valve as pure_valve
from hydrocosim.physics import chambers as pure_chambers, stiff as pure_stiff
from hydrocosim.models import MODELS
rng = random.Random(7)

def number(scale=1.0):
    return rng.choice([0.0, -0.0, 1.0, scale * rng.uniform(-3.0, 3.0), scale * 10.0 ** rng.uniform(-8, 8),
                       -scale * 10.0 ** rng.uniform(-8, 8)])

def positive(scale=1.0):
    return scale * 10.0 ** rng.uniform(-3, 3)

def friction():  # a rod speed within a few Stribeck speeds, where exp(-(v / v_S)^2) counts
    v_stribeck = positive(0.01)
    return [v_stribeck * rng.uniform(-4.0, 4.0), positive(), positive(), positive(), v_stribeck, positive(1e-3)]

BASE = dict({var.name: var.start for var in MODELS["HydraulicCylinder"].declare()}, F1=0.0143, F2=0.0124, V1=0.0099,
            V2=0.0087, E=1.4e9, p_supply=2e7, p_tank=5e5, V_line1=2e-3, V_line2=2e-3, E_line=5e9, air_fraction=0.005,
            p_relief1=2.8e7, p_relief2=2.8e7, G_relief=1e-8, G_int=1e-13, G_ext1=1e-14, tau_valve=0.02,
            omega_valve=300.0, zeta_valve=0.7, Q_rated=2.5e-3, u_rated=1e-4, dp_rated=1e6, overlap=1e-6)

def balance():  # the general chamber balance's arguments, its switches drawn (the excavator's cylinder data)
    par = dict(BASE, valve_order=rng.choice([0, 1, 2]), cavitation=rng.choice([0, 1]), check_valve=rng.choice([0, 1]),
               flow_sharing=rng.choice([0, 1]), p_LS_max=rng.choice([0.0, positive(1e7)]),
               V_dead=rng.choice([0.0, 1e-3]), Re_crit=rng.choice([0.0, 10.0]), p_transition=rng.choice([0.0, 1e4]),
               u_sat=rng.choice([0.0, 5e-5]))
    spool = [number(1e-5), number(1e-3)][:par["valve_order"]]
    return [[number(1e7), number(1e7)], number(0.1), number(), spool, number(1e-5), par]

def pair():  # a step of the two-state W-method on a linear f: pivots either way, zero and signed-zero entries
    return [lambda t, y: [-3e3 * y[0] + 1e2 * y[1] + t, 2e2 * y[0] - 5e4 * y[1] - 0.0], number(),
            [number(1e6), number(1e6)], rng.choice([1e-3, 1e-5, positive()]),
            [[number(1e6), number(1e6)], [number(1e6), number(1e6)]], [number(), number()], [number(1e6), number(1e6)]]

def damped():  # a kick's v_free and weight, then JointDamping's arguments and a joint rate
    fr = friction()
    stops = rng.choice([None, (-0.1, 0.1, positive(1e9), positive(1e5))])
    return [fr[0] * rng.uniform(-3.0, 3.0), positive(1e-3), number(0.1), rng.uniform(-2.0, 2.0), fr[1:], stops, fr[0]]

CASES = {  # function name -> arguments
    "rod.friction_force": friction,
    "rod.friction_slope": friction,
    "rod.end_stop_force": lambda: [number(0.1), number(), -0.1, 0.1, positive(1e9), positive(1e5)],
    "rod.end_stop_damping": lambda: [number(0.1), number(), -0.1, 0.1, positive(1e9), positive(1e5)],
    "rod.end_stop_damping_slope": lambda: [number(0.1), number(), -0.1, 0.1, positive(1e9), positive(1e5)],
    "fluid.effective_bulk_modulus": lambda: [number(1e6), positive(1e9), rng.choice([0.0, 0.01, 0.3]), 1.013e5,
                                             rng.choice([1.0, 1.4, 0.5, 0.25]), rng.choice([0.0, positive(1e9)])],
    "fluid.effective_bulk_modulus_slope": lambda: [number(1e6), positive(1e9), rng.choice([0.0, 0.01, 0.3]), 1.013e5,
                                                   rng.choice([1.0, 1.4, 0.5]), rng.choice([0.0, positive(1e9)])],
    "valve.regularized_orifice_flow": lambda: [positive(1e-5), number(1e6), number(1e6),
                                               rng.choice([0.0, positive(1e4)])],
    "valve.regularized_orifice_slope": lambda: [positive(1e-5), number(1e6), number(1e6), positive(1e4)],
    "valve.transition_pressure": lambda: [rng.choice([0.0, positive(1e-5)]), 0.7, 850.0, positive(1e-5), 10.0],
    "valve.edge_coefficient": lambda: [0.7, 850.0, rng.choice([0.0, positive(1e-3)]), positive(1e-3), positive(1e6)],
    "valve.edge_areas": lambda: [number(1e-5), number(1e-6)],
    "valve.bypass_area": lambda: [number(1e-5), rng.choice([0.0, positive(1e-5)]), positive(1e-5)],
    "kinematics.rod_force": lambda: [number(1e6), number(1e6), positive(1e-4), positive(1e-4)],
    "chambers.chamber_rates": balance,
    "chambers.chamber_linearization": balance,
    "stiff.rosenbrock23_pair_step": pair,
    "kick.damping": lambda: damped()[2:],
    "kick.kick": damped,
    "balance.step": lambda: [[rng.uniform(1e4, 3e7), rng.uniform(1e4, 3e7)], rng.uniform(-0.1, 0.1),
                             rng.uniform(-0.5, 0.5)] + balance()[3:] + [rng.choice([1e-3, 1e-4]),
                                                                        rng.choice([None, 1e-4]), positive(100.0)],
}

def kicks(m):  # the rod's damping force and the backward-Euler kick under it
    return types.SimpleNamespace(damping=lambda s, sp, fr, stops, rate: m.JointDamping(s, sp, fr, stops)(rate),
                                 kick=lambda v, w, s, sp, fr, stops, _: m.dissipative_kick(
                                     v, w, m.JointDamping(s, sp, fr, stops)))
def held(ch, st):  # a step of the general balance over h by the W-method (at most 5000 substeps), first substep sub
    def step(p, s, sd, spool, u, par, h, sub, atol):
        b = ch.HeldBalance(s, sd, spool, u, par)
        return st.integrate_stiff_fsal(b.rates, p, h, [atol] * 2, b.linearization, sub, b.project, 5000)
    return types.SimpleNamespace(step=step)
modules = {"rod": (rod, pure_rod), "fluid": (fluid, pure_fluid), "valve": (valve, pure_valve),
           "kinematics": (kinematics, pure_kinematics), "chambers": (chambers, pure_chambers),
           "stiff": (stiff, pure_stiff), "kick": (kicks(rod), kicks(pure_rod)),
           "balance": (held(chambers, stiff), held(pure_chambers, pure_stiff))}
differ = []
for name, args in CASES.items():
    module, function = name.split(".")
    compiled, pure = (getattr(m, function) for m in modules[module])
    for _ in range({"rod": 100000, "kick": 20000, "balance": 300}.get(module, 4000)):
        a = args()
        results = []
        for f in (compiled, pure):
            try:
                results.append(repr(f(*a)))
            except (ArithmeticError, ValueError) as error:
                results.append(type(error).__name__)
        if results[0] != results[1]:
            differ.append([name, a, results])
print(json.dumps({"core": core.core, "files": {m: getattr(mod[0], "__file__", "") for m, mod in modules.items()
                            if m not in ("kick", "balance")},
                  "differ": differ[:5], "count": len(differ)}))
"""


@needs_compiler
def test_typed_scalar_functions_give_the_pure_ones_bits(builds, tmp_path):
    """The physics functions typed with C doubles (also the general chamber balance, a step of it by the W-method
    through HeldBalance, the two-state W-method step, the rod's JointDamping and the kick under it), called in
    the compiled core and in the pure module on the same random arguments (zeros, signed zeros, magnitudes from
    1e-8 to 1e8, whole and fractional exponents): the same value to the last bit, or the same exception. It fails
    where the C compiler folds pow(x, 2.0) into x * x (about one friction value in 20000 differs then in its last
    bit)."""
    _, _, compiled = builds
    done = subprocess.run([sys.executable, "-c", SCALARS, str(compiled["G1"]), str(tmp_path / "unzipped")],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    said = json.loads(done.stdout.strip().splitlines()[-1])
    assert said["core"] == "compiled"
    assert all(path.endswith(build._extension_suffix()) for path in said["files"].values()), said["files"]
    assert said["count"] == 0, said["differ"]


def _rewritten(fmus, folder, change):
    """Copies of the FMU files in folder, each member's bytes through change(member name, bytes)."""
    out = {}
    for instance, fmu in fmus.items():
        target = folder / fmu.name
        if not target.exists():
            with zipfile.ZipFile(fmu) as old, zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as new:
                for info in old.infolist():
                    new.writestr(info, change(info.filename, old.read(info)))
        out[instance] = target
    return out


def _fallen_back(said, why):
    assert said["core"] == "pure" and why in said["fallback"], said["fallback"]
    assert said["physics"].pop("planar3") is None and said["physics"].pop("rate3") is None
    assert said["physics"] and all(path.endswith(".py") for path in said["physics"].values())
    for log in said["logs"]:  # every instance says it once, as a warning
        fallbacks = [(status, text) for status, text in log if "compiled physics modules did not import" in text]
        assert len(fallbacks) == 1 and fallbacks[0][0] == "WARNING", log


@needs_compiler
def test_truncated_compiled_module_falls_back_to_pure(builds, pure_run):
    """A truncated extension module in the FMU (a damaged copy, which would end the process if it were loaded):
    the pure modules run, each instance logs it once, and the results are the pure build's."""
    tmp, _, compiled = builds
    kinematics = f"/{build.COMPILED}/kinematics."
    broken = _rewritten(compiled, tmp.mktemp("truncated"),
                        lambda name, data: data[:len(data) // 3] if kinematics in name else data)
    values, said = _run(broken, tmp.mktemp("run") / "broken.npy")
    _fallen_back(said, "is damaged")
    assert np.array_equal(values, pure_run[0])


@needs_compiler
def test_unloadable_compiled_module_falls_back_to_pure(builds):
    """An extension module that does not import (here not one at all, its checksum made to match): the modules
    compiled before it are dropped too, and the whole core is the pure one."""
    tmp, _, compiled = builds
    garbage = b"not an ELF shared object"
    kinematics = f"kinematics{build._extension_suffix()}"

    def change(name, data):
        if name.endswith(f"/{kinematics}"):
            return garbage
        if name.endswith("/SHA256SUMS"):
            lines = [f"{hashlib.sha256(garbage).hexdigest()}  {kinematics}" if line.endswith(f"  {kinematics}")
                     else line for line in data.decode().splitlines()]
            return ("\n".join(lines) + "\n").encode()
        return data
    broken = _rewritten(compiled, tmp.mktemp("garbage"), change)
    values, said = _run(broken, tmp.mktemp("run") / "garbage.npy", stop=0.05)
    _fallen_back(said, "ImportError")
    assert values.shape[0] == round(0.05 / 1e-3) + 1 and np.all(np.isfinite(values))


def test_without_compiler_or_cython_the_build_is_pure(monkeypatch):
    """No C compiler, or no Cython: the pure build, with a note; HYDROCOSIM_PURE makes every build pure."""
    monkeypatch.setattr(build, "c_compiler", lambda: None)
    with pytest.warns(UserWarning, match="no C compiler"):
        assert build.core_build() is None
    monkeypatch.undo()
    find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "Cython" else find_spec(name, *a))
    if build.c_compiler() is not None:
        with pytest.warns(UserWarning, match="no Cython"):
            assert build.core_build() is None
    monkeypatch.undo()
    monkeypatch.setenv(build.PURE_ENV, "1")
    assert build.core_build() is None
    monkeypatch.setenv(build.PURE_ENV, "0")
    if build.c_compiler() is not None and find_spec("Cython") is not None:
        assert build.core_build() is not None


@needs_compiler
def test_build_pure_option_and_the_default_build_replace_each_other(tmp_path, capsys):
    """`hydrocosim build --pure` into a folder not there yet: no compiled modules; the default build after it
    rebuilds them compiled (a cached FMU of one kind is not taken for the other), and --pure again pure."""
    from hydrocosim.cli import main
    out = tmp_path / "not" / "there"
    for pure, compiled in ((True, False), (False, True), (True, False)):
        assert main(["build", str(SEED), "--fmu-dir", str(out), *(["--pure"] if pure else [])]) == 0
        paths = [Path(p) for p in capsys.readouterr().out.split()]
        assert len(paths) == 3
        assert all(bool(_compiled_members(p)) == compiled for p in paths), (pure, paths)


@needs_compiler
def test_compiled_joint_models_run_like_the_pure_ones(builds):
    """Across interface models the cylinders step their joint models (cylinder_kinematics at every substep) and
    the arm its actuators' impedance (impedance_torques): the compiled build gives the pure build's bits."""
    tmp, pure, compiled = builds
    runs = [_run(fmus, tmp.mktemp("run") / f"{kind}.npy", scenario=IMPEDANCE)
            for kind, fmus in (("pure", pure), ("compiled", compiled))]
    (pure_values, pure_said), (compiled_values, compiled_said) = runs
    assert (pure_said["core"], compiled_said["core"]) == ("pure", "compiled")
    assert pure_values.shape == compiled_values.shape and pure_values.shape[0] == round(STOP / 1e-3) + 1
    assert np.ptp(pure_values[:, 1:], axis=0).max() > 0.0  # the system moved
    assert np.array_equal(compiled_values, pure_values)
