"""Units spread over processes (simulation.processes, hydrocosim.master.processes): the results of one process bit
for bit under every algorithm, a refusal and a dead worker named as in one process, nothing left behind."""
import dataclasses
import glob
import os
import signal

import numpy as np
import pytest

from conftest import SEED
from fmu_helpers import one_link_arm
from hydrocosim.cli import main
from hydrocosim.errors import InputError, SimulationError
from hydrocosim.master import co_simulate, processes
from hydrocosim.scenario import load_scenario

CORES = len(os.sched_getaffinity(0))
pytestmark = pytest.mark.skipif(CORES < 2, reason="needs 2 cores")


def spread(sc, n=2):
    return dataclasses.replace(sc, settings=dataclasses.replace(sc.settings, processes=n))


@pytest.fixture
def workers(monkeypatch):
    """Every WorkerProcess made, and the shared memory of this machine before: both checked after the test."""
    made, before = [], set(glob.glob("/dev/shm/psm_*"))
    original = processes.WorkerProcess.__init__

    def init(self, *args, **kwargs):
        original(self, *args, **kwargs)
        made.append(self)
    monkeypatch.setattr(processes.WorkerProcess, "__init__", init)
    yield made
    for worker in made:  # each ended and reaped, its shared memory removed
        assert worker.proc.poll() is not None
        assert not os.path.exists(f"/dev/shm/{worker.shm.name}")
    assert set(glob.glob("/dev/shm/psm_*")) <= before


@pytest.mark.parametrize("settings", [
    dict(extrapolation=0),  # the exported plan
    dict(extrapolation=2),
    dict(adaptive=True),  # FMU states saved every step, steps rejected and rolled back
], ids=["export", "extrapolation2", "adaptive"])
def test_two_processes_give_the_results_of_one_bit_for_bit(fmu_dir, workers, settings):
    sc = load_scenario(SEED, stop_time=0.04, algorithm="jacobi", propagation="after-step", **settings)
    one = co_simulate(sc, fmu_dir=fmu_dir)
    assert not workers
    two = co_simulate(spread(sc), fmu_dir=fmu_dir)
    assert len(workers) == 1 and len(workers[0].instances) >= 2  # the cylinders stepped in the worker
    assert two.names == one.names and len(two.time) == len(one.time) > 20
    assert np.array_equal(two.time, one.time)
    for name in one.names:
        assert np.array_equal(two[name], one[name]), name
    for key in ("iterations", "rejected_steps", "unconverged_steps", "energy_residual"):
        assert two.stats[key] == one.stats[key], key
    assert 0 < two.stats["fmu_time"] < two.stats["wall_time"]  # the waits for the worker, not its instantiation


def test_every_process_gets_units_and_the_master_the_lightest_share():
    """The share's weight: the connections of its units (the master's process also runs the master)."""
    sc = load_scenario(SEED)
    assert set(processes.placement(sc, 1).values()) == {0}
    for n in range(2, 6):
        where = processes.placement(sc, n)
        assert set(where) == set(sc.instances) and set(where.values()) == set(range(n))
        load = [sum(1 + sum(u in (c.src[0], c.dst[0]) for c in sc.connections) for u in where if where[u] == k)
                for k in range(n)]
        assert load[0] == min(load), (n, where)


def one_link_into_its_stop(path):
    """The paper's link 1 swung so fast against G1 that G1's piston chamber empties within a few steps."""
    path.write_text(f"""connections = [["arm.q[1]", "G1.q"], ["arm.qd[1]", "G1.qd"], ["G1.Q", "arm.Q[1]"]]
[simulation]
stop_time = 0.1
algorithm = "jacobi"
propagation = "after-step"
stiffness_check = "off"
{one_link_arm(0.58, -5.0)}[instances.G1]
model = "HydraulicCylinder"
inputs = {{ u = 0.0 }}
""")
    return load_scenario(path)


