"""The FMUs' C layer calls the model's get_real, set_real and do_step itself (fmu_src/slave_calls.c), not through
pythonfmu's binary: the same statuses, values and messages, call for call, as through pythonfmu's
(HYDROCOSIM_DIRECT_CALLS=0), across a run, refused calls, a reset and a restored state."""
import ctypes
import math
import struct
import sys

import pytest

from hydrocosim.build import build_fmu, c_compiler
from hydrocosim.fmi2 import FmuArchive, FmuInstance

pytestmark = pytest.mark.skipif(c_compiler() is None, reason="no C compiler: the FMUs are pythonfmu's alone")


def raw(fmu, name, *args):
    return fmu._fmu._functions[name](fmu._fmu.component, *args)


def get(fmu, vrs):
    values = (ctypes.c_double * len(vrs))()
    status = raw(fmu, "fmi2GetReal", (ctypes.c_uint * len(vrs))(*vrs), len(vrs), values)
    return status, [struct.pack("d", v) for v in values]  # bytes: -0.0 is not 0.0


def setr(fmu, vrs, values):
    return raw(fmu, "fmi2SetReal", (ctypes.c_uint * len(vrs))(*vrs), len(vrs), (ctypes.c_double * len(vrs))(*values))


def script(fmu, archive):
    """Every call's (status, values) and the messages logged with it: a run with changing inputs, calls the model
    refuses, a reset and a restored FMU state."""
    md = archive.model_description
    vr = {v.name: v.valueReference for v in md.modelVariables}
    outs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
    ins = [vr[n] for n in ("q", "qd", "Minv", "qdd_free", "u")]
    seen = []

    def note(what, status, values=None):
        seen.append((what, status, values, list(fmu.messages)))
        fmu.messages.clear()

    def run(t0, steps, inputs=lambda t: [1.396 + 0.1 * math.sin(t), 0.1 * math.cos(t), 0.02, 0.3 * math.sin(3 * t),
                                         1e-5 * math.cos(7 * t)]):
        t = t0
        for _ in range(steps):
            note("set", setr(fmu, ins, inputs(t)))
            note("step", raw(fmu, "fmi2DoStep", t, 1e-3, 1))
            note("get", *get(fmu, outs))
            note("get one", *get(fmu, outs[3:4]))
            t += 1e-3
        return t

    def start():
        note("setup", raw(fmu, "fmi2SetupExperiment", 0, 0.0, 0.0, 0, 0.0))
        note("enter", raw(fmu, "fmi2EnterInitializationMode"))
        note("set parameter", setr(fmu, [vr["U_max"]], [2e-5]) if "U_max" in vr else 0)
        note("exit", raw(fmu, "fmi2ExitInitializationMode"))

    start()
    t = run(0.0, 40)
    state = ctypes.c_void_p()
    note("save", raw(fmu, "fmi2GetFMUstate", ctypes.byref(state)))
    t_saved = t
    note("unknown", *get(fmu, [outs[0], 987654]))
    note("set an output", setr(fmu, outs[:1], [1.0]))
    note("step off the grid", raw(fmu, "fmi2DoStep", t + 0.5, 1e-3, 1))
    note("set NaN", setr(fmu, ins[:1], [float("nan")]))
    note("step with NaN", raw(fmu, "fmi2DoStep", t, 1e-3, 1))
    note("get in error", *get(fmu, outs))
    note("restore", raw(fmu, "fmi2SetFMUstate", state))
    run(t_saved, 10)
    note("free state", raw(fmu, "fmi2FreeFMUstate", ctypes.byref(state)))
    note("reset", raw(fmu, "fmi2Reset"))
    start()
    run(0.0, 10)
    return seen


def test_the_direct_calls_give_pythonfmus_statuses_values_and_messages(fmu_dir, monkeypatch):
    path = build_fmu("HydraulicCylinder", None, fmu_dir)
    archive = FmuArchive(path)
    runs, kinds, current = {}, {True: set(), False: set()}, [None]

    def spy(cls):  # the type of the value-reference lists the model's checks see: pythonfmu's lists, or tuples
        if "_check" not in cls.__dict__:
            original = cls._check
            monkeypatch.setattr(cls, "_check", lambda self, vrs, *a: kinds[current[0]].add(type(vrs)) or
                                original(self, vrs, *a))
    try:
        for direct in (True, False):
            monkeypatch.setenv("HYDROCOSIM_DIRECT_CALLS", "1" if direct else "0")
            current[0] = direct
            fmu = FmuInstance(archive, "unit", logging_on=True)
            try:
                spy(type(sys.modules["hydrocosim_fmu_handoff"].local.instantiated()))
                runs[direct] = script(fmu, archive)
            finally:
                fmu.free()
    finally:
        archive.close()
    assert kinds == {True: {tuple}, False: {list}}  # each run took the path it was meant to
    direct, through = runs[True], runs[False]
    assert len(direct) == len(through) > 200
    for a, b in zip(direct, through):
        assert a == b, (a, b)
    statuses = {what: status for what, status, _, _ in direct}
    assert statuses["unknown"] == statuses["set an output"] == statuses["step off the grid"] == 3  # fmi2Error
    assert statuses["step with NaN"] == 3 and statuses["restore"] == 0 and statuses["reset"] == 0
    assert any(messages for what, _, _, messages in direct if what == "unknown")  # the refusal says why


def test_a_model_method_that_raises_is_fmi2fatal_with_a_message_and_the_host_lives_on(fmu_dir, monkeypatch):
    """pythonfmu's answer to a Python exception out of a model method, on the direct path too (the template lets
    none out; here get_real is replaced by one that raises before the instance is made)."""
    path = build_fmu("HydraulicCylinder", None, fmu_dir)
    archive = FmuArchive(path)
    try:
        first = FmuInstance(archive, "first")
        cls = type(sys.modules["hydrocosim_fmu_handoff"].local.instantiated())
        first.free()

        def broken(self, vrs):
            raise RuntimeError("broken on purpose")
        monkeypatch.setattr(cls, "get_real", broken)
        fmu = FmuInstance(archive, "unit")
        try:
            status, _ = get(fmu, [archive.vrs["s"]])
            assert status == 4  # fmi2Fatal
            assert any(s == "FATAL" and "fmi2GetReal" in m and "RuntimeError: broken on purpose" in m
                       for s, m in fmu.messages), fmu.messages
        finally:
            monkeypatch.undo()
            fmu._alive = False  # after fmi2Fatal only fmi2FreeInstance is allowed
            fmu._fmu.freeInstance()
    finally:
        archive.close()
