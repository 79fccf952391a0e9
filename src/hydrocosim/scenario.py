"""Scenario files (TOML): instances of FMUs, their parameters, connections, algorithm, recording.

Everything is checked before anything is simulated; the first problem stops the load with one
InputError naming the file, the key and what is allowed. The checks of a built-in model's parameters
are the model's own (hydrocosim.models), the ones its FMU makes in any host.
"""
from __future__ import annotations

import json
import math
import os
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from types import SimpleNamespace

from . import plugins
from .errors import InputError
from .models import MODELS, TABLE_SIZE
from .models.ports import EFFORT_SIDE, FLOW_SIDE, ROLES, ROTATIONAL, SIGNAL

COUPLINGS = ("iqn-ils", "aitken")
PROPAGATIONS = ("feedthrough", "after-step")
STIFFNESS_CHECKS = ("warn", "off")
PLAN_SETTINGS = ("step", "algorithm", "extrapolation", "propagation", "adaptive")  # what stiffness_accepted is for
INSTANCE_KEYS = {"model", "fmu", "links", "channels", "parameters", "inputs", "description", "ports"}
TOP_KEYS = {"description", "simulation", "instances", "connections", "record", "reference", "study"}
REFERENCE_KEYS = {"rtol", "method"}
MAX_SIZE = 50


@dataclass
class Variable:
    """What the master needs to know of one FMU variable."""
    name: str
    causality: str
    unit: str
    type: str = "Real"
    depends: tuple = ()
    spec: object = None  # the models.Var of a built-in model


@dataclass
class Instance:
    name: str
    model: str | None  # a built-in model, or None for an external FMU file
    size: int | None
    fmu_path: Path | None
    variables: dict[str, Variable]
    parameters: dict[str, float | int] = field(default_factory=dict)
    inputs: dict[str, float] = field(default_factory=dict)
    ports: list = field(default_factory=list)  # models.ports.Port: the model's, or the scenario's for an FMU file

    @property
    def identifier(self) -> str:
        return MODELS[self.model].identifier(self.size) if self.model else self.fmu_path.stem

    def parameter(self, name: str) -> float | int:
        """The parameter value in force: the scenario's, else the FMU's default."""
        if name in self.parameters:
            return self.parameters[name]
        return self.variables[name].spec.start

    def values(self) -> dict:
        """Every parameter and input of a built-in model with the value in force (inputs: given or start)."""
        return {n: self.parameters.get(n, self.inputs.get(n, v.spec.start)) for n, v in self.variables.items()
                if v.causality in ("parameter", "input")}


@dataclass
class Connection:
    src: tuple[str, str]  # (instance, variable)
    dst: tuple[str, str]

    def __str__(self):
        return f"{self.src[0]}.{self.src[1]} -> {self.dst[0]}.{self.dst[1]}"


@dataclass
class Settings:
    stop_time: float = 4.0
    step: float = 1e-3
    algorithm: str = "gauss-seidel"    # a registered algorithm (hydrocosim.plugins)
    extrapolation: int = 2
    order: list[str] | None = None     # Gauss-Seidel order
    start_time: float = 0.0
    propagation: str = "feedthrough"
    coupling: str = "iqn-ils"          # interface solver of the iterative algorithm
    coupling_tolerance: float = 1e-8   # relative change of the held inputs that ends the iteration
    max_iterations: int = 30
    adaptive: bool = False             # error-controlled communication step
    error_tolerance: float = 1e-4      # relative local error per step, when adaptive
    min_step: float = 1e-6
    max_step: float = 0.05
    energy_correction: bool = False    # NEPCE-style energy correction at the power bonds
    stiffness_check: str = "warn"      # "warn": the bonds' numbers against the plan's region (master.stiffness)
    stiffness_accepted: str = ""       # why the scenario keeps a plan the check finds too stiff (no warning then)
    algorithm_options: dict = field(default_factory=dict)  # keyword arguments of the algorithm
    processes: int = 1                 # processes the units are spread over, stepped at once (master.processes)


