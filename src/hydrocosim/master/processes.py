"""Units in worker processes: the instances of one run spread over several processes, stepped at the same time.

pythonfmu FMUs in one process share one Python interpreter and its lock, so a host's threads (libcosim's worker
pool) cannot step them at once; processes can. A RemoteInstance has FmuInstance's interface and forwards every
call, in order, to the FmuInstance it owns in a worker process. A step and a set do not wait for the worker: they
queue, and go to the worker in one batch, so that the units of different processes step at the same time; a read
and everything else waits for the worker's answer, and a refusal queued earlier is raised there (at the latest
when the master settles the step). The batches pass through shared memory, each side spinning briefly before it
sleeps on a pipe, because waking a sleeping process costs more than a cylinder's step.
"""
from __future__ import annotations

import os
import pickle
import platform
import select
import signal
import subprocess
import sys
import time
from multiprocessing import shared_memory

import numpy as np

from ..fmi2 import FmuCallError

# the shared header's 8-byte words, then the batch's area and the answer's
POSTED, ANSWERED, WORKER_ASLEEP, MASTER_ASLEEP, BATCH_BYTES, ANSWER_BYTES = range(6)
HEADER_SIZE = 6 * 8
AREA = 1 << 22  # bytes for a batch and for its answer, each
ENTRY = "from hydrocosim.master.processes import main; main()"  # not -m: the package imports this module first
# spinning needs stores seen in order by the other process (x86's order); elsewhere both sides sleep at once
SPIN = 0.002 if platform.machine().lower() in ("x86_64", "amd64", "i686", "i386") else 0.0


def placement(scenario, processes: int) -> dict[str, int]:
    """{unit: process} (0: the master's own): the longest-first greedy split, a unit's cost taken as the number of
    connections it takes part in; the master's process gets the lightest share, since it also runs the master."""
    units = list(scenario.instances)
    cost = {name: 1 + sum(name in (c.src[0], c.dst[0]) for c in scenario.connections) for name in units}
    loads, bins = [0] * processes, [[] for _ in range(processes)]
    for name in sorted(units, key=lambda n: (-cost[n], units.index(n))):
        k = loads.index(min(loads))
        loads[k] += cost[name]
        bins[k].append(name)
    order = sorted(range(processes), key=lambda k: (loads[k], k))  # the lightest first: the master's own
    return {name: rank for rank, k in enumerate(order) for name in bins[k]}


class _Channel:
    """One side's view of the shared header and areas. The header's words are read and written as single 8-byte
    items of a memoryview (struct.pack_into zero-fills before it writes: the other side could read a 0)."""

    def __init__(self, shm):
        self.buf = shm.buf
        self.words = shm.buf[:HEADER_SIZE].cast("q")

    def get(self, index):
        return self.words[index]

    def set(self, index, value):
        self.words[index] = value

    def write(self, size_slot, data):
        """data into the area whose size the header keeps at size_slot (BATCH_BYTES or ANSWER_BYTES)."""
        if len(data) > AREA:
            raise OverflowError(f"{len(data)} bytes exceed the {AREA} of the worker's shared area")
        start = HEADER_SIZE + (size_slot - BATCH_BYTES) * AREA
        self.buf[start:start + len(data)] = data
        self.set(size_slot, len(data))

    def read(self, size_slot):
        start = HEADER_SIZE + (size_slot - BATCH_BYTES) * AREA
        return pickle.loads(self.buf[start:start + self.get(size_slot)])

    def release(self):
        self.words.release()
        self.buf = None


def _wait(channel, slot, value, wake_fd, asleep, changed=False):
    """Until header[slot] == value (changed: != value): spin for SPIN seconds, then sleep on wake_fd, 1 ms at a time,
    with header[asleep] set meanwhile (the other side then writes to the pipe). EOFError if the pipe closes."""
    def reached():
        return (channel.get(slot) != value) if changed else (channel.get(slot) == value)
    end = time.perf_counter() + SPIN
    while time.perf_counter() < end:
        if reached():
            return
    channel.set(asleep, 1)
    try:
        while not reached():
            ready, _, _ = select.select([wake_fd], [], [], 0.001)
            if ready and not os.read(wake_fd, 4096):
                raise EOFError("the other process closed its pipe")
    finally:
        channel.set(asleep, 0)


