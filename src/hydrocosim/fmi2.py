"""FMI 2.0 co-simulation instances through fmpy's FMU2Slave, with a logger that keeps each
instance's messages, a clock on the time spent inside FMU calls, and failures that name the call."""
import ctypes
import itertools
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException, calloc, free
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2Real,
    fmi2ValueReference,
)

STATUS = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]
# fmpy's logger proxy keeps one logger for the whole process, the one registered last, and FMUs may log after
# the instance that registered it is gone: so there is one logger for the process, which never dies, and each
# message goes to the log of the instance whose componentEnvironment it carries
_LOGS = {}
_KEYS = itertools.count(1)


def _dispatch(environment, instance_name, status, category, message):
    log = _LOGS.get(environment)
    if log is None:  # an instance already freed, or not one of this module's
        return
    text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
    text = text.replace("%%", "%")  # a printf format without arguments (FMI 2.0)
    log.append((STATUS[status] if 0 <= status < len(STATUS) else str(status), text))


_LOGGER = fmi2CallbackLoggerTYPE(_dispatch)


class FmuArchive:
    """An .fmu file unpacked once, from which any number of slaves are instantiated."""

    def __init__(self, path):
        self.path = Path(path)
        self._describe(str(self.path))
        self._tmp = tempfile.mkdtemp(prefix="hydrocosim_fmu_")
        try:
            self.unzip_dir = extract(str(self.path), unzipdir=self._tmp)
        except BaseException as error:  # a bad archive, a full disk, Ctrl-C or SIGTERM: leave no folder behind
            self.close()
            if isinstance(error, OSError) and not error.filename:  # a write that failed names no file
                error.filename = f"{self.path} (unpacked into {self._tmp})"
            raise

    def _describe(self, source):
        """The modelDescription of source (the .fmu file or its unpacked folder) and its value references."""
        self.model_description = read_model_description(source)
        self.vrs = {v.name: v.valueReference for v in self.model_description.modelVariables}

    @classmethod
    def unpacked(cls, path, unzip_dir):
        """The archive another process unpacked into unzip_dir, which that process keeps (close leaves it)."""
        self = cls.__new__(cls)
        self.path, self.unzip_dir, self._tmp = Path(path), unzip_dir, None
        self._describe(unzip_dir)
        return self

    def close(self):
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)


class FmuCallError(FMICallException):
    """An FMI call an instance refused: names the instance, the call, its status and what the FMU logged
    during that call (fmpy's FMICallException, with .function and .status)."""

    def __init__(self, instance, function, status, messages):
        super().__init__(function, status)
        self.instance, self.messages = instance, messages
        because = messages[-1] if messages else "(the FMU logged no message)"
        self.args = (f"{self.args[0].rstrip('.').replace(function, f'{function} of {instance}', 1)}: {because}",)