def test_a_refusal_in_a_worker_ends_the_run_as_in_one_process(tmp_path, fmu_dir, workers):
    sc = one_link_into_its_stop(tmp_path / "stop.toml")
    assert processes.placement(sc, 2)["G1"] == 1  # the refusing unit is the worker's
    failed = []
    for n in (1, 2):
        with pytest.raises(SimulationError) as caught:
            co_simulate(spread(sc, n), fmu_dir=fmu_dir)
        failed.append(caught.value)
    one, two = failed
    assert "fmi2DoStep of G1 failed with status 3 (error): G1: t = 0.005 s: chamber volume" in one.args[0]
    assert two.args[0] == one.args[0]
    assert np.array_equal(two.args[1].values, one.args[1].values) and len(one.args[1].time) > 3


def test_a_killed_worker_is_named_and_the_steps_before_are_kept(fmu_dir, workers):
    sc = spread(load_scenario(SEED, stop_time=0.2, algorithm="jacobi", propagation="after-step"))

    def kill(done, total):
        if done >= 0.05 and workers[0].proc.poll() is None:
            os.kill(workers[0].proc.pid, signal.SIGKILL)
    with pytest.raises(SimulationError) as caught:
        co_simulate(sc, fmu_dir=fmu_dir, progress=kill)
    text = caught.value.args[0]
    names = ", ".join(workers[0].instances)
    assert f"the worker process of {names} failed with status 4 (fatal): it ended with signal 9 (SIGKILL)" in text
    res = caught.value.args[1]
    assert not res.complete and 0.05 <= res.time[-1] < 0.06 and np.all(np.isfinite(res.values))


@pytest.mark.parametrize("value, plan, said", [
    (0, "", "must be positive"), (1.5, "", "must be an integer"),
    (CORES + 1, "", f"must be at most the {CORES} cores"),
    (2, "", "got gauss-seidel with feedthrough: there the values passed between the units within a step"),
    (2, 'algorithm = "jacobi"', "got jacobi with feedthrough")])
def test_a_bad_processes_setting_is_named(seed_copy, value, plan, said):
    text = seed_copy.read_text().replace("[simulation]", f"[simulation]\nprocesses = {value}", 1)
    text = text.replace('algorithm = "gauss-seidel"', plan or 'algorithm = "gauss-seidel"')
    seed_copy.write_text(text)
    with pytest.raises(InputError) as caught:
        load_scenario(seed_copy)
    assert "simulation.processes" in str(caught.value) and said in str(caught.value)


def test_the_command_line_refuses_zero_processes(capsys):
    assert main(["run", str(SEED), "--processes", "0", "--stop", "0.01"]) == 2
    err = capsys.readouterr().err
    assert "--processes: must be a positive integer" in err and "Traceback" not in err


def _count_up(name, n):
    shm = processes._attach(name)
    channel = processes._Channel(shm)
    for i in range(1, n + 1):
        channel.set(processes.POSTED, i)
    channel.release()
    shm.close()


def test_the_other_side_never_reads_a_word_being_written():
    """One process counts a header word up while this one reads it: every value read is one written, never less
    than the one read before it (a write that zero-fills first, as struct.pack_into does, shows a 0 within a
    few thousand reads)."""
    import multiprocessing
    from multiprocessing import shared_memory
    shm = shared_memory.SharedMemory(create=True, size=processes.HEADER_SIZE)
    channel = processes._Channel(shm)
    n, last, reads = 300_000, 0, 0
    writer = multiprocessing.get_context("fork").Process(target=_count_up, args=(shm.name, n))
    try:
        writer.start()
        while last < n:
            value = channel.get(processes.POSTED)
            assert last <= value <= n, (last, value)
            last, reads = value, reads + 1
        writer.join(10)
        assert writer.exitcode == 0 and reads > 1000
    finally:
        channel.release()
        shm.close()
        shm.unlink()
