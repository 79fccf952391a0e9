"""Random FMI call sequences (hypothesis' stateful testing) on the built FMUs through fmpy, every status ignored as
careless hosts do: calls out of sequence, unknown value references, non-finite, huge and tiny values, steps of any
size at any time point, FMU states saved, restored, serialized and corrupted, resets. Whatever the sequence, the
process lives, no call returns fmi2Fatal (or fmi2Discard), no output read is NaN, and an instance whose step failed
refuses every step until it is reset or set back to a state saved before the failure."""
import ctypes

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import calloc, free
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import Bundle, RuleBasedStateMachine, initialize, invariant, rule

from hydrocosim.build import build_fmu, c_compiler

pytestmark = pytest.mark.skipif(c_compiler() is None, reason="no C compiler: the FMUs have pythonfmu's statuses only")
OK, WARNING, DISCARD, ERROR, FATAL = range(5)
VALUES = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([0.0, 1e-300, 1e300, -1.0]),
                   st.floats(-10.0, 10.0))
STEPS = st.one_of(st.sampled_from([1e-3, 1e-4, 0.0, -1e-3, float("nan"), float("inf"), 1e9]),
                  st.floats(1e-9, 1.0))


class Unit:
    """One FMU unpacked, its raw FMI functions (statuses returned, never raised) and a logger that keeps nothing."""

    def __init__(self, path):
        self.md = read_model_description(str(path))
        self.unzip = extract(str(path))
        self.real = [v for v in self.md.modelVariables if v.type == "Real"]
        self.outputs = [v.valueReference for v in self.real if v.causality == "output"]
        self.n_vars = len(self.md.modelVariables)
        self.callbacks = fmi2CallbackFunctions()
        self._logger = fmi2CallbackLoggerTYPE(lambda *args: None)
        self.callbacks.logger = self._logger
        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.kept = []  # pythonfmu may refer to an instance's callbacks until the process ends

    def new(self):
        fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzip,
                        modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName="random")
        fmu.instantiate(callbacks=self.callbacks, loggingOn=False)
        self.kept.append(fmu)
        return fmu


UNITS = {}


def unit_of(model, size, fmu_dir):
    if model not in UNITS:
        UNITS[model] = Unit(build_fmu(model, size, fmu_dir))
    return UNITS[model]


class Calls(RuleBasedStateMachine):
    """One instance under random calls; `failed`: a step failed and no reset or earlier state has cleared it."""
    unit = None
    states = Bundle("states")

    @initialize()
    def start(self):
        self.fmu = self.unit.new()
        self.dll, self.c = self.fmu.dll, self.fmu.component
        self.failed, self.expected = False, 0.0  # expected: the time point a correct host passes next
        self.statuses = []

    def call(self, name, *args):
        status = getattr(self.dll, name)(self.c, *args)
        self.statuses.append((name, status))
        assert status in (OK, WARNING, ERROR), (name, status)
        return status

    @rule(start=st.floats(-1.0, 1.0))
    def setup(self, start):
        if self.call("fmi2SetupExperiment", 0, ctypes.c_double(0.0), ctypes.c_double(start), 0,
                     ctypes.c_double(0.0)) == OK:
            self.expected = start

    @rule()
    def enter(self):
        self.call("fmi2EnterInitializationMode")

    @rule()
    def exit(self):
        self.call("fmi2ExitInitializationMode")

    @rule(index=st.integers(0, 400), value=VALUES)
    def set_real(self, index, value):
        vr = self.unit.real[index % len(self.unit.real)].valueReference if index < 380 else 10 ** 6 + index
        self.call("fmi2SetReal", (ctypes.c_uint * 1)(vr), ctypes.c_size_t(1), (ctypes.c_double * 1)(value))

    @rule(count=st.integers(1, 12), offset=st.integers(0, 400))
    def get_outputs(self, count, offset):
        vrs = [self.unit.outputs[(offset + i) % len(self.unit.outputs)] for i in range(count)]
        values = (ctypes.c_double * count)()
        self.call("fmi2GetReal", (ctypes.c_uint * count)(*vrs), ctypes.c_size_t(count), values)
        assert all(v == v for v in values), list(values)  # never NaN

    @rule(vr=st.integers(0, 2 * 10 ** 6))
    def get_any(self, vr):
        value = (ctypes.c_double * 1)()
        self.call("fmi2GetReal", (ctypes.c_uint * 1)(vr), ctypes.c_size_t(1), value)

    @rule(h=STEPS, on_time=st.booleans(), t=st.floats(-10.0, 10.0))
    def step(self, h, on_time, t):
        point = self.expected if on_time else t
        status = self.call("fmi2DoStep", ctypes.c_double(point), ctypes.c_double(h), 1)
        if self.failed:
            assert status == ERROR  # in error: refused at once, whatever the call
        self.failed |= status == ERROR
        if status == OK:
            self.expected = point + h

    @rule(target=states)
    def save(self):
        state = ctypes.c_void_p()
        self.call("fmi2GetFMUstate", ctypes.byref(state))
        return (state, self.failed, self.expected)

    @rule(saved=states)
    def restore(self, saved):
        state, failed, expected = saved
        if self.call("fmi2SetFMUstate", state) == OK:
            self.failed, self.expected = failed, expected

    @rule(saved=states, flip=st.integers(0, 10 ** 6), cut=st.booleans())
    def serialize_corrupt_and_restore(self, saved, flip, cut):
        state = saved[0]
        size = ctypes.c_size_t()
        if self.call("fmi2SerializedFMUstateSize", state, ctypes.byref(size)) != OK or size.value == 0:
            return
        data = (ctypes.c_char * size.value)()
        self.call("fmi2SerializeFMUstate", state, data, size)
        raw = bytearray(data.raw)
        raw[flip % len(raw)] ^= 0x5A
        raw = raw[:len(raw) // 2] if cut else raw
        back = ctypes.c_void_p()
        buffer = (ctypes.c_char * len(raw)).from_buffer(raw)
        if self.call("fmi2DeSerializeFMUstate", buffer, ctypes.c_size_t(len(raw)), ctypes.byref(back)) == OK:
            if self.call("fmi2SetFMUstate", back) == ERROR:
                self.failed = True  # refused as no state of this FMU: the instance is in error

    @rule()
    def reset(self):
        if self.call("fmi2Reset") == OK:
            self.failed, self.expected = False, 0.0

    @rule()
    def terminate(self):
        self.call("fmi2Terminate")

    @invariant()
    def alive(self):
        assert not any(status == FATAL for _, status in self.statuses)

    def teardown(self):
        self.dll.fmi2FreeInstance(self.c)


@pytest.mark.parametrize("model, size", [("HydraulicCylinder", None), ("Mechanism", 3)])
def test_random_call_sequences_never_crash_or_give_nan(fmu_dir, model, size):
    machine = type(f"{model}Calls", (Calls,), {"unit": unit_of(model, size, fmu_dir)})
    machine.TestCase.settings = settings(max_examples=60, stateful_step_count=50, deadline=None,
                                         suppress_health_check=list(HealthCheck))
    machine.TestCase().runTest()