SIMULATION_KEYS = {f.name for f in fields(Settings)}
POSITIVE_SETTINGS = ("stop_time", "step", "coupling_tolerance", "error_tolerance", "min_step", "max_step")


@dataclass
class Scenario:
    path: Path
    description: str
    instances: dict[str, Instance]
    connections: list[Connection]
    settings: Settings
    record: list[tuple[str, str]]
    reference: dict


class _Checker:
    """Builds InputErrors that name the file and the key."""

    def __init__(self, path):
        self.path = path

    def fail(self, key, message):
        raise InputError(f"{self.path}: {key}: {message}")

    def table(self, value, key):
        if not isinstance(value, dict):
            self.fail(key, f"must be a table, got {type(value).__name__}")
        return value

    def keys(self, table, allowed, key):
        for k in table:
            if k not in allowed:
                where = f"{key}.{k}" if key else k
                self.fail(where, f"unknown key; allowed: {', '.join(sorted(allowed))}")

    def number(self, value, key, positive=False, integer=False):
        if isinstance(value, bool) or not isinstance(value, int if integer else (int, float)):
            self.fail(key, f"must be {'an integer' if integer else 'a number'}, got {value!r}")
        if not math.isfinite(value):
            self.fail(key, f"must be a finite number, got {value!r}")
        if positive and not value > 0:
            self.fail(key, f"must be positive, got {value!r}")
        return value


def _flatten(name, value):
    """x = [..] -> x[i]; x = [[..], ..] -> x[i,j]; scalars stay."""
    if not isinstance(value, list):
        return {name: value}
    out = {}
    for i, item in enumerate(value, start=1):
        if isinstance(item, list):
            for j, sub in enumerate(item, start=1):
                out[f"{name}[{i},{j}]"] = sub
        else:
            out[f"{name}[{i}]"] = item
    return out


# -- [simulation] ------------------------------------------------------------------------------------

def _settings(chk, sim, overrides):
    """Settings from the [simulation] table, then the overrides (command line, keyword arguments)."""
    chk.keys(sim, SIMULATION_KEYS, "simulation")
    settings = Settings()
    for key, value in sim.items():
        where = f"simulation.{key}"
        if key in POSITIVE_SETTINGS:
            value = float(chk.number(value, where, positive=True))
        elif key == "start_time":
            value = float(chk.number(value, where))
        elif key in ("max_iterations", "processes"):
            value = chk.number(value, where, positive=True, integer=True)
        elif key in ("adaptive", "energy_correction") and not isinstance(value, bool):
            chk.fail(where, f"must be true or false, got {value!r}")
        elif key == "algorithm" and isinstance(value, str) and ":" in value:
            chk.fail(where, "must be the registered name of an algorithm: a scenario file names no module to import "
                            "(the command line's --algorithm takes module:Class for an experiment)")
        elif key == "stiffness_accepted" and not (isinstance(value, str) and value.strip()):
            chk.fail(where, f"must be a sentence saying why the plan is kept, got {value!r}")
        elif key == "algorithm_options":
            value = dict(chk.table(value, where))
        setattr(settings, key, value)
    unknown = set(overrides) - SIMULATION_KEYS
    if unknown:
        raise TypeError(f"unknown settings {sorted(unknown)}")
    for key, value in overrides.items():
        if value is not None:
            if key in PLAN_SETTINGS and value != getattr(settings, key):
                settings.stiffness_accepted = ""  # the scenario accepted its own plan, not this one
            setattr(settings, key, value)
    _check_settings(chk, settings)
    return settings


