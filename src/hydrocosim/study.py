"""A parameter study declared in a scenario's [study] table: the cases (a grid or seeded random
samples over instance parameters) and the named metrics computed from each run.

    [study]
    method = "grid"                  # or "random" (then samples = N, seed = S)
    [study.parameters]
    "G1.p_supply" = { values = [1.2e6, 1.5e6] }             # grid: these values
    "program.U" = { range = [5e-7, 1.5e-6], count = 3 }     # grid: evenly spaced (log = true: geometric)
    "G1.E" = { distribution = "uniform", low = 1e9, high = 1.5e9 }         # random
    "arm.m[1]" = { distribution = "normal", mean = 6.0, std = 0.3 }        # random
    "G2.V1" = { distribution = "log-uniform", low = 6e-5, high = 1e-4 }    # random
    [study.metrics]
    dq1_final = { variable = "arm.q[1]", reduce = "change" }   # final minus initial
    p1_peak = { variable = "G1.p1", reduce = "max" }           # max, min, final, initial, mean
    q2_at_1s = { variable = "arm.q[2]", at = 1.0 }
    settle = { variable = "arm.q[1]", reduce = "settling_time", band = 0.02 }
"""
import copy
import itertools
import math
import tomllib
from dataclasses import dataclass, field

import numpy as np

from .errors import InputError
from .scenario import instance_problem

METHODS = ("grid", "random")
DISTRIBUTIONS = ("uniform", "normal", "log-uniform")
REDUCTIONS = ("max", "min", "final", "initial", "mean", "change", "settling_time")


@dataclass
class Study:
    method: str
    parameters: list  # [(instance, parameter)] in declaration order
    cases: list  # [{(instance, parameter): value}]
    metrics: dict  # name -> {"variable", "reduce" | "at", "band"}
    seed: int | None = None
    specs: dict = field(default_factory=dict)
    units: dict = field(default_factory=dict)  # parameter label or metric name -> unit ("" when none)

    def label(self, key):
        return f"{key[0]}.{key[1]}"


def _fail(path, key, message):
    raise InputError(f"{path}: {key}: {message}")


def _number(path, key, value):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        _fail(path, key, f"must be a finite number, got {value!r}")
    return float(value)


def load_study(scenario):
    """The [study] table of the scenario's file, checked against its instances and records."""
    path = scenario.path
    data = tomllib.loads(path.read_text(encoding="utf-8")).get("study")
    if data is None:
        _fail(path, "study", "missing: a sweep needs a [study] table (see docs/studies.md)")
    if not isinstance(data, dict):
        _fail(path, "study", "must be a table")
    unknown = set(data) - {"method", "samples", "seed", "parameters", "metrics"}
    if unknown:
        _fail(path, f"study.{sorted(unknown)[0]}", "unknown key; allowed: method, samples, seed, parameters, metrics")
    method = data.get("method", "grid")
    if method not in METHODS:
        _fail(path, "study.method", f"must be one of {', '.join(METHODS)}, got {method!r}")
    params = data.get("parameters")
    if not isinstance(params, dict) or not params:
        _fail(path, "study.parameters", "must be a table with at least one parameter")
    keys, axes, specs = [], [], {}
    for label, spec in params.items():
        where = f"study.parameters.{label!r}"
        inst_name, _, pname = label.partition(".")
        inst = scenario.instances.get(inst_name)
        if inst is None:
            _fail(path, where, f"unknown instance {inst_name!r}; allowed: {', '.join(scenario.instances)}")
        var = inst.variables.get(pname)
        if var is None or var.causality != "parameter":
            _fail(path, where, f"{inst.identifier} has no parameter {pname!r}")
        if var.type != "Real":
            _fail(path, where, "only Real parameters can be swept")
        if not isinstance(spec, dict):
            _fail(path, where, "must be a table such as { values = [...] } or { distribution = ... }")
        keys.append((inst_name, pname))
        specs[(inst_name, pname)] = spec
        axes.append(_grid_axis(path, where, spec) if method == "grid" else _distribution(path, where, spec))
    if method == "grid":
        if "samples" in data or "seed" in data:
            _fail(path, "study.samples" if "samples" in data else "study.seed", "only with method = \"random\"")
        cases = [dict(zip(keys, combo)) for combo in itertools.product(*axes)]
        seed = None
    else:
        samples = data.get("samples")
        if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
            _fail(path, "study.samples", f"must be a positive integer, got {samples!r}")
        seed = data.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            _fail(path, "study.seed", f"must be a non-negative integer, got {seed!r}")
        rng = np.random.default_rng(seed)
        columns = [draw(rng, samples) for draw in axes]
        cases = [dict(zip(keys, (float(c[i]) for c in columns))) for i in range(samples)]
    metrics = _metrics(path, data.get("metrics"), scenario)
    units = {f"{i}.{p}": scenario.instances[i].variables[p].unit for i, p in keys}
    units.update({name: metric_unit(scenario, spec) for name, spec in metrics.items()})
    return Study(method, keys, cases, metrics, seed, specs, units)


