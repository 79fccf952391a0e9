"""What every hydrocosim FMU shares: the Slave template (FMI call sequence, checked value references, the
parameter check, FMU state, the step's refusals) and TimeTable for the table programs.

A model declares its ModelSpec (hydrocosim_fmu_core.models) and fills in the hooks: derive (what follows
from the parameters), initial_state, compute_outputs (read lazily, when an input or the state changed) and
advance (one step); configuration_problem, if the model can be inconsistent at its start.
"""
import copy
import functools
import hashlib
import importlib
import math
import operator
import sys
import threading
import types
import weakref
from pathlib import Path
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Status

from hydrocosim_fmu_core.models import MODELS, TABLE_SIZE, UNITS

_CAUSALITY = {"parameter": Fmi2Causality.parameter, "input": Fmi2Causality.input,
              "output": Fmi2Causality.output}
_ZERO = {Real: 0.0, Integer: 0, Boolean: False, String: ""}
_CAST = {Real: float, Integer: int, Boolean: bool, String: str}  # as pythonfmu's own get_* convert


def instantiate(model_class, kwargs):
    """An instance of model_class for pythonfmu's entry script; drops the copies of the resources folder
    that every earlier fmi2Instantiate put on sys.path (pythonfmu inserts it each time)."""
    resources = kwargs.get("resources")
    if resources in sys.path:
        first = sys.path.index(resources)
        sys.path[first + 1:] = [p for p in sys.path[first + 1:] if p != resources]
    return model_class(**kwargs)


_CLASSES = {}  # (model, size) -> its class, made once per process


def model_class(model, size=None, load=importlib.import_module):
    """The FMU class of a registered model at its build-time size: the class named as the model in its module,
    hydrocosim_fmu_<its fmu_src file> (load imports that module), or a subclass named as its identifier
    (Mechanism3) with the size set."""
    key = (model, size)
    if key not in _CLASSES:
        spec = MODELS[model]
        cls = getattr(load(f"hydrocosim_fmu_{spec.script[:-len('.py')]}"), model)
        if size is not None:
            cls = type(spec.identifier(size), (cls,), {spec.size_attribute: size, "__module__": cls.__module__})
        _CLASSES[key] = cls
    return _CLASSES[key]


def entry_instance(entry, kwargs):
    """The instance of the model that <entry>.txt names with its size, the file beside pythonfmu's entry script
    in this instance's resources (not where the entry module was first imported from: that FMU may be gone)."""
    model, *size = (Path(kwargs["resources"]) / f"{entry}.txt").read_text().split()
    return instantiate(model_class(model, int(size[0]) if size else None), kwargs)


_ENTRY_CLASSES = {}  # entry script name -> pythonfmu's class of that FMU

HANDOFF = "hydrocosim_fmu_handoff"


def handoff():
    """Where the FMU's C layer (slave_calls.c) finds the instance pythonfmu has just made on this thread, to call
    its get_real, set_real and do_step itself: a thread-local in a module of its own, one per process whichever
    copy of this module (another FMU's resources) made the instance."""
    module = sys.modules.get(HANDOFF)
    if module is None:
        made = types.ModuleType(HANDOFF)
        made.local = threading.local()
        module = sys.modules.setdefault(HANDOFF, made)
    return module.local


def hold(namespace):
    """One reference more to an entry script's namespace, for the one pythonfmu's findClass releases at every
    fmi2Instantiate without having taken it (a borrowed reference decremented): without it the namespace is
    freed under the module after a few instantiations."""
    try:
        import ctypes
        ctypes.pythonapi.Py_IncRef(ctypes.py_object(namespace))
    except (ImportError, AttributeError, OSError):  # a Python without ctypes: keep it in a list instead
        _HELD.append(namespace)


_HELD = []