def _check_settings(chk, st):
    try:
        plugins.algorithm_class(st.algorithm)
    except InputError as error:
        chk.fail("simulation.algorithm", error.args[0])
    if st.energy_correction and st.algorithm in ("iterative", "auto"):
        chk.fail("simulation.energy_correction", f"corrects explicit schemes (jacobi, gauss-seidel); {st.algorithm} "
                                                 "converges the bonds within the steps it iterates itself")
    if st.coupling not in COUPLINGS:
        chk.fail("simulation.coupling", f"must be one of {', '.join(COUPLINGS)}, got {st.coupling!r}")
    if st.min_step > st.max_step:
        chk.fail("simulation.min_step", f"must not exceed simulation.max_step ({st.max_step})")
    if st.stiffness_check not in STIFFNESS_CHECKS:
        chk.fail("simulation.stiffness_check", f"must be one of {', '.join(STIFFNESS_CHECKS)}, got "
                                               f"{st.stiffness_check!r}")
    if st.propagation not in PROPAGATIONS:
        chk.fail("simulation.propagation", f"must be one of {', '.join(PROPAGATIONS)}, got {st.propagation!r}")
    if isinstance(st.extrapolation, bool) or st.extrapolation not in (0, 1, 2):
        chk.fail("simulation.extrapolation", f"must be 0, 1 or 2, got {st.extrapolation!r}")
    for key in ("step", "stop_time"):
        chk.number(getattr(st, key), f"simulation.{key}", positive=True)
    chk.number(st.processes, "simulation.processes", positive=True, integer=True)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    if st.processes > cores:  # each process spins while it waits: more of them than cores would take turns
        chk.fail("simulation.processes", f"must be at most the {cores} cores this process may use, got {st.processes}")
    if st.processes > 1 and (st.algorithm != "jacobi" or st.propagation != "after-step"):
        chk.fail("simulation.processes", f"steps units at once under algorithm = \"jacobi\" with propagation = "
                 f"\"after-step\" (the plan of the OSP and SSP exports), got {st.algorithm} with {st.propagation}: "
                 "there the values passed between the units within a step would each cross processes, slower than "
                 "one process")
    if st.step > st.stop_time - st.start_time:
        chk.fail("simulation.step", f"must not exceed the simulated time, got {st.step}")


# -- [instances] -------------------------------------------------------------------------------------

def _builtin_variables(model, size):
    return {v.name: Variable(v.name, v.causality, v.unit, v.type, v.depends, v) for v in MODELS[model].declare(size)}


def _fmu_variables(path):
    """({name: Variable}, modelName) of an FMU file's modelDescription."""
    from fmpy import read_model_description
    md = read_model_description(str(path))
    index = {i + 1: v.name for i, v in enumerate(md.modelVariables)}
    deps = {u.variable.name: tuple(d.name for d in (u.dependencies or [])) for u in md.outputs}
    out = {}
    for v in md.modelVariables:
        out[v.name] = Variable(v.name, v.causality, v.unit or (v.declaredType.unit if v.declaredType else "") or "",
                               v.type, deps.get(v.name, tuple(index.values())))
    return out, md.modelName


def _builtin_instance(chk, name, table, key):
    model = table["model"]
    if model not in MODELS:
        chk.fail(f"{key}.model", f"unknown model {model!r}; allowed: {', '.join(MODELS)}")
    size_key = MODELS[model].size_key
    for k in {spec.size_key for spec in MODELS.values()} - {None, size_key}:
        if k in table:
            chk.fail(f"{key}.{k}", f"not a setting of model {model}")
    size = None
    if size_key:
        if size_key not in table:
            chk.fail(f"{key}.{size_key}", f"missing: model {model} needs the number of {size_key} (1 to {MAX_SIZE})")
        size = chk.number(table[size_key], f"{key}.{size_key}", positive=True, integer=True)
        if size > MAX_SIZE:
            chk.fail(f"{key}.{size_key}", f"must be from 1 to {MAX_SIZE}, got {size}")
    return Instance(name, model, size, None, _builtin_variables(model, size), ports=MODELS[model].ports(size))


def _file_instance(chk, name, table, key, base):
    path = table["fmu"]
    if not isinstance(path, str):
        chk.fail(f"{key}.fmu", f"must be a path string, got {path!r}")
    fmu_path = (base / path).resolve()
    if not fmu_path.is_file():
        chk.fail(f"{key}.fmu", f"FMU file not found: {fmu_path}")
    try:
        variables, model_name = _fmu_variables(fmu_path)
    except Exception as error:  # fmpy raises many kinds for a broken archive
        chk.fail(f"{key}.fmu", f"not a readable FMU ({error})")
    return Instance(name, None, None, fmu_path, variables, ports=_file_ports(chk, table, key, fmu_path, variables,
                                                                            model_name))


