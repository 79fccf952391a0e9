"""The master's lean FMI call path (hydrocosim.fmi2.RealGroup): the same results, messages and error naming as
fmpy's list-converting getReal / setReal, under every algorithm."""
import dataclasses
from collections import Counter

import numpy as np
import pytest

from conftest import SEED
from hydrocosim.build import fmu_paths
from hydrocosim.fmi2 import FmuArchive, FmuCallError, FmuInstance, RealGroup
from hydrocosim.master import co_simulate
from hydrocosim.scenario import load_scenario


class ListGroup:
    """RealGroup's interface through FMU2Slave.getReal / setReal: the call path before RealGroup."""

    def __init__(self, instance, vrs):
        self.instance, self.vrs = instance, list(vrs)

    def get(self):
        return np.array(self.instance.get_real(self.vrs))

    def set(self, values):
        self.instance.set_real(self.vrs, list(values))


@pytest.mark.parametrize("settings", [dict(), dict(algorithm="jacobi", extrapolation=0, propagation="after-step"),
                                      dict(algorithm="iterative", extrapolation=0)], ids=["gs2", "jacobi", "iterative"])
def test_grouped_calls_give_the_results_of_list_calls_bit_for_bit(fmu_dir, monkeypatch, settings):
    sc = load_scenario(SEED, stop_time=0.05, **settings)
    grouped = co_simulate(sc, fmu_dir=fmu_dir)
    monkeypatch.setattr(FmuInstance, "real_group", lambda self, vrs: ListGroup(self, vrs))
    listed = co_simulate(sc, fmu_dir=fmu_dir)
    assert grouped.names == listed.names and len(grouped.time) == len(listed.time) > 40
    for name in grouped.names:
        assert np.array_equal(grouped[name], listed[name]), name
    assert grouped.stats["iterations"] == listed.stats["iterations"]


def test_a_refused_grouped_call_names_the_instance_the_call_and_the_cause(fmu_dir):
    sc = load_scenario(SEED)
    archive = FmuArchive(fmu_paths(sc, fmu_dir)["G1"])
    fmu = FmuInstance(archive, "G1x")
    try:
        fmu.enter_initialization(0.0, 1.0)
        group = fmu.real_group([10 ** 6])  # not a value reference of the FMU
        with pytest.raises(FmuCallError) as caught:
            group.get()
        assert caught.value.instance == "G1x" and caught.value.function == "fmi2GetReal"
        assert "fmi2GetReal of G1x" in str(caught.value) and "1000000" in str(caught.value)
        good = fmu.real_group([archive.vrs["p1"], archive.vrs["p2"]])
        assert np.all(np.isfinite(good.get())) and good.values.shape == (2,)
        spent = fmu.fmu_time
        with pytest.raises(FmuCallError) as caught:
            fmu.real_group([archive.vrs["Q"]]).set([1.0])
        assert caught.value.function == "fmi2SetReal" and "output" in str(caught.value)
        assert fmu.fmu_time > spent
    finally:
        fmu.free()
        archive.close()


def test_recorded_values_are_copies_not_the_shared_buffer(fmu_dir):
    """Each recorded row keeps its values: the grouped reads return a view of one buffer per group."""
    sc = load_scenario(SEED, stop_time=0.02)
    res = co_simulate(dataclasses.replace(sc, record=[("arm", "q[1]"), ("G1", "p1")]), fmu_dir=fmu_dir)
    assert len(np.unique(res["G1.p1"])) > 10


def test_the_exported_plan_sets_each_unit_once_a_step(fmu_dir, monkeypatch):
    """Jacobi, inputs held (order 0), outputs set after the step (the OSP export's plan): the held inputs set
    again before the next step are the values set after the last one, and cost no call; as libcosim, one
    fmi2SetReal per unit with inputs and step (counted over the 20 steps that a run of 40 has more than one of
    20)."""
    calls = []
    original = RealGroup._call
    monkeypatch.setattr(RealGroup, "_call", lambda self, name: (calls.append(name), original(self, name))[1])
    counts = []
    for stop in (0.02, 0.04):
        sc = load_scenario(SEED, stop_time=stop, algorithm="jacobi", extrapolation=0, propagation="after-step")
        calls.clear()
        co_simulate(sc, fmu_dir=fmu_dir)
        counts.append(calls.count("fmi2SetReal"))
    fed = {c.dst[0] for c in sc.connections}
    assert counts[1] - counts[0] == 20 * len(fed), (counts, fed)


def test_the_exported_plan_reads_each_unit_once_a_step(fmu_dir, monkeypatch):
    """The same plan with every output recorded: what the recorder reads of a unit and its connected outputs come
    in one fmi2GetReal per unit and step, as libcosim reads them (counted over the 20 steps that a run of 40 has
    more than one of 20; the stiffness check, which reads its own numbers every 20 steps, off)."""
    calls = []
    original = RealGroup._call
    monkeypatch.setattr(RealGroup, "_call",
                        lambda self, name: (calls.append((self.instance.name, name)), original(self, name))[1])
    counts = []
    for stop in (0.02, 0.04):
        sc = load_scenario(SEED, stop_time=stop, algorithm="jacobi", extrapolation=0, propagation="after-step")
        sc = dataclasses.replace(sc, settings=dataclasses.replace(sc.settings, stiffness_check="off"))
        calls.clear()
        co_simulate(sc, fmu_dir=fmu_dir)
        counts.append(Counter(instance for instance, name in calls if name == "fmi2GetReal"))
    assert {name for name, _ in sc.record} == set(sc.instances)  # each unit recorded and read
    assert {name: (counts[1][name] - counts[0][name]) / 20 for name in sc.instances} == dict.fromkeys(sc.instances, 1.0)
