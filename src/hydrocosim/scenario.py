"""Scenario files (TOML): instances of FMUs, their parameters, connections, algorithm, recording.

Everything is checked before anything is simulated; the first problem stops the load with one
InputError naming the file, the key and what is allowed. The checks of a built-in model's parameters
are the model's own (hydrocosim.models), the ones its FMU makes in any host.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path

from . import plugins
from .errors import InputError
from .models import MODELS, TABLE_SIZE
from .models import cylinder as cylinder_model

COUPLINGS = ("iqn-ils", "aitken")
PROPAGATIONS = ("feedthrough", "after-step")
STIFFNESS_CHECKS = ("warn", "off")
PLAN_SETTINGS = ("step", "algorithm", "extrapolation", "propagation", "adaptive")  # what stiffness_accepted is for
INSTANCE_KEYS = {"model", "fmu", "links", "channels", "parameters", "inputs", "description"}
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
        elif key == "max_iterations":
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
    if st.step > st.stop_time - st.start_time:
        chk.fail("simulation.step", f"must not exceed the simulated time, got {st.step}")


# -- [instances] -------------------------------------------------------------------------------------

def _builtin_variables(model, size):
    return {v.name: Variable(v.name, v.causality, v.unit, v.type, v.depends, v) for v in MODELS[model].declare(size)}


def _fmu_variables(path):
    from fmpy import read_model_description
    md = read_model_description(str(path))
    index = {i + 1: v.name for i, v in enumerate(md.modelVariables)}
    deps = {u.variable.name: tuple(d.name for d in (u.dependencies or [])) for u in md.outputs}
    out = {}
    for v in md.modelVariables:
        out[v.name] = Variable(v.name, v.causality, v.unit or (v.declaredType.unit if v.declaredType else "") or "",
                               v.type, deps.get(v.name, tuple(index.values())))
    return out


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
    return Instance(name, model, size, None, _builtin_variables(model, size))


def _file_instance(chk, name, table, key, base):
    path = table["fmu"]
    if not isinstance(path, str):
        chk.fail(f"{key}.fmu", f"must be a path string, got {path!r}")
    fmu_path = (base / path).resolve()
    if not fmu_path.is_file():
        chk.fail(f"{key}.fmu", f"FMU file not found: {fmu_path}")
    try:
        variables = _fmu_variables(fmu_path)
    except Exception as error:  # fmpy raises many kinds for a broken archive
        chk.fail(f"{key}.fmu", f"not a readable FMU ({error})")
    return Instance(name, None, None, fmu_path, variables)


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
    inst = _builtin_instance(chk, name, table, key) if "model" in table else _file_instance(chk, name, table, key, base)
    _values(chk, inst, table, key, "parameters", "parameter")
    _values(chk, inst, table, key, "inputs", "input")
    return inst


JOINT_FRAME = ("L", "rpy")  # a cylinder's joint origin and axis rotation: its joint's, in the Mechanism


def _joint_frames(chk, instances, connections):
    """Each cylinder on a Mechanism's joint k has that joint's frame: its L and rpy are the Mechanism's
    L[k,1..3] and rpy[k,1..3], taken from it where the scenario leaves them out, refused where they differ."""
    feeds = {c.dst: c.src for c in connections}
    for inst in instances.values():
        src = feeds.get((inst.name, "q"))
        arm = instances[src[0]] if src else None
        if inst.model != "HydraulicCylinder" or arm is None or arm.model != "Mechanism" or not src[1].startswith("q["):
            continue
        k = src[1][2:-1]
        for name in JOINT_FRAME:
            joint = [float(arm.parameter(f"{name}[{k},{j}]")) for j in (1, 2, 3)]
            given = [inst.parameters.get(f"{name}[{j}]") for j in (1, 2, 3)]
            if all(v is None for v in given):
                inst.parameters.update({f"{name}[{j}]": joint[j - 1] for j in (1, 2, 3)})
                continue
            mine = [float(inst.parameter(f"{name}[{j}]")) for j in (1, 2, 3)]
            if any(abs(a - b) > 1e-12 * max(1.0, abs(b)) for a, b in zip(mine, joint)):
                chk.fail(f"instances.{inst.name}.parameters.{name}",
                         f"{inst.name}.{name} = {mine} differs from {arm.name}.{name}[{k},1..3] = {joint} of the joint "
                         f"{inst.name} drives ({src[0]}.{src[1]}); give the same values or leave {name} out (then "
                         f"it is taken from {arm.name})")


def initial_joint_angle(scenario, inst):
    """q of a cylinder at the start: its fixed input, its start value, or the q0 of the joint it is on
    (None when it comes from something else)."""
    src = {c.dst: c.src for c in scenario.connections}.get((inst.name, "q"))
    if src is None:
        return inst.inputs.get("q", inst.variables["q"].spec.start)
    mech = scenario.instances[src[0]]
    if mech.model != "Mechanism" or not src[1].startswith("q["):
        return None
    return mech.parameter(f"q0[{src[1][2:-1]}]")


def instance_problem(scenario, inst):
    """(key, message) of the first thing a built-in instance's FMU would refuse at its start (its parameters
    together, the configuration at its initial joint angle), or None: the checks of the model itself."""
    if not inst.model:
        return None
    values = inst.values()
    for pname, allowed in MODELS[inst.model].check(values)[:1]:
        return f"parameters.{pname}", f"must be {allowed}, got {values[pname]!r}"
    if inst.model == "HydraulicCylinder":
        q0 = initial_joint_angle(scenario, inst)
        problem = cylinder_model.configuration_problem(values, q0, initial=True) if q0 is not None else None
        if problem:
            return f"parameters{'.' + problem[0] if problem[0] else ''}", f"{problem[1]} at the initial configuration"
    return None


# -- connections, order, record ------------------------------------------------------------------------

def _parse_ref(chk, text, key, instances):
    if not isinstance(text, str) or "." not in text:
        chk.fail(key, f"must be 'instance.variable', got {text!r}")
    inst, var = text.split(".", 1)
    if inst not in instances:
        chk.fail(key, f"unknown instance {inst!r}; allowed: {', '.join(instances)}")
    if var not in instances[inst].variables:
        chk.fail(key, f"{instances[inst].identifier} has no variable {var!r}")
    return inst, var


def _connections(chk, conns, instances):
    if not isinstance(conns, list):
        chk.fail("connections", "must be a list of [\"from.output\", \"to.input\"] pairs")
    fixed = {(n, k) for n, inst in instances.items() for k in inst.inputs}
    connections, fed = [], {}
    for i, pair in enumerate(conns):
        key = f"connections[{i}]"
        if not (isinstance(pair, list) and len(pair) == 2):
            chk.fail(key, f"must be a pair [\"from.output\", \"to.input\"], got {pair!r}")
        src, dst = _parse_ref(chk, pair[0], key, instances), _parse_ref(chk, pair[1], key, instances)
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
        fed[dst] = i
        connections.append(Connection(src, dst))
    for inst in instances.values():
        for var in inst.variables.values():
            if (var.causality == "input" and not getattr(var.spec, "optional", False)
                    and (inst.name, var.name) not in fed and var.name not in inst.inputs):
                chk.fail(f"instances.{inst.name}", f"input {var.name} is neither connected nor given in "
                                                   f"instances.{inst.name}.inputs")
    return connections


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


def _read(path):
    if not path.is_file():
        raise InputError(f"{path}: scenario file not found")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as error:
        raise InputError(f"{path}: not valid TOML: {error}") from None


def load_scenario(path: str | Path, step: float | None = None, stop_time: float | None = None,
                  algorithm: str | None = None, extrapolation: int | None = None, propagation: str | None = None,
                  **options) -> Scenario:
    """Read and check a scenario file; keyword arguments override its [simulation] settings."""
    path = Path(path)
    chk = _Checker(path)
    data = _read(path)
    chk.keys(data, TOP_KEYS, "")
    sim = chk.table(data.get("simulation", {}), "simulation")
    settings = _settings(chk, sim, {"step": step, "stop_time": stop_time, "algorithm": algorithm,
                                    "extrapolation": extrapolation, "propagation": propagation, **options})
    raw = chk.table(data.get("instances", {}), "instances")
    if not raw:
        chk.fail("instances", "missing: a scenario needs at least one instance")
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