def _file_ports(chk, table, key, fmu_path, variables, model_name):
    """The ports of an FMU file: the scenario's ports table, else the OSP-IS model description beside it, else
    none."""
    from .osp_model_description import PortError, osp_file, ports_from_osp, ports_from_table
    osp = osp_file(fmu_path, model_name)
    where, read = (f"{key}.ports", lambda: ports_from_table(chk.table(table["ports"], f"{key}.ports"), variables)) \
        if "ports" in table else (str(osp), lambda: ports_from_osp(osp, variables)) if osp else (None, list)
    try:
        return read()
    except PortError as error:
        chk.fail(where, str(error))


def _array_problem(inst, causality, pname, flat):
    """Why an array value does not fit the model's array of that name (its length, its nesting), or None.
    A table's arrays (table_t, table_u, ...) may be shorter than the table: table_n says how far it is used."""
    members = {v.name for v in inst.variables.values() if v.causality == causality and v.name.split("[")[0] == pname}
    if not members or pname in inst.variables:
        return None
    nested = "," in next(iter(members))
    if nested != any("," in k for k in flat):
        shape = f"{pname}[k,j]: give it nested, one list per k" if nested else f"{pname}[k]: give it as one flat list"
        return f"{pname} is indexed {shape}"
    size = f" for {MODELS[inst.model].size_key} = {inst.size}" if inst.model and inst.size else ""
    if pname.startswith("table_"):
        if not set(flat) <= members:
            return f"{pname} has at most {TABLE_SIZE} points per channel and one row per channel{size}"
        return None
    if len(flat) != len(members) or set(flat) != members:
        return f"{pname} has {len(members)} entries{size}, got {len(flat)}"
    return None


def _values(chk, inst, table, key, section, causality):
    """The instance's parameters or fixed inputs from its table, each checked against its declaration."""
    values = chk.table(table.get(section, {}), f"{key}.{section}")
    for pname, pvalue in values.items():
        flat = _flatten(pname, pvalue)
        problem = _array_problem(inst, causality, pname, flat) if isinstance(pvalue, list) else None
        if problem:
            chk.fail(f"{key}.{section}.{pname}", problem)
        for name, value in flat.items():
            where, problem = f"{key}.{section}.{name}", None
            var = inst.variables.get(name)
            if var is None or var.causality != causality:
                names = sorted({v.name.split("[")[0] for v in inst.variables.values() if v.causality == causality})
                chk.fail(where, f"no {causality} of that name in {inst.identifier}; allowed: {', '.join(names)}")
            if var.spec is not None:
                problem = var.spec.violation(value)
            elif var.type in ("Real", "Integer"):
                problem = None if (isinstance(value, (int, float)) and not isinstance(value, bool)
                                   and math.isfinite(value)) else "a finite number"
            if problem:
                chk.fail(where, f"must be {problem}, got {value!r}")
            getattr(inst, section)[name] = float(value) if var.type == "Real" else value
    table_length = MODELS[inst.model].table_length if inst.model else None
    if section == "parameters" and table_length and table_length in values:
        inst.parameters["table_n"] = len(values[table_length])  # a table sets its own length


def _load_instance(chk, name, table, base):
    key = f"instances.{name}"
    chk.table(table, key)
    chk.keys(table, INSTANCE_KEYS, key)
    if ("model" in table) == ("fmu" in table):
        chk.fail(key, "give exactly one of 'model' (a built-in FMU) or 'fmu' (a path to an .fmu file)")
    if "model" in table and "ports" in table:
        chk.fail(f"{key}.ports", f"model {table['model']} declares its own ports; a ports table is for an FMU file")
    inst = _builtin_instance(chk, name, table, key) if "model" in table else _file_instance(chk, name, table, key, base)
    _values(chk, inst, table, key, "parameters", "parameter")
    _values(chk, inst, table, key, "inputs", "input")
    return inst


FRAME_ROLES = ("origin", "orientation")  # the joint's frame, given on both ports of a rotational bond


