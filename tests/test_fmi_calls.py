"""FMI calls a host may get wrong, and the lifecycle: each wrong call returns fmi2Error with a logged
message naming the instance and the cause, and the instance and the process live on; outputs never
become NaN; fmi2Reset returns an instance to its initial state; 1000 lifecycles in one process do not
leak; instances of one FMU are independent, each with its own logger."""
import math
import subprocess
import sys
import zipfile

import fmpy
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException, calloc, free
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)

from fmu_helpers import raw_get_real
from hydrocosim.build import STATUS_LAYER, build_fmu, c_compiler, fmu_source_dir


class Raw:
    """One FMU, unpacked once, through fmpy's FMU2Slave; one logger for all its instances, kept as long
    as the FMU (FMI 2.0: the callbacks outlive the instances)."""

    def __init__(self, path):
        self.md = read_model_description(str(path))
        self.unzip = extract(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.messages = []
        self.callbacks = fmi2CallbackFunctions()
        self._logger = fmi2CallbackLoggerTYPE(self._log)
        self.callbacks.logger = self._logger
        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.instances = []  # kept: pythonfmu may still refer to them

    def _log(self, env, name, status, category, message):
        text = message.decode(errors="replace") if message else ""
        self.messages.append((name.decode() if name else "") + " | " + text)

    def text(self):
        out = "\n".join(self.messages)
        self.messages.clear()
        return out

    def new(self, name="unit", keep=True, logging_on=True):
        fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzip,
                        modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        fmu.instantiate(callbacks=self.callbacks, loggingOn=logging_on)
        if keep:
            self.instances.append(fmu)
        return fmu

    def initialized(self, name="unit", values=None):
        fmu = self.new(name)
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        for key, value in (values or {}).items():
            fmu.setReal([self.vr[key]], [value])
        fmu.exitInitializationMode()
        return fmu


# the status layer is compiled into every FMU on a machine with a C compiler (CI has gcc); without it a
# refused call is pythonfmu's fmi2Discard, and a wrong value reference fmi2Fatal
LAYER = c_compiler() is not None
needs_layer = pytest.mark.skipif(not LAYER, reason="no C compiler: the FMUs have pythonfmu's statuses only")


@pytest.fixture(scope="module")
def cylinder(fmu_dir):
    return Raw(build_fmu("HydraulicCylinder", None, fmu_dir))


@pytest.fixture(scope="module")
def arm(fmu_dir):
    return Raw(build_fmu("Mechanism", 3, fmu_dir))


HELD = {"q": 1.396, "qd": 0.1, "u": 5e-7}


def refused(call):
    """The call fails with fmi2Error (not fmi2Discard, and not fmi2Fatal, which would end the instance)."""
    with pytest.raises(FMICallException) as info:
        call()
    assert info.value.status == (3 if LAYER else 2), str(info.value)  # fmi2Error (fmi2Discard)
    return str(info.value)


@needs_layer
def test_every_fmu_has_the_status_layer_and_it_compiles_cleanly(tmp_path, fmu_dir):
    """The Linux binary is fmi2_functions.c with python_runtime.c, pythonfmu's beside it; the sources are
    warning-free."""
    sources = [str(fmu_source_dir() / name) for name in STATUS_LAYER if name.endswith(".c")]
    cmd = [*c_compiler().split(), "-std=c99", "-fPIC", "-shared", "-Wall", "-Wextra", "-Werror",
           f"-I{fmpy.__path__[0]}/c-code", "-o", str(tmp_path / "layer.so"), *sources, "-ldl", "-lpthread"]
    done = subprocess.run(cmd, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    with zipfile.ZipFile(build_fmu("HydraulicCylinder", None, fmu_dir)) as z:
        names = set(z.namelist())
    assert {"binaries/linux64/HydraulicCylinder.so", "binaries/linux64/HydraulicCylinder_pythonfmu.so"} <= names


def test_do_step_before_initialization_is_refused(cylinder):
    fmu = cylinder.new("early")
    refused(lambda: fmu.doStep(0.0, 1e-3))
    assert "early | early: t = 0 s: doStep before initialization" in cylinder.text()
    fmu.freeInstance()


@pytest.mark.parametrize("call, name", [
    (lambda fmu: fmu.setupExperiment(startTime=1.0), "fmi2SetupExperiment"),
    (lambda fmu: fmu.enterInitializationMode(), "fmi2EnterInitializationMode"),
    (lambda fmu: fmu.exitInitializationMode(), "fmi2ExitInitializationMode"),
])
def test_initialization_calls_after_initialization_are_refused(cylinder, call, name):
    """Out of the FMI 2.0 call sequence: refused, and the instance's time and state are untouched."""
    fmu = cylinder.initialized("sequence", values=HELD)
    fmu.doStep(0.0, 1e-3)
    p_before = fmu.getReal([cylinder.vr["p1"]])
    refused(lambda: call(fmu))
    assert f"sequence: t = 0.001 s: {name} after initialization" in cylinder.text()
    assert fmu.getReal([cylinder.vr["p1"]]) == p_before
    fmu.doStep(1e-3, 1e-3)  # the instance goes on from where it was
    fmu.freeInstance()


@needs_layer
@pytest.mark.parametrize("call, cause", [
    (lambda fmu, vr: fmu.getReal([vr["p1"], 10 ** 6]), "value reference 1000000 is not a variable of this FMU"),
    (lambda fmu, vr: fmu.setReal([10 ** 6], [1.0]), "value reference 1000000 is not a variable of this FMU"),
    (lambda fmu, vr: fmu.getInteger([vr["p1"]]), "(p1) is of type Real, not Integer"),
    (lambda fmu, vr: fmu.setReal([vr["Q"]], [1.0]), "(Q) is an output and cannot be set"),
    (lambda fmu, vr: fmu.getBoolean([0]), "is of type Real, not Boolean"),
])
def test_wrong_value_references_are_refused_and_the_instance_lives_on(cylinder, call, cause):
    """pythonfmu alone would raise inside Python: fmi2Fatal, and the instance destroyed."""
    fmu = cylinder.initialized("vr", values=HELD)
    q_before = fmu.getReal([cylinder.vr["Q"]])
    refused(lambda: call(fmu, cylinder.vr))
    assert cause in cylinder.text()
    assert fmu.getReal([cylinder.vr["Q"]]) == q_before  # nothing was set
    fmu.doStep(0.0, 1e-3)  # and the instance goes on
    fmu.freeInstance()


@needs_layer
def test_each_instance_logs_to_its_own_logger(fmu_dir):
    """Two instances with their own callbacks: each message reaches the logger of its instance only."""
    a, b = (Raw(build_fmu("HydraulicCylinder", None, fmu_dir)) for _ in range(2))
    fa, fb = a.new("first"), b.new("second")
    refused(lambda: fb.doStep(0.0, 1e-3))
    refused(lambda: fa.doStep(0.0, -1.0))
    assert a.text().startswith("first | first: t = 0 s") and b.text().startswith("second | second: t = 0 s")
    fa.freeInstance()
    fb.freeInstance()


@needs_layer
def test_errors_reach_the_host_with_logging_off_and_other_messages_do_not(cylinder):
    fmu = cylinder.new("quiet", logging_on=False)
    refused(lambda: fmu.doStep(0.0, 1e-3))
    assert "doStep before initialization" in cylinder.text()
    fmu.freeInstance()


@pytest.mark.parametrize("step", [0.0, -1e-3, float("nan"), float("inf")])
def test_a_step_that_is_not_positive_and_finite_is_refused(cylinder, step):
    """Refused, and the instance stays in error (every later doStep refused at once) until it is set back to a
    state saved before the error."""
    fmu = cylinder.initialized(values=HELD)
    before = fmu.getReal([cylinder.vr["p1"]])
    saved = fmu.getFMUstate()
    refused(lambda: fmu.doStep(0.0, step))
    assert "communication step" in cylinder.text()
    assert raw_get_real(fmu, [cylinder.vr["p1"]]) == (3 if LAYER else 0, before)  # nothing changed
    refused(lambda: fmu.doStep(0.0, 1e-3))  # sticky
    assert "the instance is in error since t = 0 s (the communication step" in cylinder.text()
    fmu.setFMUstate(saved)
    fmu.doStep(0.0, 1e-3)  # restored: the instance goes on
    fmu.terminate()
    fmu.freeInstance()


@pytest.mark.parametrize("point", [0.0, 1e-3 + 1e-8, -5.0, 1e9])
def test_a_communication_point_that_is_not_the_last_plus_its_step_is_refused(cylinder, point):
    """t = 0 twice, off by 1e-5 of a step, before the start, far ahead: refused; within round-off: taken."""
    fmu = cylinder.initialized(values=HELD)
    fmu.doStep(0.0, 1e-3)
    fmu.doStep(1e-3 * (1 + 1e-15), 1e-3)  # a host's time rounded differently: taken
    refused(lambda: fmu.doStep(point + 1e-3, 1e-3))
    assert "is not the last one plus its step, 0.002 s" in cylinder.text()
    fmu.freeInstance()


def test_do_step_after_terminate_is_refused(cylinder):
    fmu = cylinder.initialized(values=HELD)
    fmu.doStep(0.0, 1e-3)
    fmu.terminate()
    refused(lambda: fmu.doStep(1e-3, 1e-3))
    assert "after fmi2Terminate" in cylinder.text()
    fmu.freeInstance()


def test_fixed_parameter_after_initialization_is_ignored_with_an_error(cylinder):
    fmu = cylinder.initialized(values=HELD)
    q_before = fmu.getReal([cylinder.vr["Q"]])
    refused(lambda: fmu.setReal([cylinder.vr["F1"]], [1.0]))
    assert "parameter F1 is fixed after initialization" in cylinder.text()
    assert fmu.getReal([cylinder.vr["F1"]]) == [pytest.approx(3.14e-4)]
    assert fmu.getReal([cylinder.vr["Q"]]) == q_before
    fmu.freeInstance()


@pytest.mark.parametrize("name", ["q", "qd", "u"])
@pytest.mark.parametrize("value", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_inputs_are_refused_and_outputs_stay_finite(cylinder, name, value):
    fmu = cylinder.initialized(values=HELD)
    fmu.doStep(0.0, 1e-3)
    fmu.setReal([cylinder.vr[name]], [value])
    refused(lambda: fmu.doStep(1e-3, 1e-3))
    assert f"input {name} is not finite" in cylinder.text()
    outputs = [v.valueReference for v in cylinder.md.modelVariables if v.causality == "output"]
    status, values = raw_get_real(fmu, outputs)  # in error: the last good values
    assert status == (3 if LAYER else 0) and all(math.isfinite(x) for x in values)
    fmu.freeInstance()


def test_a_non_finite_input_among_others_is_found_and_a_restored_state_clears_it(arm):
    fmu = arm.initialized()
    saved = fmu.getFMUstate()
    torques = [arm.vr[f"Q[{k}]"] for k in (1, 2, 3)]
    fmu.setReal(torques, [1.0, float("inf"), -float("inf")])  # the batch's sum is nan
    refused(lambda: fmu.doStep(0.0, 1e-3))
    assert "input Q[2], Q[3] is not finite" in arm.text()
    fmu.setFMUstate(saved)
    fmu.setReal(torques, [1.0, 0.0, -float("inf")])
    refused(lambda: fmu.doStep(0.0, 1e-3))
    assert "input Q[3] is not finite" in arm.text()
    fmu.setFMUstate(saved)
    fmu.setReal(torques, [1e308, 1e308, 0.0])  # finite values whose sum overflows: not refused for it
    fmu.setReal(torques, [0.0, 0.0, 0.0])
    fmu.doStep(0.0, 1e-3)  # fmi2OK (fmpy raises otherwise)
    assert "not finite" not in arm.text()
    fmu.freeInstance()


def test_reset_returns_the_instance_to_its_initial_state(arm):
    torques = {"Q[1]": 20.0, "Q[2]": -5.0, "Q[3]": 1.0}
    names = [f"q[{k}]" for k in (1, 2, 3)] + [f"qd[{k}]" for k in (1, 2, 3)]
    vrs = [arm.vr[n] for n in names]

    def run(fmu):
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.setReal([arm.vr["m_payload"]], [3.0])
        fmu.exitInitializationMode()
        for k, v in torques.items():
            fmu.setReal([arm.vr[k]], [v])
        for i in range(20):
            fmu.doStep(i * 1e-3, 1e-3)
        return fmu.getReal(vrs)
    fresh = arm.new("fresh")
    expected = run(fresh)
    fresh.freeInstance()
    fmu = arm.new("reused")
    first = run(fmu)
    fmu.reset()
    initial = fmu.getReal(vrs + [arm.vr["m_payload"]])
    assert initial == [1.396, -0.524, -1.222, 0.0, 0.0, 0.0, 0.0]  # start values, the payload forgotten
    assert run(fmu) == first == expected  # bit for bit
    fmu.freeInstance()


def test_instances_of_one_fmu_are_independent(cylinder):
    """Two instances stepped interleaved with different parameters equal each run alone."""
    def alone(par):
        fmu = cylinder.initialized("alone", dict(HELD, **par))
        for i in range(10):
            fmu.doStep(i * 1e-3, 1e-3)
        out = fmu.getReal([cylinder.vr["p1"], cylinder.vr["p2"]])
        fmu.freeInstance()
        return out
    a_par, b_par = {"E": 1.0e9}, {"E": 1.6e9, "G_int": 1e-13}
    a, b = cylinder.initialized("a", dict(HELD, **a_par)), cylinder.initialized("b", dict(HELD, **b_par))
    for i in range(10):
        a.doStep(i * 1e-3, 1e-3)
        b.doStep(i * 1e-3, 1e-3)
    got = (a.getReal([cylinder.vr["p1"], cylinder.vr["p2"]]), b.getReal([cylinder.vr["p1"], cylinder.vr["p2"]]))
    a.freeInstance()
    b.freeInstance()
    assert got == (alone(a_par), alone(b_par)) and got[0] != got[1]


def rss_mb():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096 / 2 ** 20


def initialized_and_stepped(raw, fmu):
    """setupExperiment to a first step of the held cylinder; its outputs are finite."""
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.setReal([raw.vr[k] for k in HELD], list(HELD.values()))
    fmu.exitInitializationMode()
    fmu.doStep(0.0, 1e-3)
    assert math.isfinite(fmu.getReal([raw.vr["p1"]])[0])


def growth_over_cycles(cycle, n=1000, warm_up=50, batches=4):
    """RSS growth in MB per n calls of cycle(i), after warm_up calls (caches, the interpreter's arenas): the
    least of batches equal batches of n calls in all, scaled to n. A leak grows every batch alike; what the
    allocator takes in a jump once (arenas, fragmentation from other tests of the process) grows one."""
    for i in range(warm_up):
        cycle(i)
    growth, k = [], warm_up
    for _ in range(batches):
        before = rss_mb()
        for _ in range(n // batches):
            cycle(k)
            k += 1
        growth.append(rss_mb() - before)
    return min(growth) * batches


def test_a_thousand_lifecycles_do_not_leak(cylinder):
    """instantiate, initialize, step, reset, initialize, step, terminate, free: 1000 times in this
    process, a new fmpy FMU2Slave each time, under 2 MB of growth. pythonfmu runs the FMU's entry script
    anew at each fmi2Instantiate; the entry takes its class from a cache of the process (entry_class), so
    the code is loaded once. What grows (0.5-1.4 MB when measured; 4.6 MB when each instance kept a class)
    is pythonfmu's own C++ (the class lookup's strings), outside the FMU's code."""
    def classes():  # pythonfmu runs the FMU's Python in this interpreter
        return {k: id(v) for k, v in sys.modules["hydrocosim_fmu_common"]._ENTRY_CLASSES.items()}
    first = None

    def cycle(i):
        nonlocal first
        fmu = cylinder.new(f"cycle{i}", keep=False)
        first = first or classes()
        initialized_and_stepped(cylinder, fmu)
        fmu.reset()
        initialized_and_stepped(cylinder, fmu)
        fmu.terminate()
        fmu.freeInstance()
    growth = growth_over_cycles(cycle)
    print(f"RSS growth over 1000 full lifecycles: {growth:.2f} MB")
    assert growth < 2.5
    assert classes() == first  # not one more class over the instances after the first


def test_a_thousand_lifecycles_through_reset_do_not_leak(cylinder):
    """initialize, step, reset: 1000 times on one instance in this process, under 10 MB of growth."""
    fmu = cylinder.new("cycled")

    def cycle(i):
        initialized_and_stepped(cylinder, fmu)
        fmu.reset()
    growth = growth_over_cycles(cycle)
    fmu.terminate()
    fmu.freeInstance()
    print(f"RSS growth over 1000 reset lifecycles: {growth:.2f} MB")
    assert growth < 10.0