class WorkerProcess:
    """A worker process and its channel: batches of calls posted, answered in order."""

    def __init__(self, index: int, log: list):
        self.index, self.log = index, log
        try:
            self.shm = shared_memory.SharedMemory(create=True, size=HEADER_SIZE + 2 * AREA)
        except OSError as error:  # /dev/shm full, or none
            error.filename = error.filename or f"the shared memory of worker process {index}"
            raise
        self.channel = _Channel(self.shm)
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
        self.done_fd, done_w = os.pipe()  # the worker's "answered" to a master asleep; stdin the other way
        try:
            self.proc = subprocess.Popen([sys.executable, "-c", ENTRY, self.shm.name, str(done_w)], env=env,
                                         stdin=subprocess.PIPE, pass_fds=(done_w,), start_new_session=True)
        except BaseException:
            os.close(self.done_fd)
            self.shm.close()
            self.shm.unlink()
            raise
        finally:
            os.close(done_w)
        self.queue, self.sent, self.posted, self.answered, self.results = [], [], 0, 0, []
        self.waited = 0.0  # wall time the master waited for answers
        self.instances = {}  # name: RemoteInstance, whose clocks each answer updates
        self._ids = 0

    def new_id(self):
        self._ids += 1
        return self._ids

    def alive(self):
        code = self.proc.poll()
        if code is not None:
            self.posted = self.answered  # nothing to wait for any more
            how = f"signal {-code} ({signal.Signals(-code).name})" if code < 0 else f"exit code {code}"
            raise FmuCallError(", ".join(self.instances) or f"worker process {self.index}", "the worker process", 4,
                               [f"it ended with {how}"])

    def flush(self):
        """Post the queued calls, if any and the worker is free."""
        if self.queue and self.posted == self.answered:
            self.sent = self.queue
            data = pickle.dumps([op[:2] if op[0] == "get" else op for op in self.queue],
                                protocol=pickle.HIGHEST_PROTOCOL)
            self.queue = []
            self.channel.write(BATCH_BYTES, data)
            self.posted += 1
            self.channel.set(POSTED, self.posted)
            if self.channel.get(WORKER_ASLEEP):  # asleep: wake it
                try:
                    self.proc.stdin.write(b"w")
                    self.proc.stdin.flush()
                except OSError:  # its pipe is closed: it ended
                    self.proc.wait(timeout=5)
                    self.alive()
                    raise

    def settle(self):
        """Wait for every call posted and queued; raise the first refusal among them, the calls queued after it
        dropped."""
        while self.posted != self.answered or self.queue:
            self.flush()
            ch, t0 = self.channel, time.perf_counter()
            try:
                _wait(ch, ANSWERED, self.posted, self.done_fd, MASTER_ASLEEP)
            except EOFError:  # the worker is gone
                try:
                    self.proc.wait(timeout=5)
                finally:
                    self.alive()
            finally:
                self.waited += time.perf_counter() - t0
            self.answered = self.posted
            results, refused, messages, clocks = ch.read(ANSWER_BYTES)
            self.log.extend(messages)
            for name, fmu_time in clocks.items():
                self.instances[name].fmu_time = fmu_time
            for op, result in zip(self.sent, results):
                if op[0] == "get" and len(op) > 2:
                    op[2][1] = result
            self.results.extend(results)
            if refused is not None:  # as in one process, nothing after a refused call is made
                self.queue = []
                for instance in self.instances.values():  # what was not set or read, no cache may keep
                    instance.inputs_changed += 1
                    instance.calls += 1
                raise FmuCallError(*refused)

    def call(self, op):
        """Queue one call and wait for its result."""
        self.queue.append(op)
        self.results = []
        self.settle()
        return self.results[-1]

    def close(self):
        try:
            if self.proc.poll() is None:
                self.queue = [("exit",)]
                self.flush()
                self.proc.stdin.close()
                self.proc.wait(timeout=10)
        except (OSError, subprocess.TimeoutExpired, FmuCallError):
            self.proc.kill()
            self.proc.wait()
        finally:
            os.close(self.done_fd)
            self.channel.release()
            self.shm.close()
            self.shm.unlink()