def _joint_frames(chk, instances, connections):
    """Each actuator on a joint has that joint's frame: where both ports of a rotational bond declare the frame's
    parameters (an actuator's L and rpy, a Mechanism's L[k,1..3] and rpy[k,1..3]), the effort side's are taken
    from the flow side where the scenario leaves them out, and refused where they differ."""
    from .master.topology import bonds
    for bond in bonds(SimpleNamespace(instances=instances, connections=connections)):
        (a, mine), (b, theirs) = bond.effort_side, bond.flow_side
        inst, joint = instances[a], instances[b]
        for role in FRAME_ROLES:
            names, source = mine.var(role), theirs.var(role)
            if names is None or source is None or inst.model is None:
                continue
            value = [float(joint.parameter(n)) for n in source]
            given = [inst.parameters.get(n) for n in names]
            if all(v is None for v in given):
                inst.parameters.update(dict(zip(names, value)))
                continue
            own = [float(inst.parameter(n)) for n in names]
            if any(abs(x - y) > 1e-12 * max(1.0, abs(y)) for x, y in zip(own, value)):
                group = names[0].split("[")[0]
                chk.fail(f"instances.{a}.parameters.{group}",
                         f"{a}.{group} = {own} differs from {b}.{_span(source)} = {value} of the joint {a} drives "
                         f"({b}.{theirs.name}); give the same values or leave {group} out (then it is taken from {b})")


def _span(names):
    """x[k,1], x[k,2], x[k,3] written as x[k,1..3]."""
    head, first = names[0].rsplit("[", 1)[0], names[0][:-1]
    cut = max(first.rfind(","), first.rfind("["))
    return f"{first[:cut + 1]}{first[cut + 1:]}..{names[-1][cut + 1:-1]}]" if head else names[0]


def initial_angles(scenario, inst):
    """{port: angle at the start} of the instance's rotational effort-side ports: the fixed input or start value of
    its angle, or the initial angle the joint it is on declares (None where it comes from something else)."""
    feeds = {c.dst: c.src for c in scenario.connections}
    out = {}
    for port in inst.ports:
        if port.kind != ROTATIONAL or port.side != EFFORT_SIDE or port.var("angle") is None:
            continue
        angle = port.var("angle")
        src = feeds.get((inst.name, angle))
        if src is None:
            spec = inst.variables[angle].spec
            out[port.name] = inst.inputs.get(angle, spec.start if spec else None)
            continue
        joint = scenario.instances[src[0]]
        given = [p.var("initial_angle") for p in joint.ports if p.kind == ROTATIONAL and p.var("angle") == src[1]]
        out[port.name] = joint.parameter(given[0]) if given and given[0] and joint.model else None
    return out


def instance_problem(scenario, inst):
    """(key, message) of the first thing a built-in instance's FMU would refuse at its start (its parameters
    together, the configuration at its initial joint angles), or None: the checks of the model itself."""
    if not inst.model:
        return None
    spec, values = MODELS[inst.model], inst.values()
    for pname, allowed in spec.check(values)[:1]:
        return f"parameters.{pname}", f"must be {allowed}, got {values[pname]!r}"
    problem = spec.start_check(values, initial_angles(scenario, inst))
    if problem:
        return f"parameters{'.' + problem[0] if problem[0] else ''}", f"{problem[1]} at the initial configuration"
    return None


def _parse_ref(chk, text, key, instances):
    if not isinstance(text, str) or "." not in text:
        chk.fail(key, f"must be 'instance.variable', got {text!r}")
    inst, var = text.split(".", 1)
    if inst not in instances:
        chk.fail(key, f"{text!r}: unknown instance {inst!r} (the part before the first '.'); the instances are "
                      f"{', '.join(instances)}")
    if var not in instances[inst].variables:
        chk.fail(key, f"{instances[inst].identifier} has no variable {var!r}")
    return inst, var


WITH_MODELS = "interface models"  # a port line's third element: the interface models across the bond as well


