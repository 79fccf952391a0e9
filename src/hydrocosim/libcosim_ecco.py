"""libcosim's ECCO on an OSP export with any number of power bonds, through libcosimpy's API.

libcosim's own loader (cosim::load_osp_config, libcosimc 0.11 as libcosimpy 0.0.6 ships it, and libcosim's
master of August 2025) takes one power bond only: add_power_bonds in osp_config_parser.cpp checks, inside its
loop over the bond names, that every name has made a bond, so with a second name it refuses the file ("The number
of powerbonds (1) is not equal to the number of unique power bond names (3) found in the configured system").
ecco_execution builds from the same OspSystemStructure.xml what that loader builds (its simulators in order,
their initial values, every VariableConnection and VariableGroupConnection resolved through the OSP-IS model
descriptions as libcosim resolves them, libcosim's ecco_algorithm with the EccoConfiguration) and adds every
powerBond to the algorithm, as libcosim's loader adds its one.
"""
import dataclasses
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from .osp_model_description import _local, fmu_description, group_variables

# libcosimpy's EccoParams field of each EccoConfiguration element
ECCO_FIELDS = {"SafetyFactor": "safety_factor", "StepSize": "step_size", "MinimumStepSize": "min_step_size",
               "MaximumStepSize": "max_step_size", "MinimumChangeRate": "min_change_rate",
               "MaximumChangeRate": "max_change_rate", "ProportionalGain": "p_gain", "IntegralGain": "i_gain",
               "RelativeTolerance": "rel_tolerance", "AbsoluteTolerance": "abs_tolerance"}


def _children(element, name):
    return [e for e in element.iter() if _local(e.tag) == name]


@dataclasses.dataclass
class EccoRun:
    """A libcosim execution with libcosim's ECCO and what keeps it alive: {simulator: (index, {variable: value
    reference})}, the algorithm and the slaves (libcosimpy objects), the number of power bonds."""
    execution: object
    simulators: dict
    algorithm: object
    slaves: list
    bonds: int


def ecco_execution(osp_xml):
    """An EccoRun of an OspSystemStructure.xml with <Algorithm>ecco</Algorithm>, its power bonds all in ECCO."""
    from libcosimpy.CosimAlgorithm import CosimAlgorithm, EccoParams
    from libcosimpy.CosimExecution import CosimExecution
    root = ET.parse(osp_xml).getroot()
    config = next(iter(_children(root, "EccoConfiguration")), None)
    if config is None:
        raise ValueError(f"{osp_xml}: no EccoConfiguration (an export with --algorithm ecco has one)")
    start = next((float(e.text) for e in root if _local(e.tag) == "StartTime"), 0.0)
    if start != 0.0:
        raise ValueError(f"{osp_xml}: StartTime {start:g} s: libcosimpy's execution with an algorithm of its own "
                         f"starts at 0 s")
    params = {ECCO_FIELDS[_local(e.tag)]: float(e.text) for e in config if _local(e.tag) in ECCO_FIELDS}
    algorithm = CosimAlgorithm.create_ecco_algorithm(EccoParams(**params))
    execution = CosimExecution.from_algorithm(algorithm)
    folder = Path(osp_xml).parent
    simulators, slaves, described = _add_simulators(execution, root, folder)
    for src, dst in _connections(root, described):
        if execution.connect_real_variables(*_ref(simulators, src), *_ref(simulators, dst)) < 0:
            raise ValueError(f"{osp_xml}: libcosim refused the connection {src} -> {dst}")
    bonds = _power_bonds(root)
    for input_a, output_a, input_b, output_b in bonds:
        # libcosimpy's order: each side's simulator, its output, its input (ECCO multiplies them: the side's power)
        (sa, ua), (_, ya), (sb, ub), (_, yb) = (_ref(simulators, x) for x in (input_a, output_a, input_b, output_b))
        if algorithm.add_power_bond(sa, ya, ua, sb, yb, ub) < 0:
            raise ValueError(f"{osp_xml}: libcosim refused the power bond {input_a[0]}-{input_b[0]}")
    return EccoRun(execution, simulators, algorithm, slaves, len(bonds))


def _ref(simulators, end):
    index, refs = simulators[end[0]]
    return index, refs[end[1]]