class RemoteGroup:
    """RealGroup's interface on a RemoteInstance: the set of the values it set last is skipped as RealGroup skips
    it (the same rule, so that the calls and the instance's counters are those of an instance in this process)."""

    def __init__(self, instance, vrs):
        self.instance = instance
        self.id = instance.worker.new_id()
        instance.worker.queue.append(("group", self.id, instance.name, list(vrs)))
        self._last, self._set_at = None, None
        self._read = None  # [instance.calls after a read queued ahead (prefetch), its values once answered]

    def prefetch(self):
        """Queue a read behind the calls queued before it, for the next get() to return without a wait of its own."""
        fmu = self.instance
        fmu.calls += 1
        self._read = [fmu.calls, None]
        fmu.worker.queue.append(("get", self.id, self._read))

    def get(self):
        fmu, read = self.instance, self._read
        self._read = None
        if read is not None and read[0] == fmu.calls:  # nothing reached the instance since the read queued ahead
            fmu.worker.settle()
            if read[0] == fmu.calls:  # still so: no refusal before it
                return np.array(read[1])
        fmu.calls += 1
        return np.array(fmu.worker.call(("get", self.id)))

    def set(self, values):
        fmu = self.instance
        data = np.asarray(values, dtype=np.float64).tobytes()
        if self._set_at == fmu.inputs_changed and data == self._last:
            return
        fmu.calls += 1
        fmu.inputs_changed += 1
        fmu.worker.queue.append(("set", self.id, data))
        self._set_at, self._last = fmu.inputs_changed, data


class RemoteInstance:
    """FmuInstance's interface for an instance that lives in a worker process (see the module's text)."""

    def __init__(self, worker, archive, name, logging_on=True):
        self.worker, self.archive, self.name = worker, archive, name
        self.fmu_time, self.calls, self.inputs_changed = 0.0, 0, 0
        worker.instances[name] = self
        worker.call(("new", name, str(archive.path), archive.unzip_dir, logging_on))

    def vr(self, names):
        return [self.archive.vrs[n] for n in names]

    def real_group(self, vrs):
        return RemoteGroup(self, vrs)

    def _method(self, method, *args, wait=True, calls=1, changes=0):
        self.calls += calls
        self.inputs_changed += changes
        op = ("call", self.name, method, args)
        if not wait:
            self.worker.queue.append(op)
            return None
        return self.worker.call(op)

    def _state(self, kind, sid, changes=0):
        self.calls += 1
        self.inputs_changed += changes
        self.worker.call((kind, self.name, sid))
        return sid

    def set_real(self, vrs, values):
        self._method("set_real", list(vrs), [float(v) for v in values], changes=1)

    def get_real(self, vrs):
        return self._method("get_real", list(vrs))

    def set_integer(self, vrs, values):
        self._method("set_integer", list(vrs), [int(v) for v in values], changes=1)

    def enter_initialization(self, start_time, stop_time):
        self._method("enter_initialization", start_time, stop_time, calls=2)

    def exit_initialization(self):
        self._method("exit_initialization")

    def do_step(self, t, h):
        """Queued: posted with what follows it, by the next call that waits or the system's flush."""
        self._method("do_step", t, h, wait=False)

    def get_state(self):
        """A handle of the state the worker keeps."""
        return self._state("get_state", self.worker.new_id())

    def set_state(self, state):
        self._state("set_state", state, changes=1)  # the state holds the inputs of its time

    def free_state(self, state):
        self._state("free_state", state)

    def free(self):
        if self.worker.proc.poll() is None:
            try:
                self.worker.call(("free", self.name))
            except FmuCallError:  # freed all the same when the worker ends
                pass