def _port_of(instances, text):
    """(instance, Port) where text names an instance's port ("G1.rod", "arm.joint[1]"), else None."""
    if not isinstance(text, str) or "." not in text:
        return None
    inst, name = text.split(".", 1)
    if inst not in instances or name in instances[inst].variables:
        return None
    found = [p for p in instances[inst].ports if p.name == name]
    return (inst, found[0]) if found else None


def _port_line(chk, key, line, instances):
    """The variable pairs a port line stands for: the roles both ports declare, each from the port whose variable
    is an output to the one whose variable is an input (a bond's physical roles, its load pressure; with
    "interface models" its interface models too), checked: one kind, opposite sides, units that agree."""
    ends = [_port_of(instances, text) for text in line[:2]]
    if not all(ends):
        chk.fail(key, f"a port line joins two ports, got {line!r}: "
                      + "; ".join(f"{text}: {_ports_said(instances, text)}" for text, e in zip(line, ends) if not e))
    (a, pa), (b, pb) = ends
    if pa.kind != pb.kind:
        chk.fail(key, f"{line[0]} is a {pa.kind}, {line[1]} a {pb.kind}: a bond joins ports of one kind")
    if pa.kind != SIGNAL and {pa.side, pb.side} != {EFFORT_SIDE, FLOW_SIDE}:
        chk.fail(key, f"{line[0]} and {line[1]} are both the {pa.side} side of a {pa.kind}: one must give the "
                      f"effort, the other the flow")
    extras = line[2:]
    if any(x != WITH_MODELS for x in extras):
        chk.fail(key, f"a port line's third element may only be {WITH_MODELS!r}, got {extras!r}")
    pairs = []
    for role, _, _, _, meaning in ROLES[pa.kind]:
        va, vb = pa.var(role), pb.var(role)
        if va is None or vb is None or isinstance(va, tuple) or meaning == "parameter" or \
                (meaning == "interface" and not extras):
            continue
        ca, cb = instances[a].variables[va].causality, instances[b].variables[vb].causality
        if {ca, cb} != {"output", "input"}:
            continue  # a role both read or both give: no connection (a supply's compliance, a signal both take)
        ua, ub = instances[a].variables[va].unit, instances[b].variables[vb].unit
        if ua != ub:
            chk.fail(key, f"unit mismatch in the {role} of {line[0]} ({a}.{va}, {ua!r}) and {line[1]} ({b}.{vb}, "
                          f"{ub!r})")
        pairs.append([f"{a}.{va}", f"{b}.{vb}"] if ca == "output" else [f"{b}.{vb}", f"{a}.{va}"])
    if not pairs:
        chk.fail(key, f"{line[0]} and {line[1]} share no role to connect")
    return pairs


def is_port_line(instances, line):
    """Whether a connections entry is a port line (one of its ends names a port, or it has a third element)."""
    return len(line) == 3 or bool(_port_of(instances, line[0]) or _port_of(instances, line[1]))


def port_line_pairs(instances, line):
    """The variable connections a valid port line stands for, as [["from.output", "to.input"], ...]."""
    return _port_line(_Checker(Path("<port line>")), "connections", line, instances)


def _ports_said(instances, text):
    inst = text.split(".", 1)[0] if isinstance(text, str) else None
    if inst not in instances:
        return f"not an instance's port (unknown instance {inst!r}; the instances are {', '.join(instances)})"
    names = [p.name for p in instances[inst].ports]
    return f"{instances[inst].identifier} has no port {text.split('.', 1)[1]!r}" + \
        (f" (its ports: {', '.join(names)})" if names else " (it declares no ports)")


