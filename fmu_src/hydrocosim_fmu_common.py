"""What every hydrocosim FMU shares: the Slave base class (FMI call sequence, value references checked,
FMU state, terminate) and TimeTable for the table programs, variables declared from
hydrocosim.interfaces, lazy outputs (recomputed when an input or the state changed), units in
modelDescription.xml."""
import copy
import math
import sys
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Status

from hydrocosim_fmu_core.interfaces import TABLE_SIZE, UNITS

_CAUSALITY = {"parameter": Fmi2Causality.parameter, "input": Fmi2Causality.input,
              "output": Fmi2Causality.output}


def instantiate(model_class, kwargs):
    """An instance of model_class for pythonfmu's entry script; drops the copies of the resources folder
    that every earlier fmi2Instantiate put on sys.path (pythonfmu inserts it each time)."""
    resources = kwargs.get("resources")
    if resources in sys.path:
        first = sys.path.index(resources)
        sys.path[first + 1:] = [p for p in sys.path[first + 1:] if p != resources]
    return model_class(**kwargs)


def declare(slave, variables):
    """Register the variables on a pythonfmu slave; values live in slave.v by name."""
    slave.v = {var.name: var.start for var in variables}
    slave.specs = variables
    slave.dirty = True
    slave.initialized = False
    slave.written = {}  # inputs set since the last step
    slave.input_names = [var.name for var in variables if var.causality == "input"]
    for var in variables:
        kind = Integer if var.type == "Integer" else Real
        kwargs = dict(causality=_CAUSALITY[var.causality], description=var.description)
        if var.causality == "output":
            kwargs["variability"] = Fmi2Variability.continuous
            kwargs["getter"] = _output_getter(slave, var.name)
            kwargs["setter"] = None
        else:
            kwargs["variability"] = (Fmi2Variability.fixed if var.causality == "parameter"
                                     else Fmi2Variability.continuous)
            kwargs["getter"] = _getter(slave, var.name)
            kwargs["setter"] = _setter(slave, var.name, var.causality == "parameter")
        slave.register_variable(kind(var.name, **kwargs))


def _getter(slave, name):
    return lambda: slave.v[name]


def _setter(slave, name, fixed):
    def set_value(value):
        if fixed and slave.initialized:  # FMI 2.0: a fixed parameter cannot change after initialization
            slave.log(f"{slave.instance_name}: parameter {name} is fixed after initialization; {value!r} is "
                      f"ignored", Fmi2Status.error)
            return
        slave.v[name] = value
        slave.written[name] = True
        slave.dirty = True
    return set_value


def _output_getter(slave, name):
    def get_value():
        # with a non-finite input the outputs keep their last values (never NaN); doStep refuses
        if slave.dirty and all(math.isfinite(slave.v[n]) for n in slave.input_names):
            if not slave.initialized:  # initialization mode: state follows the parameters
                slave.initial_state()
            slave.compute_outputs()
            slave.dirty = False
        return slave.v[name]
    return get_value


def get_state(slave):
    """Everything a step depends on: all variable values and the slave's state_attributes (deep copies)."""
    return {"values": dict(slave.v),
            "state": copy.deepcopy({name: getattr(slave, name) for name in slave.state_attributes})}


def set_state(slave, state):
    """Restore a get_state() result, also after a JSON round trip (tuples come back as lists)."""
    slave.v = dict(state["values"])
    for name, value in copy.deepcopy(state["state"]).items():
        setattr(slave, name, value)
    if slave.initialized:
        slave.derive()
    slave.dirty = True


def vector(slave, prefix, n=3):
    """(x[1], ..., x[n]) for prefix "x", or (x[k,1], ..., x[k,n]) for prefix "x[k,"."""
    form = "{}{}]" if prefix.endswith(",") else "{}[{}]"
    return tuple(float(slave.v[form.format(prefix, i)]) for i in range(1, n + 1))


def inputs_finite(slave):
    """Names of the inputs whose value is not finite."""
    return [name for name in slave.input_names if not math.isfinite(slave.v[name])]


def check_parameters(slave, check):
    """At exit from initialization: the parameters' inconsistencies by the model's check (interfaces.MODELS),
    kept as phrases and logged; while there are any, every step is refused (pythonfmu ignores the result
    of exit_initialization_mode) and the outputs keep their values."""
    slave.problems = [f"parameter {name} must be {allowed}" for name, allowed in check(slave.v)]
    if slave.problems:
        fail(slave, slave.time, "; ".join(slave.problems))


def step_refusal(slave, step_size):
    """Why a doStep cannot be taken now (the instance's state, its parameters, the step size), or None."""
    if not slave.initialized:
        return "doStep before initialization (fmi2ExitInitializationMode has not been called)"
    if slave.terminated:
        return "doStep after fmi2Terminate"
    if slave.problems:
        return "; ".join(slave.problems)
    if not (math.isfinite(step_size) and step_size > 0.0):
        return f"the communication step {step_size!r} is not a positive finite number"
    return None


def mark_terminated(slave):
    """fmi2Terminate: no more steps."""
    slave.terminated = True


def fail(slave, time, cause):
    """Log an error naming instance, time and cause and refuse the call: the FMU's status layer
    (fmi2_functions.c) returns fmi2Error for it; pythonfmu alone would say fmi2Discard for a step."""
    slave.log(f"{slave.instance_name}: t = {time:.9g} s: {cause}", Fmi2Status.error)
    return False