# -- the worker's side ----------------------------------------------------------------------------------

def _attach(name):
    """The master's shared memory, not tracked here: the master's process owns it (and removes it)."""
    try:
        return shared_memory.SharedMemory(name=name, track=False)
    except TypeError:  # Python before 3.13 tracks every attach, and would remove it when this process ends
        from multiprocessing import resource_tracker
        register, resource_tracker.register = resource_tracker.register, lambda *args, **kwargs: None
        try:
            return shared_memory.SharedMemory(name=name)
        finally:
            resource_tracker.register = register


class _Served:
    """A worker's instances, their groups and saved states: one method per kind of call the master queues."""

    def __init__(self):
        self.instances, self.groups, self.states, self.archives, self.log = {}, {}, {}, {}, []

    def new(self, name, path, unzip_dir, logging_on):
        from ..fmi2 import FmuArchive, FmuInstance
        archive = self.archives.get(path) or self.archives.setdefault(path, FmuArchive.unpacked(path, unzip_dir))
        self.instances[name] = FmuInstance(archive, name, logging_on, log=self.log)

    def group(self, gid, name, vrs):
        self.groups[gid] = self.instances[name].real_group(vrs)

    def set(self, gid, data):
        self.groups[gid].set(np.frombuffer(data))

    def get(self, gid):
        return self.groups[gid].get().tolist()

    def call(self, name, method, args):
        return getattr(self.instances[name], method)(*args)

    def get_state(self, name, sid):
        self.states[sid] = self.instances[name].get_state()

    def set_state(self, name, sid):
        self.instances[name].set_state(self.states[sid])

    def free_state(self, name, sid):
        self.instances[name].free_state(self.states.pop(sid))

    def free(self, name):
        self.instances.pop(name).free()

    def close(self):
        for fmu in self.instances.values():
            fmu.free()


def _serve(shm_name, done_fd):
    """The worker's loop: take each posted batch, make its calls in order (after a refusal, none of the rest),
    answer with the results, the refusal, the new messages and the instances' clocks; until exit or EOF."""
    shm = _attach(shm_name)
    channel, wake, served, sent, done = _Channel(shm), sys.stdin.fileno(), _Served(), 0, 0
    try:
        while True:
            try:
                _wait(channel, POSTED, done, wake, WORKER_ASLEEP, changed=True)
            except EOFError:
                return
            done = channel.get(POSTED)
            results, refused = [], None
            for kind, *args in channel.read(BATCH_BYTES):
                if kind == "exit":
                    return
                try:
                    results.append(getattr(served, kind)(*args))
                except FmuCallError as error:
                    refused = (error.instance, error.function, error.status, error.messages)
                except Exception as error:  # noqa: BLE001 - a defect named to the master, not a dead worker
                    name = args[0] if kind not in ("set", "get", "group") else "a worker process"
                    refused = (name, kind, 4, [f"{type(error).__name__}: {error}"])
                if refused is not None:
                    break
            clocks = {name: fmu.fmu_time for name, fmu in served.instances.items()}
            messages, sent = served.log[sent:], len(served.log)
            answer = pickle.dumps((results, refused, messages, clocks), protocol=pickle.HIGHEST_PROTOCOL)
            if len(answer) > AREA:  # a flood of messages: the latest ones, and how many were left out
                kept = messages[-1000:]
                kept.insert(0, ("WARNING", f"{len(messages) - len(kept)} messages of the worker process left out"))
                answer = pickle.dumps((results, refused, kept, clocks), protocol=pickle.HIGHEST_PROTOCOL)
            channel.write(ANSWER_BYTES, answer)
            channel.set(ANSWERED, done)
            if channel.get(MASTER_ASLEEP):
                os.write(done_fd, b"d")
    finally:
        served.close()
        channel.release()
        shm.close()


def main():
    """A worker process's entry: python -c "...; main()" SHARED_MEMORY_NAME ANSWER_FD."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the master's to take, between steps
    _serve(sys.argv[1], int(sys.argv[2]))
