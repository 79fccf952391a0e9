"""Scenario files (TOML): instances of FMUs, their parameters, connections, algorithm, recording.

Everything is checked before anything is simulated; the first problem stops the load with one
InputError naming the file, the key and what is allowed.
"""
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from . import interfaces
from .errors import InputError
from .physics import kinematics as kin

ALGORITHMS = ("jacobi", "gauss-seidel", "iterative")
COUPLINGS = ("iqn-ils", "aitken")
PROPAGATIONS = ("feedthrough", "after-step")
SIMULATION_KEYS = {"stop_time", "step", "algorithm", "extrapolation", "order", "start_time", "propagation",
                   "coupling", "coupling_tolerance", "max_iterations", "adaptive", "error_tolerance",
                   "min_step", "max_step", "energy_correction"}
INSTANCE_KEYS = {"model", "fmu", "links", "channels", "parameters", "inputs", "description"}
TOP_KEYS = {"description", "simulation", "instances", "connections", "record", "reference", "study"}
REFERENCE_KEYS = {"rtol", "method"}


@dataclass
class Variable:
    """What the master needs to know of one FMU variable."""
    name: str
    causality: str
    unit: str
    type: str = "Real"
    depends: tuple = ()
    spec: object = None  # the interfaces.Var of a built-in model


@dataclass
class Instance:
    name: str
    model: str | None  # a built-in model, or None for an external FMU file
    size: int | None
    fmu_path: Path | None
    variables: dict
    parameters: dict = field(default_factory=dict)
    inputs: dict = field(default_factory=dict)

    @property
    def identifier(self):
        return interfaces.model_identifier(self.model, self.size) if self.model else self.fmu_path.stem

    def parameter(self, name):
        """The parameter value in force: the scenario's, else the FMU's default."""
        if name in self.parameters:
            return self.parameters[name]
        return self.variables[name].spec.start


@dataclass
class Connection:
    src: tuple  # (instance, variable)
    dst: tuple

    def __str__(self):
        return f"{self.src[0]}.{self.src[1]} -> {self.dst[0]}.{self.dst[1]}"


@dataclass
class Settings:
    stop_time: float = 4.0
    step: float = 1e-3
    algorithm: str = "gauss-seidel"
    extrapolation: int = 2
    order: list | None = None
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


@dataclass
class Scenario:
    path: Path
    description: str
    instances: dict
    connections: list
    settings: Settings
    record: list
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


def _builtin_variables(model, size):
    specs = interfaces.MODELS[model]["variables"](size)
    return {v.name: Variable(v.name, v.causality, v.unit, v.type, v.depends, v) for v in specs}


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


def _load_instance(chk, name, table, base):
    key = f"instances.{name}"
    chk.table(table, key)
    chk.keys(table, INSTANCE_KEYS, key)
    if ("model" in table) == ("fmu" in table):
        chk.fail(key, "give exactly one of 'model' (a built-in FMU) or 'fmu' (a path to an .fmu file)")
    if "model" in table:
        model = table["model"]
        if model not in interfaces.MODELS:
            chk.fail(f"{key}.model", f"unknown model {model!r}; allowed: {', '.join(interfaces.MODELS)}")
        size_key = interfaces.MODELS[model]["size_key"]
        for k in ("links", "channels"):
            if k in table and k != size_key:
                chk.fail(f"{key}.{k}", f"not a setting of model {model}")
        size = None
        if size_key:
            if size_key not in table:
                chk.fail(f"{key}.{size_key}", f"missing: model {model} needs the number of {size_key} (1 to 50)")
            size = chk.number(table[size_key], f"{key}.{size_key}", positive=True, integer=True)
            if size > 50:
                chk.fail(f"{key}.{size_key}", f"must be from 1 to 50, got {size}")
        inst = Instance(name, model, size, None, _builtin_variables(model, size))
    else:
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
        inst = Instance(name, None, None, fmu_path, variables)
    for section, causality in (("parameters", "parameter"), ("inputs", "input")):
        values = chk.table(table.get(section, {}), f"{key}.{section}")
        for pname, pvalue in values.items():
            for flat, value in _flatten(pname, pvalue).items():
                where = f"{key}.{section}.{flat}"
                var = inst.variables.get(flat)
                if var is None or var.causality != causality:
                    names = sorted({v.name.split("[")[0] for v in inst.variables.values() if v.causality == causality})
                    chk.fail(where, f"no {causality} of that name in {inst.identifier}; allowed: {', '.join(names)}")
                if var.spec is not None:
                    problem = var.spec.violation(value)
                elif var.type in ("Real", "Integer"):
                    problem = None if (isinstance(value, (int, float)) and not isinstance(value, bool)
                                       and math.isfinite(value)) else "a finite number"
                else:
                    problem = None
                if problem:
                    chk.fail(where, f"must be {problem}, got {value!r}")
                getattr(inst, section)[flat] = float(value) if var.type == "Real" else value
        if section == "parameters" and inst.model in ("ValveProgram", "JointTrajectory") and "table_t" in values:
            inst.parameters["table_n"] = len(values["table_t"])  # a table sets its own length
    check = interfaces.MODELS[inst.model].get("check") if inst.model else None
    if check:  # what the parameters must satisfy together
        in_force = {n: inst.parameter(n) for n, v in inst.variables.items() if v.causality == "parameter"}
        for pname, allowed in check(in_force)[:1]:
            chk.fail(f"{key}.parameters.{pname}", f"must be {allowed}, got {in_force[pname]!r}")
    return inst