def to_xml_with_units(slave, model_options=None):
    """pythonfmu's modelDescription plus units, output dependencies and InitialUnknowns."""
    root = Fmi2Slave.to_xml(slave, model_options or {})
    used = sorted({var.unit for var in slave.specs})
    units = Element("UnitDefinitions")
    for name in used:
        unit = SubElement(units, "Unit", {"name": name})
        SubElement(unit, "BaseUnit", {k: str(e) for k, e in UNITS[name].items()})
    children = list(root)
    root.insert(children.index(root.find("CoSimulation")) + 1, units)
    index = {}
    for i, (node, var) in enumerate(zip(root.find("ModelVariables"), slave.specs)):
        index[var.name] = i + 1
        if var.type == "Real":
            node.find("Real").set("unit", var.unit)
    structure = root.find("ModelStructure")
    outputs = structure.find("Outputs")
    if outputs is not None:
        initial = SubElement(structure, "InitialUnknowns")
        for node in outputs:
            var = slave.specs[int(node.get("index")) - 1]
            node.set("dependencies", " ".join(str(index[d]) for d in var.depends))
            SubElement(initial, "Unknown", {"index": node.get("index")})
    return root


_ZERO = {Real: 0.0, Integer: 0, Boolean: False, String: ""}


class Slave(Fmi2Slave):
    """What every hydrocosim model shares: the FMI 2.0 call sequence (a model defines start(), its
    state from the parameters at fmi2ExitInitializationMode) and checked value references. A call out
    of sequence, an unknown value reference, one of another type, or an output set is refused
    (fmi2Error); in pythonfmu a wrong value reference would be a Python exception, fmi2Fatal, and the
    instance destroyed."""
    to_xml = to_xml_with_units
    terminate = mark_terminated
    # what a host runs with nothing set: the paper's example, 4 s at 1 ms
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=4.0, step_size=1e-3)
    _get_fmu_state = get_state
    _set_fmu_state = set_state
    terminated = False
    problems = ()  # the parameters' inconsistencies (check_parameters), for models that check them

    def _in_sequence(self, call):
        """True before initialization; after it the call is refused (False)."""
        if not (self.initialized or self.terminated):
            return True
        return fail(self, self.time, f"{call} after initialization (fmi2Reset returns to before it)")

    def setup_experiment(self, start_time, *args):
        if self._in_sequence("fmi2SetupExperiment"):
            self.time = start_time
            self.dirty = True

    def enter_initialization_mode(self):
        self._in_sequence("fmi2EnterInitializationMode")

    def exit_initialization_mode(self):
        if self._in_sequence("fmi2ExitInitializationMode"):
            self.start()
            self.initialized = True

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

    def _get(self, vrs, kind, get):
        refusal = self._refusal(vrs, kind, setting=False)
        if refusal:
            fail(self, self.time, refusal)
            return [_ZERO[kind]] * len(vrs)
        return get(self, vrs)

    def _set(self, vrs, values, kind, set_values):
        refusal = self._refusal(vrs, kind, setting=True)
        if refusal:
            fail(self, self.time, f"{refusal}; nothing set")
        else:
            set_values(self, vrs, values)

    def get_real(self, vrs):
        return self._get(vrs, Real, Fmi2Slave.get_real)

    def get_integer(self, vrs):
        return self._get(vrs, Integer, Fmi2Slave.get_integer)

    def get_boolean(self, vrs):
        return self._get(vrs, Boolean, Fmi2Slave.get_boolean)

    def get_string(self, vrs):
        return self._get(vrs, String, Fmi2Slave.get_string)

    def set_real(self, vrs, values):
        self._set(vrs, values, Real, Fmi2Slave.set_real)

    def set_integer(self, vrs, values):
        self._set(vrs, values, Integer, Fmi2Slave.set_integer)

    def set_boolean(self, vrs, values):
        self._set(vrs, values, Boolean, Fmi2Slave.set_boolean)

    def set_string(self, vrs, values):
        self._set(vrs, values, String, Fmi2Slave.set_string)


class TimeTable(Slave):
    """A function of time through a table of n channels: the model gives its variables, the prefix of its
    per-channel values (<table_values>[k,i] at table_t[i]), its parameter check and compute_outputs; the
    table is derived once from the parameters and a step only advances the clock."""
    state_attributes = ("time", "initialized", "problems")
    n_channels = 3

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        declare(self, self.variables(self.n_channels, TABLE_SIZE))
        self.time = 0.0
        self.problems, self.table = [], None

    def derive(self):
        """What follows from the parameters: the table's times and each channel's values."""
        v, m, values = self.v, int(self.v["table_n"]), self.table_values
        self.table = ([v[f"table_t[{i}]"] for i in range(1, m + 1)],
                      [[v[f"{values}[{k},{i}]"] for i in range(1, m + 1)] for k in range(1, self.n_channels + 1)])

    def initial_state(self):
        self.derive()

    def start(self):
        """fmi2ExitInitializationMode: the parameters checked, the table derived."""
        check_parameters(self, self.problems_of)
        self.derive()

    def do_step(self, current_time, step_size):
        refusal = step_refusal(self, step_size)
        if refusal:
            return fail(self, current_time, refusal)
        self.time = current_time + step_size
        self.dirty = True
        return True