def _connections(chk, conns, instances):
    if not isinstance(conns, list):
        chk.fail("connections", "must be a list of [\"from.output\", \"to.input\"] pairs or "
                                "[\"a.port\", \"b.port\"] port lines")
    fixed = {(n, k) for n, inst in instances.items() for k in inst.inputs}
    connections, fed = [], {}
    for i, line in enumerate(conns):
        key = f"connections[{i}]"
        if not (isinstance(line, list) and len(line) in (2, 3)):
            chk.fail(key, f"must be a pair [\"from.output\", \"to.input\"] or a port line [\"a.port\", "
                          f"\"b.port\"], got {line!r}")
        if is_port_line(instances, line):
            pairs = _port_line(chk, key, line, instances)
        else:
            pairs = [line]
        for pair in pairs:
            src, dst = _parse_ref(chk, pair[0], key, instances), _parse_ref(chk, pair[1], key, instances)
            _check_pair(chk, key, pair, src, dst, instances, fixed, fed)
            fed[dst] = i
            connections.append(Connection(src, dst))
    for inst in instances.values():
        across = {p.var(role) for p in inst.ports for role in p.interface_roles()}  # the plain coupling does without
        for var in inst.variables.values():
            if (var.causality == "input" and not getattr(var.spec, "optional", False) and var.name not in across
                    and (inst.name, var.name) not in fed and var.name not in inst.inputs):
                chk.fail(f"instances.{inst.name}", f"input {var.name} is neither connected nor given in "
                                                   f"instances.{inst.name}.inputs")
    return connections


def _check_pair(chk, key, pair, src, dst, instances, fixed, fed):
    sv, dv = instances[src[0]].variables[src[1]], instances[dst[0]].variables[dst[1]]
    for ref, var, want in ((pair[0], sv, "output"), (pair[1], dv, "input")):
        if var.causality != want:
            article = "an" if var.causality[0] in "aeiou" else "a"
            chk.fail(key, f"{ref} is {article} {var.causality}, not an {want}")
    if dst in fed:
        chk.fail(key, f"{pair[1]} is already connected by connections[{fed[dst]}]")
    if sv.unit != dv.unit:
        chk.fail(key, f"unit mismatch: {pair[0]} is in {sv.unit!r}, {pair[1]} in {dv.unit!r}")
    if dst in fixed:
        chk.fail(key, f"{pair[1]} has a fixed value in instances.{dst[0]}.inputs and a connection")


def _record(chk, rec, instances, connections):
    """The recorded variables: the [record] list, or every real output (a port's outputs, such as a cylinder's
    supply port, where that port's input is connected)."""
    if rec is None:
        fed = {c.dst for c in connections}
        return [(n, v.name) for n, inst in instances.items() for v in inst.variables.values()
                if v.causality == "output" and v.type == "Real"
                and (getattr(v.spec, "record_with", None) is None or (n, v.spec.record_with) in fed)]
    rec = chk.table(rec, "record")
    chk.keys(rec, {"variables"}, "record")
    names = rec.get("variables", [])
    if not isinstance(names, list) or not names:
        chk.fail("record.variables", "must be a non-empty list of 'instance.variable'")
    return [_parse_ref(chk, name, f"record.variables[{i}]", instances) for i, name in enumerate(names)]


MAX_DEPTH = 64  # arrays and tables inside each other: a scenario needs a handful
MAX_STEPS = 1e8  # communication steps of a run: each is a row of results (~1 kB) kept in memory


def _read(path):
    if not path.is_file():
        raise InputError(f"{path}: scenario file not found")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as error:
        raise InputError(f"{path}: not valid TOML: {error}") from None
    except RecursionError:  # tomllib parses nested arrays and inline tables recursively
        raise InputError(f"{path}: nested deeper than the TOML reader can follow (arrays or inline tables inside "
                         f"each other); a scenario may nest at most {MAX_DEPTH} levels") from None
    where = _too_deep(data)
    if where is not None:
        raise InputError(f"{path}: {where}: nested deeper than {MAX_DEPTH} levels (arrays and tables inside each "
                         f"other), the most a scenario may nest")
    return data


def _too_deep(data):
    """The key path of the first value nested deeper than MAX_DEPTH, or None (iterative: any depth is safe)."""
    stack = [(data, "", 0)]
    while stack:
        value, key, depth = stack.pop()
        if depth > MAX_DEPTH:
            return key or "(top level)"
        if isinstance(value, dict):
            stack.extend((v, f"{key}.{_key(k)}" if key else _key(k), depth + 1) for k, v in value.items())
        elif isinstance(value, list):
            stack.extend((v, f"{key}[{i}]", depth + 1) for i, v in enumerate(value))
    return None