def _parse_ref(chk, text, key, instances):
    if not isinstance(text, str) or "." not in text:
        chk.fail(key, f"must be 'instance.variable', got {text!r}")
    inst, var = text.split(".", 1)
    if inst not in instances:
        chk.fail(key, f"unknown instance {inst!r}; allowed: {', '.join(instances)}")
    if var not in instances[inst].variables:
        chk.fail(key, f"{instances[inst].identifier} has no variable {var!r}")
    return inst, var


def _check_volumes(chk, scenario):
    """Chamber volumes of every built-in cylinder positive at the initial configuration."""
    feeds = {c.dst: c.src for c in scenario.connections}
    for inst in scenario.instances.values():
        if inst.model != "HydraulicCylinder":
            continue
        src = feeds.get((inst.name, "q"))
        if src is None:
            q0 = inst.inputs.get("q", 0.0)
        else:
            mech = scenario.instances[src[0]]
            if mech.model != "Mechanism" or not src[1].startswith("q["):
                continue
            q0 = mech.parameter(f"q0[{src[1][2:-1]}]")
        p = inst.parameter
        vec = lambda n: tuple(p(f"{n}[{i}]") for i in (1, 2, 3))  # noqa: E731
        try:
            s, _ = kin.cylinder_kinematics(q0, vec("a"), vec("L"), vec("b"), p("d"), kin.rpy_matrix(vec("rpy")))
        except ValueError as error:
            chk.fail(f"instances.{inst.name}.parameters", f"{error} at the initial configuration")
        for label, vol in (("V1 + F1 s", p("V1") + p("F1") * s), ("V2 - F2 s", p("V2") - p("F2") * s)):
            if not vol > 0:
                chk.fail(f"instances.{inst.name}.parameters",
                         f"chamber volume {label} = {vol:.4g} m3 at the initial configuration (q = {q0:.4g} rad, "
                         f"s = {s:.4g} m); it must be positive")
        if p("end_stops") and not p("s_min") <= s <= p("s_max"):
            name = "s_max" if s > p("s_max") else "s_min"
            chk.fail(f"instances.{inst.name}.parameters.{name}",
                     f"the stroke [s_min, s_max] = [{p('s_min'):.4g}, {p('s_max'):.4g}] m must contain the initial "
                     f"extension s = {s:.4g} m (at q = {q0:.4g} rad)")
        if not p("p_tank") < p("p_supply"):
            chk.fail(f"instances.{inst.name}.parameters.p_tank", "must be below p_supply")