def _grid_axis(path, where, spec):
    if "values" in spec:
        if set(spec) != {"values"}:
            _fail(path, where, "give either values = [...] or range = [low, high] with count")
        values = spec["values"]
        if not isinstance(values, list) or not values:
            _fail(path, f"{where}.values", "must be a non-empty list of numbers")
        return [_number(path, f"{where}.values", v) for v in values]
    if set(spec) - {"range", "count", "log"} or "range" not in spec:
        _fail(path, where, "a grid parameter needs values = [...] or range = [low, high], count = N")
    rng = spec["range"]
    if not isinstance(rng, list) or len(rng) != 2:
        _fail(path, f"{where}.range", "must be [low, high]")
    low, high = (_number(path, f"{where}.range", v) for v in rng)
    if not low < high:
        _fail(path, f"{where}.range", f"is empty: low {low:g} must be below high {high:g}")
    count = spec.get("count")
    if isinstance(count, bool) or not isinstance(count, int) or count < 2:
        _fail(path, f"{where}.count", f"must be an integer >= 2, got {count!r}")
    if spec.get("log", False):
        if low <= 0:
            _fail(path, f"{where}.range", "must be positive for log = true")
        return [float(v) for v in np.geomspace(low, high, count)]
    return [float(v) for v in np.linspace(low, high, count)]


def _distribution(path, where, spec):
    kind = spec.get("distribution")
    if kind not in DISTRIBUTIONS:
        _fail(path, f"{where}.distribution", f"must be one of {', '.join(DISTRIBUTIONS)}, got {kind!r}")
    needs = {"uniform": ("low", "high"), "log-uniform": ("low", "high"), "normal": ("mean", "std")}[kind]
    extra = set(spec) - set(needs) - {"distribution"}
    if extra:
        _fail(path, f"{where}.{sorted(extra)[0]}",
              f"unknown key for a {kind} distribution; it takes {', '.join(needs)}")
    for n in needs:
        if n not in spec:
            _fail(path, f"{where}.{n}", f"missing: a {kind} distribution needs {' and '.join(needs)}")
    a, b = (_number(path, f"{where}.{n}", spec[n]) for n in needs)
    if kind == "normal":
        if not b > 0:
            _fail(path, f"{where}.std", "must be positive")
        return lambda rng, n: rng.normal(a, b, n)
    if not a < b:
        _fail(path, f"{where}.low", f"is an empty range: low {a:g} must be below high {b:g}")
    if kind == "log-uniform":
        if not a > 0:
            _fail(path, f"{where}.low", "must be positive for a log-uniform distribution")
        return lambda rng, n: np.exp(rng.uniform(math.log(a), math.log(b), n))
    return lambda rng, n: rng.uniform(a, b, n)