def entry_class(entry):
    """pythonfmu's Fmi2Slave class of the FMU whose entry script is <entry>.py, made once per process: its
    instances are the model's (entry_instance), and its state (de)serialization never raises."""
    if entry not in _ENTRY_CLASSES:
        class HydrocosimFMU(Fmi2Slave):
            do_step = None  # not abstract; __new__ returns the model's instance

            def __new__(cls, **kwargs):
                return entry_instance(entry, kwargs)

            _fmu_state_to_bytes = staticmethod(state_to_bytes)
            _fmu_state_from_bytes = staticmethod(state_from_bytes)
        _ENTRY_CLASSES[entry] = HydrocosimFMU
    return _ENTRY_CLASSES[entry]


def state_to_bytes(state):
    """fmi2SerializeFMUstate's bytes of an FMU state: the SHA-256 of pythonfmu's JSON of it, a space, the JSON (a
    changed byte that still parses, a key renamed, would restore part of the state); b"{}" for what is none."""
    try:
        data = Fmi2Slave._fmu_state_to_bytes(state)
    except BaseException:  # noqa: BLE001 - refused when it is restored: not an FMU state
        return b"{}"
    return hashlib.sha256(data).hexdigest().encode() + b" " + data


def state_from_bytes(data):
    """The FMU state of fmi2DeSerializeFMUstate's bytes; {} (refused by fmi2SetFMUstate) for bytes that are none or
    not as state_to_bytes wrote them."""
    try:
        digest, _, payload = bytes(data).partition(b" ")
        if hashlib.sha256(payload).hexdigest().encode() != digest:
            return {}
        return Fmi2Slave._fmu_state_from_bytes(payload)
    except BaseException:  # noqa: BLE001
        return {}


def _reader(kind):
    """fmi2Get<kind>: the values of a value-reference list, their output groups brought up to date first; in
    error, or where an output cannot be computed, the last good values (never NaN, never an exception)."""
    def get(self, vrs):
        try:
            found = self._checked.get((kind, False, tuple(vrs))) or self._check(vrs, kind, False)
            if found is None:
                return [_ZERO[kind]] * len(vrs)
            if self.error is None:
                self._bring_up_to_date(found[1])
            else:
                self.fail(self.time, f"in error since {self.error}: the values are the last good ones")
            if kind is Real:  # every Real value is a float (declare, setters, the models' own arithmetic)
                values = list(map(self.v.__getitem__, found[0]))
                return values if math.isfinite(sum(values)) else self._finite(found[0], values)
            cast, v = _CAST[kind], self.v
            return [cast(v[name]) for name in found[0]]
        except BaseException as error:  # noqa: BLE001 - nothing may leave an FMI entry point
            self.outputs_failed(f"get{kind.__name__}: {_describe(error)}")
            return self._last_values(vrs, kind)
    return get


def _writer(kind):
    """fmi2Set<kind>: the values written; before a non-finite Real is, every output brought up to date."""
    def set_values(self, vrs, values):
        try:
            found = self._checked.get((kind, True, tuple(vrs))) or self._check(vrs, kind, True)
            if found is None:
                return
            bad = kind is Real and not math.isfinite(sum(values))  # (a sum that overflows: the scan finds none)
            if bad:
                self.keep_outputs()
            self._write(found, values)
            if bad or self.nonfinite:
                self.scan_inputs()
        except BaseException as error:  # noqa: BLE001 - nothing may leave an FMI entry point
            self.enter_error(self.time, f"set{kind.__name__}: {_describe(error)}")
    return set_values


def _describe(error):
    """An exception as a message: what a host's log can say of it."""
    if isinstance(error, KeyboardInterrupt):
        return "interrupted (KeyboardInterrupt in the FMU's code)"
    return f"internal error: {type(error).__name__}: {error}"


def guarded(method):
    """An FMI entry point that no exception leaves: pythonfmu's binary ends the process on one. An exception puts
    the instance in error, with a logged message."""
    @functools.wraps(method)
    def call(self, *args):
        try:
            return method(self, *args)
        except BaseException as error:  # noqa: BLE001
            self.enter_error(self.time, f"{method.__name__}: {_describe(error)}")
            return False
    return call