def load_scenario(path, step=None, stop_time=None, algorithm=None, extrapolation=None, propagation=None,
                  **options):
    """Read and check a scenario file; keyword arguments override its [simulation] settings."""
    path = Path(path)
    chk = _Checker(path)
    if not path.is_file():
        raise InputError(f"{path}: scenario file not found")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as error:
        raise InputError(f"{path}: not valid TOML: {error}") from None
    chk.keys(data, TOP_KEYS, "")
    sim = chk.table(data.get("simulation", {}), "simulation")
    chk.keys(sim, SIMULATION_KEYS, "simulation")
    settings = Settings()
    for key in ("stop_time", "step"):
        if key in sim:
            setattr(settings, key, float(chk.number(sim[key], f"simulation.{key}", positive=True)))
    if "start_time" in sim:
        settings.start_time = float(chk.number(sim["start_time"], "simulation.start_time"))
    if "algorithm" in sim:
        settings.algorithm = sim["algorithm"]
    if "extrapolation" in sim:
        settings.extrapolation = sim["extrapolation"]
    if "propagation" in sim:
        settings.propagation = sim["propagation"]
    for key in ("coupling_tolerance", "error_tolerance", "min_step", "max_step"):
        if key in sim:
            setattr(settings, key, float(chk.number(sim[key], f"simulation.{key}", positive=True)))
    if "max_iterations" in sim:
        settings.max_iterations = chk.number(sim["max_iterations"], "simulation.max_iterations", positive=True,
                                             integer=True)
    for key in ("adaptive", "energy_correction"):
        if key in sim:
            if not isinstance(sim[key], bool):
                chk.fail(f"simulation.{key}", f"must be true or false, got {sim[key]!r}")
            setattr(settings, key, sim[key])
    if "coupling" in sim:
        settings.coupling = sim["coupling"]
    unknown = set(options) - set(vars(Settings()))
    if unknown:
        raise TypeError(f"unknown settings {sorted(unknown)}")
    overrides = {"step": step, "stop_time": stop_time, "algorithm": algorithm, "extrapolation": extrapolation,
                 "propagation": propagation, **options}
    for key, value in overrides.items():
        if value is not None:
            setattr(settings, key, value)
    if settings.algorithm not in ALGORITHMS:
        chk.fail("simulation.algorithm", f"must be one of {', '.join(ALGORITHMS)}, got {settings.algorithm!r}")
    if settings.coupling not in COUPLINGS:
        chk.fail("simulation.coupling", f"must be one of {', '.join(COUPLINGS)}, got {settings.coupling!r}")
    if settings.min_step > settings.max_step:
        chk.fail("simulation.min_step", f"must not exceed simulation.max_step ({settings.max_step})")
    if settings.propagation not in PROPAGATIONS:
        chk.fail("simulation.propagation", f"must be one of {', '.join(PROPAGATIONS)}, got {settings.propagation!r}")
    if isinstance(settings.extrapolation, bool) or settings.extrapolation not in (0, 1, 2):
        chk.fail("simulation.extrapolation", f"must be 0, 1 or 2, got {settings.extrapolation!r}")
    for key in ("step", "stop_time"):
        value = getattr(settings, key)
        chk.number(value, f"simulation.{key}", positive=True)
    if settings.step > settings.stop_time - settings.start_time:
        chk.fail("simulation.step", f"must not exceed the simulated time, got {settings.step}")

    raw = chk.table(data.get("instances", {}), "instances")
    if not raw:
        chk.fail("instances", "missing: a scenario needs at least one instance")
    instances = {name: _load_instance(chk, name, table, path.parent) for name, table in raw.items()}

    conns = data.get("connections", [])
    if not isinstance(conns, list):
        chk.fail("connections", "must be a list of [\"from.output\", \"to.input\"] pairs")
    connections, fed = [], {}
    for i, pair in enumerate(conns):
        key = f"connections[{i}]"
        if not (isinstance(pair, list) and len(pair) == 2):
            chk.fail(key, f"must be a pair [\"from.output\", \"to.input\"], got {pair!r}")
        src, dst = _parse_ref(chk, pair[0], key, instances), _parse_ref(chk, pair[1], key, instances)
        sv, dv = instances[src[0]].variables[src[1]], instances[dst[0]].variables[dst[1]]
        if sv.causality != "output":
            chk.fail(key, f"{pair[0]} is a {sv.causality}, not an output")
        if dv.causality != "input":
            chk.fail(key, f"{pair[1]} is a {dv.causality}, not an input")
        if dst in fed:
            chk.fail(key, f"{pair[1]} is already connected by connections[{fed[dst]}]")
        if sv.unit != dv.unit:
            chk.fail(key, f"unit mismatch: {pair[0]} is in {sv.unit!r}, {pair[1]} in {dv.unit!r}")
        if dst in {(n, k) for n, inst in instances.items() for k in inst.inputs}:
            chk.fail(key, f"{pair[1]} has a fixed value in instances.{dst[0]}.inputs and a connection")
        fed[dst] = i
        connections.append(Connection(src, dst))
    for inst in instances.values():
        for var in inst.variables.values():
            if (var.causality == "input" and not getattr(var.spec, "optional", False) and (inst.name, var.name) not in fed
                    and var.name not in inst.inputs):
                chk.fail(f"instances.{inst.name}", f"input {var.name} is neither connected nor given in "
                                                   f"instances.{inst.name}.inputs")

    if settings.algorithm == "gauss-seidel" or "order" in sim:
        order = sim.get("order", list(instances))
        if not isinstance(order, list) or sorted(order) != sorted(instances):
            chk.fail("simulation.order", f"must list every instance once: {', '.join(instances)}")
        settings.order = order

    rec = data.get("record", None)
    if rec is None:
        record = [(n, v.name) for n, inst in instances.items() for v in inst.variables.values()
                  if v.causality == "output" and v.type == "Real"]
    else:
        rec = chk.table(rec, "record")
        chk.keys(rec, {"variables"}, "record")
        names = rec.get("variables", [])
        if not isinstance(names, list) or not names:
            chk.fail("record.variables", "must be a non-empty list of 'instance.variable'")
        record = [_parse_ref(chk, name, f"record.variables[{i}]", instances) for i, name in enumerate(names)]

    reference = chk.table(data.get("reference", {}), "reference")
    chk.keys(reference, REFERENCE_KEYS, "reference")
    if "rtol" in reference:
        chk.number(reference["rtol"], "reference.rtol", positive=True)

    scenario = Scenario(path, data.get("description", ""), instances, connections, settings, record, reference)
    _check_volumes(chk, scenario)
    return scenario


def required_fmus(scenario):
    """(model, size) of every built-in FMU the scenario uses."""
    return sorted({(i.model, i.size) for i in scenario.instances.values() if i.model},
                  key=lambda x: (x[0], x[1] or 0))