def _key(name):
    """A TOML key as a scenario file writes it: bare if it can be, else quoted ("G,1")."""
    bare = name and name.isascii() and all(c.isalnum() or c in "_-" for c in name)
    return name if bare else json.dumps(name, ensure_ascii=False)


def _instance_names(chk, raw):
    """Instance names are identifiers: they become parts of variable names ("G1.p1"), results.csv's header
    fields and file names (fig4_pressures_G1.png), so no ',', '/', '.', space or empty name."""
    for name in raw:
        if not name.isidentifier():
            chk.fail(f"instances.{json.dumps(name, ensure_ascii=False)}",
                     "an instance name must be an identifier (letters, digits and _; not starting with a digit)")


def _short(x, digits=3):
    """A number as the messages write it: 4e9, 1e8, 2.5e8, 1e-9."""
    mantissa, _, exponent = f"{x:.{digits}g}".partition("e")
    return f"{mantissa}e{int(exponent)}" if exponent else mantissa


class StepLimitError(InputError):
    """More communication steps than load_scenario's max_steps: the command line's run takes --force."""


def _check_steps(chk, st, max_steps, step_given):
    n = (st.stop_time - st.start_time) / st.step
    if n > max_steps * (1 + 1e-9):  # not refused for the rounding of (stop - start) / step
        what = f"--step {_short(st.step, 6)}" if step_given else f"simulation.step = {_short(st.step, 6)}"
        raise StepLimitError(f"{chk.path}: {what} over {_short(st.stop_time - st.start_time, 6)} s is {_short(n)} "
                             f"steps, above the limit of {_short(max_steps)}")


def load_scenario(path: str | Path, step: float | None = None, stop_time: float | None = None,
                  algorithm: str | None = None, extrapolation: int | None = None, propagation: str | None = None,
                  max_steps: float = MAX_STEPS, **options) -> Scenario:
    """Read and check a scenario file; keyword arguments override its [simulation] settings. More than
    max_steps communication steps ((stop - start) / step) raise StepLimitError (math.inf: no limit)."""
    path = Path(path)
    chk = _Checker(path)
    data = _read(path)
    chk.keys(data, TOP_KEYS, "")
    sim = chk.table(data.get("simulation", {}), "simulation")
    settings = _settings(chk, sim, {"step": step, "stop_time": stop_time, "algorithm": algorithm,
                                    "extrapolation": extrapolation, "propagation": propagation, **options})
    _check_steps(chk, settings, max_steps, step is not None)
    raw = chk.table(data.get("instances", {}), "instances")
    if not raw:
        chk.fail("instances", "missing: a scenario needs at least one instance")
    _instance_names(chk, raw)
    instances = {name: _load_instance(chk, name, table, path.parent) for name, table in raw.items()}
    connections = _connections(chk, data.get("connections", []), instances)
    _joint_frames(chk, instances, connections)
    if settings.algorithm == "gauss-seidel" or "order" in sim:
        order = sim.get("order", list(instances))
        if not isinstance(order, list) or sorted(order) != sorted(instances):
            chk.fail("simulation.order", f"must list every instance once: {', '.join(instances)}")
        settings.order = order
    record = _record(chk, data.get("record", None), instances, connections)
    reference = chk.table(data.get("reference", {}), "reference")
    chk.keys(reference, REFERENCE_KEYS, "reference")
    if "rtol" in reference:
        chk.number(reference["rtol"], "reference.rtol", positive=True)
    scenario = Scenario(path, data.get("description", ""), instances, connections, settings, record, reference)
    for inst in instances.values():
        problem = instance_problem(scenario, inst)
        if problem:
            chk.fail(f"instances.{inst.name}.{problem[0]}", problem[1])
    return scenario


def required_fmus(scenario: Scenario) -> list[tuple[str, int | None]]:
    """(model, size) of every built-in FMU the scenario uses."""
    return sorted({(i.model, i.size) for i in scenario.instances.values() if i.model},
                  key=lambda x: (x[0], x[1] or 0))