class Slave(Fmi2Slave):
    """The FMI 2.0 life of a hydrocosim model. A call out of sequence, an unknown value reference, one of
    another type, an output set or a refused step logs an fmi2Error message and returns normally; the FMU's
    C layer (fmi2_functions.c) returns fmi2Error for it (pythonfmu alone would end the instance)."""
    spec = None  # the model's ModelSpec
    state_attributes = ("time", "initialized", "problems")  # what fmi2GetFMUstate saves beside the values
    output_groups = {}  # output name -> its group, computed together when one of them is read (default: all)
    fresh = ()  # the groups computed since the inputs or the state last changed
    terminated = False
    problems = ()  # the parameters' inconsistencies, found at fmi2ExitInitializationMode
    error = None  # since when and why the instance is in error (a refused step, outputs that cannot be computed):
    # every doStep refused at once until fmi2Reset or fmi2SetFMUstate to a state saved before it
    good = ()  # the outputs when they were last all good: what a read in error returns
    TIME_TOLERANCE = (1e-6, 1e-13)  # a doStep's time point: the last one plus its step, to 1e-6 step + 1e-13 t
    # what a host runs with nothing set: the paper's example, 4 s at 1 ms
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=4.0, step_size=1e-3)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._checked = {}  # (kind, setting, value references) -> what _check found for them
        size = getattr(self, self.spec.size_attribute) if self.spec.size_attribute else None
        self.declare(self.spec.variables(size))
        self.time = 0.0
        fallback = getattr(sys.modules.get("hydrocosim_fmu_core"), "fallback", None)
        if fallback:  # a compiled build whose compiled physics did not import: said once, by every instance
            self.log(f"{self.instance_name}: the compiled physics modules did not import ({fallback}): running the "
                     "pure Python ones", Fmi2Status.warning)
        handoff().instantiated = weakref.ref(self)  # for the FMU's C layer

    # -- the hooks of a model ------------------------------------------------------------------------
    def derive(self):
        """What follows from the parameters; again after a restored FMU state."""

    def initial_state(self):
        """The state from the parameters (also in initialization mode, for the outputs there)."""
        self.derive()

    def compute_outputs(self):
        """Every output from the inputs and the state."""

    def compute_group(self, group):
        """The outputs of one group (output_groups); by default there is one, all of them."""
        self.compute_outputs()

    def snapshot(self):
        """When the outputs are due again (an input or the state changed): what they are computed at."""

    def advance(self, current_time, step_size):
        """The state over one communication step; returns None, or the cause if it cannot be taken (then the
        state is left as it was)."""
        return None

    def configuration_problem(self):
        """Why the model cannot start from its inputs and state, or None (checked after the parameters)."""
        return None

    # -- the template ----------------------------------------------------------------------------------
    def start(self):
        """fmi2ExitInitializationMode: the parameters checked (then every step is refused while they are
        inconsistent), the state from them, the configuration checked."""
        self.problems = [f"parameter {name} must be {allowed}" for name, allowed in self.spec.check(self.v)]
        self.initial_state()
        if self.problems:
            self.enter_error(self.time, "; ".join(self.problems))
            return
        cause = self.configuration_problem()
        if cause:
            self.enter_error(self.time, f"inconsistent initial configuration: {cause}")

    def do_step(self, current_time, step_size):
        if self.error is not None:
            return self.fail(current_time, f"doStep refused: the instance is in error since {self.error} "
                                           "(fmi2Reset, or fmi2SetFMUstate to a state saved before it)")
        try:
            refusal = (self.step_refusal(current_time, step_size) or self.nonfinite_inputs()
                       or self.advance(current_time, step_size))
        except BaseException as error:  # noqa: BLE001 - nothing may leave an FMI entry point
            refusal = _describe(error)
        if refusal:
            return self.enter_error(current_time, refusal)
        self.time = current_time + step_size
        self.dirty = True
        return True

    def step_refusal(self, current_time, step_size):
        """Why a doStep cannot be taken now (the instance's state, its parameters, the time point, the step size),
        or None."""
        if not self.initialized:
            return "doStep before initialization (fmi2ExitInitializationMode has not been called)"
        if self.terminated:
            return "doStep after fmi2Terminate"
        if self.problems:
            return "; ".join(self.problems)
        if not (math.isfinite(step_size) and step_size > 0.0):
            return f"the communication step {step_size!r} is not a positive finite number"
        expected, (of_step, of_time) = self.time, self.TIME_TOLERANCE
        if not abs(current_time - expected) <= of_step * step_size + of_time * abs(expected):
            return (f"the communication point {current_time:.15g} s is not the last one plus its step, "
                    f"{expected:.15g} s (to {of_step:g} of the step)")
        return None

    def nonfinite_inputs(self):
        """The refusal for inputs that are not finite, or None."""
        if not self.nonfinite:
            return None
        return f"input {', '.join(n for n in self.input_names if n in self.nonfinite)} is not finite"

    def scan_inputs(self):
        """self.nonfinite from the input values (kept up to date by every set, so that a step need not scan)."""
        self.nonfinite = {name for name in self.input_names if not math.isfinite(self.v[name])}

    def fail(self, time, cause):
        """Log an error naming instance, time and cause; the call is refused (fmi2Error)."""
        self.log(f"{self.instance_name}: t = {time:.9g} s: {cause}", Fmi2Status.error)
        return False

    def enter_error(self, time, cause):
        """The instance in error from now on (fail, and every doStep refused until a reset or a restored state)."""
        if self.error is None:
            self.error = f"t = {time:.9g} s ({cause})"
        return self.fail(time, cause)

    def outputs_failed(self, cause):
        """Outputs that cannot be computed: the last good ones back, and the instance in error."""
        for name, value in zip(self.output_names, self.good):
            self.v[name] = value
        self.fresh, self.dirty = list(dict.fromkeys(self.group_of.values())), False
        self.enter_error(self.time, f"the outputs cannot be computed: {cause}")

    def _finite(self, names, values):
        """values, read in error's way where an output among them is not finite (a non-finite input, as set,
        stays)."""
        bad = [n for n, x in zip(names, values) if not math.isfinite(x) and n not in self.nonfinite]
        if not bad:
            return values
        self.outputs_failed(f"{', '.join(bad[:3])} not finite")
        return [x if math.isfinite(x) else 0.0 for x in map(self.v.__getitem__, names)]

    def _last_values(self, vrs, kind):
        """The values of vrs as they stand (0 for what is not a variable of kind), finite, without raising."""
        out = []
        for vr in vrs:
            var = self.vars.get(vr)
            value = self.v.get(var.name, _ZERO[kind]) if isinstance(var, kind) else _ZERO[kind]
            out.append(value if kind is not Real or math.isfinite(value) else 0.0)
        return out

    # -- variables -------------------------------------------------------------------------------------
    def declare(self, variables):
        """Register the variables with pythonfmu; their values live in self.v by name."""
        self.v = {var.name: float(var.start) if var.type == "Real" else var.start for var in variables}
        self.specs = variables
        self.dirty = True
        self.initialized = False
        self.written = {}  # inputs set since the last step
        self.input_names = [var.name for var in variables if var.causality == "input"]
        self.output_names = [var.name for var in variables if var.causality == "output"]
        self._output_values = (operator.itemgetter(*self.output_names) if len(self.output_names) > 1 else
                               lambda v: tuple(v[n] for n in self.output_names))
        self.good = self._output_values(self.v)
        self.scan_inputs()
        self.fixed = {var.name for var in variables if var.causality == "parameter"}
        self.group_of = {var.name: self.output_groups.get(var.name, "all") for var in variables
                         if var.causality == "output"}
        for var in variables:
            kind = Integer if var.type == "Integer" else Real
            kwargs = dict(causality=_CAUSALITY[var.causality], description=var.description)
            if var.causality == "output":
                kwargs.update(variability=Fmi2Variability.continuous, getter=self._output_getter(var.name),
                              setter=None)
            else:
                fixed = var.causality == "parameter"
                kwargs.update(variability=Fmi2Variability.fixed if fixed else Fmi2Variability.continuous,
                              getter=self._getter(var.name), setter=self._setter(var.name, fixed))
            self.register_variable(kind(var.name, **kwargs))
        self.vars_setter = {var.name: var.setter for var in self.vars.values() if var.setter is not None}

    def _getter(self, name):
        return lambda: self.v[name]

    def _setter(self, name, fixed):
        def set_value(value):
            if fixed and self.initialized:  # FMI 2.0: a fixed parameter cannot change after initialization
                self.fail(self.time, f"parameter {name} is fixed after initialization; {value!r} is ignored")
                return
            if isinstance(value, float) and not math.isfinite(value):
                self.keep_outputs()
            self.v[name] = value
            self.written[name] = True
            self.dirty = True
            self.scan_inputs()
        return set_value

    def _output_getter(self, name):
        group = self.output_groups.get(name, "all")

        def get_value():
            self._bring_up_to_date((group,))
            return self.v[name]
        return get_value

    def keep_outputs(self):
        """Before a non-finite input is written: every output group brought up to date at the last finite
        inputs, so that the values read while the input stays non-finite are those (never NaN)."""
        if self.initialized and not self.terminated and not self.nonfinite:
            self._bring_up_to_date(tuple(dict.fromkeys(self.group_of.values())))

    def vector(self, prefix, n=3):
        """(x[1], ..., x[n]) for prefix "x", or (x[k,1], ..., x[k,n]) for prefix "x[k,"."""
        form = "{}{}]" if prefix.endswith(",") else "{}[{}]"
        return tuple(float(self.v[form.format(prefix, i)]) for i in range(1, n + 1))

    # -- FMU state -------------------------------------------------------------------------------------
    @guarded
    def _get_fmu_state(self):
        """Everything a step depends on: all variable values, the error and the state_attributes (deep copies)."""
        names = ("error", *self.state_attributes)
        return {"values": dict(self.v), "state": copy.deepcopy({name: getattr(self, name) for name in names})}

    @guarded
    def _set_fmu_state(self, state):
        """Restore a _get_fmu_state() result, also after a JSON round trip (tuples come back as lists)."""
        if not (isinstance(state, dict) and isinstance(state.get("values"), dict) and
                set(state["values"]) == set(self.v) and isinstance(state.get("state"), dict) and
                set(state["state"]) == {"error", *self.state_attributes}):
            return self.enter_error(self.time, "fmi2SetFMUstate: not an FMU state of this FMU; nothing restored")
        self.v = dict(state["values"])
        self.error = None
        for name, value in copy.deepcopy(state["state"]).items():
            setattr(self, name, value)
        self.good = self._output_values(self.v)
        self.scan_inputs()
        if self.initialized:
            self.derive()
        self.dirty = True

    _fmu_state_to_bytes = staticmethod(state_to_bytes)
    _fmu_state_from_bytes = staticmethod(state_from_bytes)

    # -- the FMI call sequence -------------------------------------------------------------------------
    def _in_sequence(self, call):
        """True before initialization; after it the call is refused (False)."""
        if not (self.initialized or self.terminated):
            return True
        return self.fail(self.time, f"{call} after initialization (fmi2Reset returns to before it)")

    @guarded
    def setup_experiment(self, start_time, *args):
        if self._in_sequence("fmi2SetupExperiment"):
            self.time = float(start_time)
            self.dirty = True

    @guarded
    def enter_initialization_mode(self):
        self._in_sequence("fmi2EnterInitializationMode")

    @guarded
    def exit_initialization_mode(self):
        if self._in_sequence("fmi2ExitInitializationMode"):
            self.start()
            self.initialized = True

    @guarded
    def terminate(self):
        self.terminated = True

    # -- checked value references ----------------------------------------------------------------------
    def _refusal(self, vrs, kind, setting):
        for vr in vrs:
            var = self.vars.get(vr)
            if var is None:
                return f"value reference {vr} is not a variable of this FMU (0 to {len(self.vars) - 1})"
            if not isinstance(var, kind):
                return f"value reference {vr} ({var.name}) is of type {type(var).__name__}, not {kind.__name__}"
            if setting and var.setter is None:
                return f"value reference {vr} ({var.name}) is an output and cannot be set"
        return None

    def _check(self, vrs, kind, setting):
        """(names, output groups read, whether a fixed parameter is among them, {name: True} to mark them
        written) of a value-reference list not seen before, kept in self._checked; None if refused."""
        refusal = self._refusal(vrs, kind, setting)
        if refusal:
            self.fail(self.time, f"{refusal}; nothing set" if setting else refusal)
            return None
        if len(self._checked) > 256:  # a host asking for ever new lists: keep it bounded
            self._checked.clear()
        names = [self.vars[vr].name for vr in vrs]
        groups = tuple(dict.fromkeys(self.group_of[n] for n in names if n in self.group_of))
        found = (names, groups, not self.fixed.isdisjoint(names), dict.fromkeys(names, True))
        self._checked[(kind, setting, tuple(vrs))] = found
        return found

    def _bring_up_to_date(self, groups):
        """The output groups brought up to date where due; with a non-finite input the outputs keep their values
        at the last finite inputs (never NaN; doStep refuses)."""
        if self.dirty:
            if self.nonfinite:
                return
            self.good = self._output_values(self.v)  # the outputs as last computed, all good
            if not self.initialized:  # initialization mode: the state follows the parameters
                self.initial_state()
            self.snapshot()
            self.fresh = []
            self.dirty = False
        fresh = self.fresh
        for group in groups:
            if group not in fresh:
                self.compute_group(group)
                fresh.append(group)

    def _write(self, found, values):
        """The values written to the checked variables (a fixed parameter after initialization refused)."""
        names, _, fixed, written = found
        if fixed and self.initialized:  # FMI 2.0: a fixed parameter cannot change after initialization
            for name, value in zip(names, values):
                self.vars_setter[name](value)
            return
        self.v.update(zip(names, values))
        self.written.update(written)
        self.dirty = True

    get_real, get_integer, get_boolean, get_string = (_reader(kind) for kind in (Real, Integer, Boolean, String))
    set_real, set_integer, set_boolean, set_string = (_writer(kind) for kind in (Real, Integer, Boolean, String))

    # -- modelDescription.xml --------------------------------------------------------------------------
    def to_xml(self, model_options=None):
        """pythonfmu's modelDescription plus units, output dependencies and InitialUnknowns."""
        root = Fmi2Slave.to_xml(self, model_options or {})
        units = Element("UnitDefinitions")
        for name in sorted({var.unit for var in self.specs}):
            unit = SubElement(units, "Unit", {"name": name})
            SubElement(unit, "BaseUnit", {k: str(e) for k, e in UNITS[name].items()})
        root.insert(list(root).index(root.find("CoSimulation")) + 1, units)
        index = {}
        for i, (node, var) in enumerate(zip(root.find("ModelVariables"), self.specs)):
            index[var.name] = i + 1
            if var.type == "Real":
                node.find("Real").set("unit", var.unit)
        structure = root.find("ModelStructure")
        outputs = structure.find("Outputs")
        if outputs is not None:
            initial = SubElement(structure, "InitialUnknowns")
            for node in outputs:
                var = self.specs[int(node.get("index")) - 1]
                node.set("dependencies", " ".join(str(index[d]) for d in var.depends))
                SubElement(initial, "Unknown", {"index": node.get("index")})
        return root


class TimeTable(Slave):
    """A function of time through a table of n channels: the model gives the prefix of its per-channel values
    (<table_values>[k,i] at table_t[i]) and compute_outputs; the table is derived once from the parameters and
    a step only advances the clock."""
    n_channels = 3
    table_values = None
    table = None  # (times, values per channel), from derive

    def derive(self):
        """What follows from the parameters: the table's times and each channel's values (None if table_n is
        out of range: the parameter check refuses it)."""
        v, m, values = self.v, int(self.v["table_n"]), self.table_values
        if not 1 <= m <= TABLE_SIZE:
            self.table = None
            return
        self.table = ([v[f"table_t[{i}]"] for i in range(1, m + 1)],
                      [[v[f"{values}[{k},{i}]"] for i in range(1, m + 1)] for k in range(1, self.n_channels + 1)])