def _metrics(path, table, scenario):
    if not isinstance(table, dict) or not table:
        _fail(path, "study.metrics", "must be a table with at least one metric")
    recorded = {f"{i}.{v}" for i, v in scenario.record}
    out = {}
    for name, spec in table.items():
        where = f"study.metrics.{name}"
        if not isinstance(spec, dict) or "variable" not in spec:
            _fail(path, where, "must be a table with variable = \"instance.variable\"")
        extra = set(spec) - {"variable", "reduce", "at", "band"}
        if extra:
            _fail(path, f"{where}.{sorted(extra)[0]}", "unknown key; allowed: variable, reduce, at, band")
        if not isinstance(spec["variable"], str) or spec["variable"] not in recorded:
            _fail(path, f"{where}.variable", _not_readable(scenario, spec["variable"]))
        if ("reduce" in spec) == ("at" in spec):
            _fail(path, where, "give exactly one of reduce = ... or at = <time>")
        if "reduce" in spec and spec["reduce"] not in REDUCTIONS:
            _fail(path, f"{where}.reduce", f"must be one of {', '.join(REDUCTIONS)}, got {spec['reduce']!r}")
        if "at" in spec:
            t = _number(path, f"{where}.at", spec["at"])
            if not 0 <= t <= scenario.settings.stop_time:
                _fail(path, f"{where}.at", f"must be within the run, 0 to {scenario.settings.stop_time:g} s")
        if "band" in spec and not _number(path, f"{where}.band", spec["band"]) > 0:
            _fail(path, f"{where}.band", "must be positive")
        out[name] = {k: float(v) if k in ("at", "band") else v for k, v in spec.items()}
    return out


def _not_readable(scenario, ref):
    """Why a metric cannot read `ref`: no such instance, no such variable, or a variable not in [record]."""
    if not isinstance(ref, str) or "." not in ref:
        return f"must be 'instance.variable', got {ref!r}"
    inst_name, _, vname = ref.partition(".")
    inst = scenario.instances.get(inst_name)
    if inst is None:
        return f"{ref!r}: unknown instance {inst_name!r}; allowed: {', '.join(scenario.instances)}"
    if vname not in inst.variables:
        return f"{ref!r}: instance {inst_name} ({inst.identifier}) has no variable {vname!r}"
    return f"{ref!r} is not recorded by the scenario; add it to [record] variables"


def metric_unit(scenario, spec):
    """The unit of a metric: seconds for a settling time, else its variable's unit."""
    if spec.get("reduce") == "settling_time":
        return "s"
    inst_name, _, vname = spec["variable"].partition(".")
    return scenario.instances[inst_name].variables[vname].unit


def case_scenario(scenario, values):
    """A copy of the scenario with the case's parameter values; InputError names a value not allowed."""
    # the instances' variables are the FMUs' metadata, read only: shared, not copied (most of a copy's time)
    sc = copy.deepcopy(scenario, {id(inst.variables): inst.variables for inst in scenario.instances.values()})
    for (inst_name, pname), value in values.items():
        inst = sc.instances[inst_name]
        spec = inst.variables[pname].spec
        problem = spec.violation(value) if spec is not None else None
        if problem:
            raise InputError(f"{inst_name}.{pname} = {value:.6g}: must be {problem}")
        inst.parameters[pname] = float(value)
    for inst in sc.instances.values():  # what the FMU would refuse at its start, as the loader checks it
        problem = instance_problem(sc, inst)
        if problem:
            raise InputError(f"{inst.name}.{problem[0].removeprefix('parameters').lstrip('.') or 'parameters'}: "
                             f"{problem[1]}")
    return sc


def metric(results, spec):
    """One metric of a run: a reduction of a recorded variable, or its value at a time."""
    x, t = np.asarray(results[spec["variable"]]), np.asarray(results.time)
    if "at" in spec:
        return float(np.interp(spec["at"], t, x))
    kind = spec["reduce"]
    if kind == "settling_time":
        band = spec.get("band", 0.02) * max(abs(x[-1] - x[0]), 1e-300)
        outside = np.nonzero(np.abs(x - x[-1]) > band)[0]
        return float(t[outside[-1] + 1]) if len(outside) and outside[-1] + 1 < len(t) else float(t[0])
    return float({"max": np.max, "min": np.min, "final": lambda v: v[-1], "initial": lambda v: v[0],
                  "mean": np.mean, "change": lambda v: v[-1] - v[0]}[kind](x))