class FmuInstance:
    """One instance of an FMU with batched real get/set and its own message log."""

    def __init__(self, archive, name, logging_on=True, log=None):
        md = archive.model_description
        self.name = name
        self.archive = archive
        self.messages = [] if log is None else log  # (status, text), possibly shared by the instances of a run
        self.fmu_time = 0.0
        self.inputs_changed = 0  # counts what may change inputs behind a RealGroup's back (RealGroup.set)
        self.calls = 0  # every FMI call made on the instance: values read are the FMU's own while it stays
        self._fmu = FMU2Slave(guid=md.guid, unzipDirectory=archive.unzip_dir,
                              modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self._key = next(_KEYS)
        _LOGS[self._key] = self.messages
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = _LOGGER
        self._callbacks.componentEnvironment = self._key
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        try:
            from fmpy.logging import addLoggerProxy
            addLoggerProxy(ctypes.byref(self._callbacks))
        except ImportError:  # older fmpy: messages arrive unformatted
            pass
        saved_path, logged = list(sys.path), len(self.messages)
        try:
            self._fmu.instantiate(callbacks=self._callbacks, loggingOn=logging_on)
        except Exception:  # fmi2Instantiate returned NULL: the FMU said why, if it could
            error = FmuCallError(name, "fmi2Instantiate", 4, [m for s, m in self.messages[logged:] if s != "OK"])
            error.args = (error.args[0].replace("failed with status 4 (fatal)", "returned NULL"),)
            _LOGS.pop(self._key, None)
            raise error from None
        finally:
            # pythonfmu puts the FMU's resources first on sys.path for good; that would shadow
            # the process's own packages (pythonfmu itself) from then on
            sys.path[:] = saved_path
        self._alive = True

    def vr(self, names):
        return [self.archive.vrs[n] for n in names]

    def _timed(self, func, *args):
        self.calls += 1
        t0 = time.perf_counter()
        logged = len(self.messages)
        try:
            return func(*args)
        except FMICallException as error:  # say which call and why, from the messages of this call
            raise FmuCallError(self.name, error.function, error.status,
                               [m for s, m in self.messages[logged:] if s != "OK"]) from None
        finally:
            self.fmu_time += time.perf_counter() - t0

    def real_group(self, vrs):
        """A RealGroup of these value references: got and set in one FMI call each, buffers made once."""
        return RealGroup(self, vrs)

    def set_real(self, vrs, values):
        self.inputs_changed += 1
        self._timed(self._fmu.setReal, vrs, values)

    def get_real(self, vrs):
        return self._timed(self._fmu.getReal, vrs)

    def set_integer(self, vrs, values):
        self.inputs_changed += 1
        self._timed(self._fmu.setInteger, vrs, values)

    def enter_initialization(self, start_time, stop_time):
        self._timed(lambda: self._fmu.setupExperiment(startTime=start_time, stopTime=stop_time))
        self._timed(self._fmu.enterInitializationMode)

    def exit_initialization(self):
        self._timed(self._fmu.exitInitializationMode)

    def call(self, name, *args):
        """The FMI function `name` straight through ctypes on this instance's component (fmpy's wrappers add
        Python calls and conversions); its status, messages and the clock as every other call."""
        self.calls += 1
        t0, logged = time.perf_counter(), len(self.messages)
        status = self._fmu._functions[name](self._fmu.component, *args)
        self.fmu_time += time.perf_counter() - t0
        if status > 1:  # above fmi2Warning, as fmpy's own calls raise
            raise FmuCallError(self.name, name, status, [m for s, m in self.messages[logged:] if s != "OK"])

    def do_step(self, t, h):
        """fmi2DoStep(t, h, noSetFMUStatePriorToCurrentPoint = fmi2True)."""
        self.call("fmi2DoStep", t, h, 1)

    def get_state(self):
        return self._timed(self._fmu.getFMUstate)

    def set_state(self, state):
        self.inputs_changed += 1  # the state holds the inputs of its time
        self._timed(self._fmu.setFMUstate, state)

    def free_state(self, state):
        self._timed(self._fmu.freeFMUstate, state)

    def serialize_state(self, state):
        return bytes(self._timed(self._fmu.serializeFMUstate, state))

    def deserialize_state(self, data):
        return self._timed(self._fmu.deSerializeFMUstate, data)

    def last_error(self):
        """The most recent message with status above OK, or the most recent message."""
        bad = [m for s, m in self.messages if s != "OK"]
        return bad[-1] if bad else (self.messages[-1][1] if self.messages else "no message logged")

    def free(self):
        if self._alive:
            self._alive = False
            try:
                self._fmu.terminate()
            except Exception:  # an FMU in an error state may refuse to terminate; free it anyway
                pass
            self._fmu.freeInstance()
            _LOGS.pop(self._key, None)


class RealGroup:
    """A fixed list of an instance's Real value references, read and written in one fmi2GetReal or fmi2SetReal
    each with no conversion per call: the value-reference array and the value buffer are made once, and
    `values` is a numpy view of the buffer. Statuses, messages and the clock as FmuInstance's own calls.
    A set of the very values this group set last, with nothing else set or restored since, is not repeated:
    a held input set again before the step (the hold rule of order 0) costs no call."""

    def __init__(self, instance, vrs):
        self.instance, self.n = instance, len(vrs)
        self._vrs = (fmi2ValueReference * self.n)(*vrs)
        self._buffer = (fmi2Real * self.n)()
        self.values = np.frombuffer(self._buffer, dtype=np.float64)
        self._last = None  # the bytes of the values this group set last: -0.0 is not 0.0, NaN is itself
        self._set_at = None  # instance.inputs_changed when this group last set them

    def _call(self, name):
        self.instance.call(name, self._vrs, self.n, self._buffer)

    def get(self):
        """The values now (the view of the buffer, valid until the next get)."""
        self._call("fmi2GetReal")
        return self.values

    def set(self, values):
        """Set the values (any sequence of n numbers)."""
        fmu, new = self.instance, np.asarray(values, dtype=np.float64)
        data = new.tobytes()
        if self._set_at == fmu.inputs_changed and data == self._last:
            return
        self._set_at = None
        self.values[:] = new
        self._call("fmi2SetReal")
        fmu.inputs_changed += 1
        self._set_at, self._last = fmu.inputs_changed, data