def _add_simulators(execution, root, folder):
    """Each Simulator added with its initial values: ({name: (index, refs)}, the slaves, {name: (causalities,
    groups)} with the groups of the OSP-IS file beside its FMU or beside the XML, as libcosim looks for it)."""
    from libcosimpy.CosimSlave import CosimLocalSlave
    simulators, slaves, described = {}, [], {}
    setters = {"Real": (execution.real_initial_value, float), "Integer": (execution.integer_initial_value, int),
               "Boolean": (execution.boolean_initial_value, lambda v: v in ("true", "1")),
               "String": (execution.string_initial_value, str)}
    for sim in _children(root, "Simulator"):
        name, fmu = sim.get("name"), folder / sim.get("source")
        slaves.append(CosimLocalSlave(str(fmu), name))
        index = execution.add_local_slave(slaves[-1])
        refs = {v.name.decode(): v.reference for v in execution.slave_variables(index)}
        simulators[name] = (index, refs)
        model, variables, _ = fmu_description(fmu)
        osp = next((p for p in (fmu.parent / f"{model}_OspModelDescription.xml",
                                folder / f"{model}_OspModelDescription.xml") if p.is_file()), None)
        described[name] = ({v: c for v, (c, _) in variables.items()}, group_variables(osp) if osp else {})
        for value in _children(sim, "InitialValue"):
            (typed,) = list(value)
            setter, cast = setters[_local(typed.tag)]
            setter(index, refs[value.get("variable")], cast(typed.get("value")))
    return simulators, slaves, described


def _connections(root, described):
    """(output, input) of every connection, (simulator, variable) each: a VariableGroupConnection pairs its
    groups' variables in order, each way round as its first variable's causality says (libcosim's rule)."""
    out = []
    for c in _children(root, "VariableConnection"):
        a, b = ((e.get("simulator"), e.get("name")) for e in list(c))
        out.append((a, b) if described[a[0]][0].get(a[1]) in ("output", "calculatedParameter") else (b, a))
    for c in _children(root, "VariableGroupConnection"):
        (sa, ga), (sb, gb) = ((e.get("simulator"), e.get("name")) for e in list(c))
        va, vb = described[sa][1].get(ga), described[sb][1].get(gb)
        if va is None or vb is None or len(va) != len(vb):
            raise ValueError(f"VariableGroupConnection {sa}.{ga} - {sb}.{gb}: groups missing or of different sizes")
        for x, y in zip(va, vb):
            out.append(((sa, x), (sb, y)) if described[sa][0].get(x) in ("output", "calculatedParameter")
                       else ((sb, y), (sa, x)))
    return out


def _power_bonds(root):
    """(input_a, output_a, input_b, output_b) of each powerBond, as libcosim's loader reads its two
    VariableConnections: the first gives input_a and output_b, the second input_b and output_a."""
    named = {}
    for c in _children(root, "VariableConnection"):
        if c.get("powerBond"):
            named.setdefault(c.get("powerBond"), []).append({e.get("causality"): (e.get("simulator"), e.get("name"))
                                                             for e in list(c)})
    out = []
    for name, pair in named.items():
        if len(pair) != 2 or any(set(c) != {"input", "output"} for c in pair):
            raise ValueError(f"power bond {name}: needs two VariableConnections, each of an output and an input")
        out.append((pair[0]["input"], pair[1]["output"], pair[1]["input"], pair[0]["output"]))
    return out


def record(execution, simulators, names, stop_time):
    """Step a libcosim execution to stop_time (s), reading the named '<simulator>.<variable>' values after each
    step: {'time': array, name: array, 'wall': s}."""
    from libcosimpy.CosimObserver import CosimObserver
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    ends = [_ref(simulators, n.split(".", 1)) for n in names]
    times, rows, started = [], [], time.perf_counter()
    while not times or times[-1] < stop_time - 1e-12:
        if not execution.step():
            raise RuntimeError(f"libcosim could not complete the step after t = {times[-1] if times else 0.0:g} s")
        times.append(execution.status().current_time * 1e-9)
        rows.append([observer.last_real_values(i, [r])[0] for i, r in ends])
    out = {"time": np.array(times), "wall": time.perf_counter() - started}
    out.update({n: np.array(col) for n, col in zip(names, zip(*rows))})
    return out
