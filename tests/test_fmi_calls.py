"""FMI calls a host may get wrong, and the lifecycle: each wrong call is refused with a logged message
and the process lives on; outputs never become NaN; fmi2Reset returns an instance to its initial state;
1000 lifecycles in one process do not leak; instances of one FMU are independent."""
import math

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException, calloc, free
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions,
                       fmi2CallbackLoggerTYPE)

from hydrocosim.build import build_fmu


class Raw:
    """One FMU, unpacked once, through fmpy's FMU2Slave; one logger for all its instances.

    pythonfmu sends every instance's messages to a logger registered earlier in the process, so all
    instances share one callback object that lives as long as the FMU (a freed one would dangle)."""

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
        self.messages.append(message.decode(errors="replace") if message else "")

    def text(self):
        out = "\n".join(self.messages)
        self.messages.clear()
        return out

    def new(self, name="unit"):
        fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzip,
                        modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        fmu.instantiate(callbacks=self.callbacks, loggingOn=True)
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


@pytest.fixture(scope="module")
def cylinder(fmu_dir):
    return Raw(build_fmu("HydraulicCylinder", None, fmu_dir))


@pytest.fixture(scope="module")
def arm(fmu_dir):
    return Raw(build_fmu("Mechanism", 3, fmu_dir))


HELD = {"q": 1.396, "qd": 0.1, "u": 5e-7}


def refused(call):
    with pytest.raises(FMICallException) as info:
        call()
    return str(info.value)


def test_do_step_before_initialization_is_refused(cylinder):
    """Refused silently: before initialization pythonfmu would route a message to another instance's logger."""
    fmu = cylinder.new()
    assert "discard" in refused(lambda: fmu.doStep(0.0, 1e-3))
    fmu.freeInstance()


@pytest.mark.parametrize("step", [0.0, -1e-3, float("nan"), float("inf")])
def test_a_step_that_is_not_positive_and_finite_is_refused(cylinder, step):
    fmu = cylinder.initialized(values=HELD)
    before = fmu.getReal([cylinder.vr["p1"]])
    assert "discard" in refused(lambda: fmu.doStep(0.0, step))
    assert "communication step" in cylinder.text()
    assert fmu.getReal([cylinder.vr["p1"]]) == before  # nothing changed
    fmu.doStep(0.0, 1e-3)  # and the instance goes on
    fmu.terminate()
    fmu.freeInstance()


def test_do_step_after_terminate_is_refused(cylinder):
    fmu = cylinder.initialized(values=HELD)
    fmu.doStep(0.0, 1e-3)
    fmu.terminate()
    assert "discard" in refused(lambda: fmu.doStep(1e-3, 1e-3))
    assert "after fmi2Terminate" in cylinder.text()
    fmu.freeInstance()


def test_fixed_parameter_after_initialization_is_ignored_with_an_error(cylinder):
    fmu = cylinder.initialized(values=HELD)
    q_before = fmu.getReal([cylinder.vr["Q"]])
    fmu.setReal([cylinder.vr["F1"]], [1.0])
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
    assert "discard" in refused(lambda: fmu.doStep(1e-3, 1e-3))
    assert f"input {name} is not finite" in cylinder.text()
    outputs = [v.valueReference for v in cylinder.md.modelVariables if v.causality == "output"]
    assert all(math.isfinite(x) for x in fmu.getReal(outputs))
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


def test_a_thousand_lifecycles_through_reset_do_not_leak(cylinder):
    """initialize, step, reset: 1000 times on one instance in this process, under 10 MB of growth.

    (A fresh fmi2Instantiate / fmi2FreeInstance pair costs about 44 kB that pythonfmu 0.7's C layer never
    frees, with no Python object of ours left alive: measured with tracemalloc, reported in the README.)"""
    fmu = cylinder.new("cycled")

    def cycle(i):
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.setReal([cylinder.vr[k] for k in HELD], list(HELD.values()))
        fmu.exitInitializationMode()
        fmu.doStep(0.0, 1e-3)
        fmu.doStep(1e-3, 1e-3)
        assert math.isfinite(fmu.getReal([cylinder.vr["p1"]])[0])
        fmu.reset()
    for i in range(100):  # warm up: caches, the interpreter's arenas
        cycle(i)
    before = rss_mb()
    for i in range(1000):
        cycle(i)
    growth = rss_mb() - before
    fmu.terminate()
    fmu.freeInstance()
    print(f"RSS growth over 1000 reset lifecycles: {growth:.2f} MB")
    assert growth < 10.0
