"""Export a scenario for FMI hosts that this project did not write.

- OSP: `OspSystemStructure.xml` beside the FMUs, loadable by libcosim as it is;
- SSP 1.0: an `.ssp` archive, `SystemStructure.ssd` with components, connections and parameter
  values and the FMUs under `resources/`;
- container: one FMU for the whole system, packed with fmpy's container FMU.

These hosts step every unit from the same communication point with its inputs held over the step
(fixed-step Jacobi, zero-order hold); libcosim and SSP runners read outputs right after the step, the
container passes them on in feedthrough order. An export therefore takes those semantics itself, says so
in one line (ExportPlan.note), and where the scenario has cylinder-joint power bonds connects the interface
models across them (and across the supply-consumer bonds of a HydraulicSupply: each consumer's dQs_dps to the
supply's G[j]), which make held-input coupling stable on this stiff system.
"""
import dataclasses
import shutil
import sys
import tempfile
import uuid
import zipfile
from pathlib import Path
from xml.dom.minidom import parseString
from xml.etree.ElementTree import Element, SubElement, tostring

from .build import DEFAULT_FMU_DIR, fmu_paths
from .errors import InputError
from .master.topology import bonds, power_bonds, propagation_levels, supply_bonds
from .scenario import Connection

# the host of each target and what its master does at a communication point
TARGETS = {"osp": ("libcosim", "after-step"), "ssp": ("SSP runners (libcosim)", "after-step"),
           "container": ("fmpy's container FMU", "feedthrough")}
def interface_connections(scenario):
    """The connections that add the interface models across every bond (master.topology.bonds: an actuator's rod on
    a joint, a consumer on a supply): each interface role both ports declare, from the side that gives it to the
    side that takes it, where that input is neither connected nor set."""
    taken = {c.dst for c in scenario.connections} | {(i.name, k) for i in scenario.instances.values() for k in i.inputs}
    return [c for bond in bonds(scenario) for c in _untaken(scenario, bond.interface_pairs(), taken)]


def _untaken(scenario, pairs, taken):
    """The connections of pairs whose ends both exist and whose input is neither connected nor set."""
    out = []
    for src, dst in pairs:
        known = src[1] in scenario.instances[src[0]].variables and dst[1] in scenario.instances[dst[0]].variables
        if known and dst not in taken:
            out.append(Connection(src, dst))
    return out


@dataclasses.dataclass
class ExportPlan:
    scenario: object  # the scenario as the host will run it
    note: str         # one line: what the host does and what the export changed


def plan_export(scenario, target, interface_models=True, ecco=None):
    """The scenario under the target host's semantics, with interface models unless told otherwise; ecco: the
    EccoConfiguration of an OSP export run by libcosim's ECCO (ecco_configuration), None for its fixed step."""
    host, propagation = TARGETS[target]
    st = scenario.settings
    if st.start_time != 0.0 and target == "container":
        raise InputError(f"{scenario.path}: simulation.start_time: {target} starts at t = 0")
    dropped = [f"{k} {getattr(st, k)!r}" for k, v in (("algorithm", "jacobi"), ("extrapolation", 0),
                                                       ("propagation", propagation)) if getattr(st, k) != v]
    dropped += [k for k in ("adaptive", "energy_correction") if getattr(st, k)]
    added = interface_connections(scenario) if interface_models else []
    settings = dataclasses.replace(st, algorithm="jacobi", extrapolation=0, propagation=propagation,
                                   adaptive=False, energy_correction=False)
    hosted = dataclasses.replace(scenario, settings=settings, connections=scenario.connections + added)
    how = f"steps every unit at a fixed {st.step:g} s" if ecco is None else (
        f"runs ECCO: steps every unit from {ecco['StepSize']:g} s, adapted within [{ecco['MinimumStepSize']:g}, "
        f"{ecco['MaximumStepSize']:g}] s to the power residuals of "
        f"{len(power_bonds(scenario)) + len(supply_bonds(scenario))} power bond(s),")
    note = f"{target}: {host} {how} with inputs held (Jacobi, extrapolation 0), outputs {propagation}"
    if dropped:
        note += f"; not exported: {', '.join(dropped)}"
    bonds = len(power_bonds(scenario))
    fed = len(supply_bonds(scenario))
    if added:
        where = f"{bonds} cylinder-joint bond(s)" + (f" and {fed} supply-consumer bond(s)" if fed else "")
        note += f"; interface models connected across {where} ({len(added)} connections; " \
                f"--no-interface-models leaves them out)"
    elif bonds and not interface_models:
        note += "; no interface models: held-input coupling of the bonds may diverge (see docs/exports.md)"
    return ExportPlan(hosted, note)


def _values(inst):
    """(name, type, value) of every parameter and fixed input the scenario sets."""
    out = []
    for values in (inst.parameters, inst.inputs):
        for name, value in values.items():
            out.append((name, inst.variables[name].type, value))
    return out


def _literal(kind, value):
    return str(int(value)) if kind == "Integer" else repr(float(value))


def _pretty(root):
    return parseString(tostring(root, "utf-8")).toprettyxml(indent="  ", encoding="utf-8")


def _ordered_connections(scenario):
    """Connections in the order of the feedthrough graph: sources that depend on no input first."""
    return [scenario.connections[i] for level in propagation_levels(scenario) for i in level]


def export(scenario, target, out, fmu_dir=DEFAULT_FMU_DIR, interface_models=True, algorithm="fixedStep", ecco=None,
           groups=True):
    """Export the scenario for the target's host; returns (path written, the plan's one-line note, the stiffness
    check's warnings for the plan at its start). An OSP export takes libcosim's algorithm (fixedStep, or ecco with
    ecco's {name: value} over the defaults of ECCO_PARAMETERS) and connects each bond by its ports' variable groups
    unless told not to."""
    from .master.algorithms import Jacobi
    from .master.stiffness import start_warnings
    if target != "osp" and (algorithm != "fixedStep" or ecco or not groups):
        raise InputError(f"--algorithm, --ecco, --variable-connections: options of an osp export, not of {target}")
    if ecco and algorithm != "ecco":
        raise InputError("--ecco: ECCO's parameters, for --algorithm ecco only")
    config = ecco_configuration(scenario, ecco or {}) if algorithm == "ecco" else None
    plan = plan_export(scenario, target, interface_models, ecco=config)
    if target == "osp":
        path = export_osp(plan.scenario, out, fmu_dir=fmu_dir, groups=groups, ecco=config)
    else:
        path = {"ssp": export_ssp, "container": export_container}[target](plan.scenario, out, fmu_dir=fmu_dir)
    return path, plan.note, start_warnings(plan.scenario, fmu_paths(plan.scenario, fmu_dir),
                                           Jacobi(plan.scenario.settings))


# libcosim's EccoConfiguration (osp_config_parser.cpp), in its order: (--ecco name, element, default); the three
# step sizes are multiples of the scenario's step
ECCO_PARAMETERS = (
    ("safety_factor", "SafetyFactor", 0.99), ("step_size", "StepSize", 1.0),
    ("min_step_size", "MinimumStepSize", 0.01), ("max_step_size", "MaximumStepSize", 10.0),
    ("min_change_rate", "MinimumChangeRate", 0.2), ("max_change_rate", "MaximumChangeRate", 1.5),
    ("p_gain", "ProportionalGain", 0.2), ("i_gain", "IntegralGain", 0.15),
    ("rel_tolerance", "RelativeTolerance", 1e-6), ("abs_tolerance", "AbsoluteTolerance", 1e-6),
)
STEP_MULTIPLES = ("step_size", "min_step_size", "max_step_size")


def ecco_options(items):
    """{name: value} of the export command's --ecco NAME=VALUE options; InputError for one of another form."""
    out = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            sep = ""
        if not sep or not name.strip():
            raise InputError(f"--ecco {item}: give NAME=VALUE with a number, NAME one of "
                             f"{', '.join(n for n, _, _ in ECCO_PARAMETERS)}")
    return out


def ecco_configuration(scenario, given):
    """{EccoConfiguration element: value}: the defaults (step sizes from the scenario's step) with the given
    {name: value}; InputError naming the --ecco option that is not allowed."""
    import math
    names = {n: element for n, element, _ in ECCO_PARAMETERS}
    for name, value in given.items():
        if name not in names:
            raise InputError(f"--ecco {name}: not an ECCO parameter; allowed: {', '.join(names)}")
        if not (math.isfinite(value) and value > 0):
            raise InputError(f"--ecco {name}={value:g}: must be a positive number")
    h = scenario.settings.step
    values = {n: given.get(n, d * h if n in STEP_MULTIPLES else d) for n, _, d in ECCO_PARAMETERS}
    if not values["min_step_size"] <= values["step_size"] <= values["max_step_size"]:
        raise InputError(f"--ecco: min_step_size <= step_size <= max_step_size must hold (libcosim checks it), got "
                         f"{values['min_step_size']:g}, {values['step_size']:g}, {values['max_step_size']:g} s")
    if not values["min_change_rate"] <= 1 <= values["max_change_rate"]:
        raise InputError(f"--ecco: min_change_rate <= 1 <= max_change_rate must hold, got "
                         f"{values['min_change_rate']:g}, {values['max_change_rate']:g}")
    if not bonds(scenario):
        raise InputError(f"{scenario.path}: --algorithm ecco: the scenario has no power bond (ECCO adapts its step to "
                         f"the power residuals of the bonds)")
    return {names[n]: v for n, v in values.items()}


def _simulators(root, scenario, files, out_dir):
    """The Simulators element: each instance's FMU copied into out_dir, with the values the scenario sets."""
    sims = SubElement(root, "Simulators")
    for inst in scenario.instances.values():
        target = out_dir / files[inst.name].name
        if files[inst.name].resolve() != target.resolve():
            shutil.copy2(files[inst.name], target)
        sim = SubElement(sims, "Simulator", {"name": inst.name, "source": target.name})
        values = _values(inst)
        if values:
            init = SubElement(sim, "InitialValues")
            for name, kind, value in values:
                iv = SubElement(init, "InitialValue", {"variable": name})
                SubElement(iv, kind, {"value": _literal(kind, value)})


def export_osp(scenario, out_dir, fmu_dir=DEFAULT_FMU_DIR, groups=True, ecco=None):
    """Write out_dir/OspSystemStructure.xml, the FMUs it names and their OSP-IS model descriptions for a scenario
    as plan_export gives it; returns the XML's path. groups: connect each bond by the variable groups of its ports
    in those descriptions (False: variable by variable); ecco: libcosim's ECCO with this EccoConfiguration, on
    every bond."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    files = fmu_paths(scenario, fmu_dir)
    root = Element("OspSystemStructure", {"xmlns": "http://opensimulationplatform.com/MSMI/OSPSystemStructure",
                                          "version": "0.1"})
    SubElement(root, "StartTime").text = repr(scenario.settings.start_time)
    SubElement(root, "BaseStepSize").text = repr(scenario.settings.step)
    SubElement(root, "Algorithm").text = "fixedStep" if ecco is None else "ecco"
    _simulators(root, scenario, files, out_dir)
    _write_descriptions(scenario, files, out_dir)
    conns = SubElement(root, "Connections")
    for tag, attributes, ends in osp_connections(scenario, groups, power_bonds=ecco is not None):
        element = SubElement(conns, tag, attributes)
        for end in ends:
            SubElement(element, "VariableGroup" if tag == "VariableGroupConnection" else "Variable", end)
    if ecco is not None:
        config = SubElement(root, "EccoConfiguration")
        for name, value in ecco.items():
            SubElement(config, name).text = repr(float(value))
    path = out_dir / "OspSystemStructure.xml"
    path.write_bytes(_pretty(root))
    return path


def _write_descriptions(scenario, files, out_dir):
    """<modelName>_OspModelDescription.xml beside each FMU of out_dir whose instances declare ports; InputError
    where instances of one FMU declare different ones (one file describes the FMU)."""
    from .osp_model_description import PortError, write_model_description
    seen = {}
    for inst in scenario.instances.values():
        fmu = out_dir / files[inst.name].name
        if not inst.ports:
            continue
        first = seen.setdefault(fmu.name, (inst.name, set(inst.ports)))
        if first[1] != set(inst.ports):
            raise InputError(f"{scenario.path}: instances.{inst.name}: its ports differ from those of "
                             f"instances.{first[0]}, an instance of the same FMU {fmu.name}: an OSP-IS model "
                             f"description describes an FMU once")
        if first[0] == inst.name:
            try:
                write_model_description(fmu, inst.ports)
            except PortError as error:
                raise InputError(f"{scenario.path}: instances.{inst.name}: {error}") from None


def osp_connections(scenario, groups=True, power_bonds=False):
    """The children of OspSystemStructure's Connections, (tag, attributes, ends) each, in the scenario's order:
    each bond (master.topology.bonds) as one VariableGroupConnection of its two ports, as the OSP-IS model
    descriptions group them (groups False: its two connections; power_bonds: its effort and flow as the two
    VariableConnections of a powerBond, with their causalities); every other connection a VariableConnection."""
    found = bonds(scenario)
    by_effort, carried = {b.effort: b for b in found}, {b.flow for b in found}
    out = []
    for n, c in enumerate(scenario.connections):
        bond = by_effort.get(n)
        if bond is not None and power_bonds:
            out += _power_bond(scenario, bond)
        elif bond is not None and groups:
            ends = [{"simulator": inst, "name": port.name} for inst, port in (bond.effort_side, bond.flow_side)]
            out.append(("VariableGroupConnection", {}, ends))
        elif n in carried and (power_bonds or groups):
            continue  # the bond's flow, with its effort above
        else:
            out.append(("VariableConnection", {}, [{"simulator": c.src[0], "name": c.src[1]},
                                                   {"simulator": c.dst[0], "name": c.dst[1]}]))
    return out


def _power_bond(scenario, bond):
    """The effort and the flow connection of a bond, named as one powerBond, the output and the input said."""
    name = f"{bond.effort_side[0]}.{bond.effort_side[1].name}-{bond.flow_side[0]}.{bond.flow_side[1].name}"
    out = []
    for n in (bond.effort, bond.flow):
        c = scenario.connections[n]
        out.append(("VariableConnection", {"powerBond": name},
                    [{"simulator": c.src[0], "name": c.src[1], "causality": "output"},
                     {"simulator": c.dst[0], "name": c.dst[1], "causality": "input"}]))
    return out


SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
# every component's bindings under this one name: ecos applies the sets of one name to the whole system
SSP_PARAMETER_SET = "scenario"


def export_ssp(scenario, out_file, fmu_dir=DEFAULT_FMU_DIR):
    """Write an SSP 1.0 archive of a scenario as plan_export gives it (one parameter set); returns its path."""
    out_file = Path(out_file)
    files = fmu_paths(scenario, fmu_dir)
    name = scenario.path.stem
    root = Element("ssd:SystemStructureDescription", {"xmlns:ssd": SSD, "xmlns:ssc": SSC, "xmlns:ssv": SSV,
                                                      "version": "1.0", "name": name})
    system = SubElement(root, "ssd:System", {"name": name})
    elements = SubElement(system, "ssd:Elements")
    connected = {c.src for c in scenario.connections} | {c.dst for c in scenario.connections}
    for inst in scenario.instances.values():
        comp = SubElement(elements, "ssd:Component", {"name": inst.name, "source": f"resources/{files[inst.name].name}",
                                                      "type": "application/x-fmu-sharedlibrary"})
        connectors = SubElement(comp, "ssd:Connectors")
        for var in inst.variables.values():
            # every output, and the connected inputs: a runner may reset input connectors each step
            if var.causality == "output" or (inst.name, var.name) in connected:
                conn = SubElement(connectors, "ssd:Connector", {"name": var.name, "kind": var.causality})
                SubElement(conn, f"ssc:{var.type}")
        values = _values(inst)
        if values:
            binding = SubElement(SubElement(comp, "ssd:ParameterBindings"), "ssd:ParameterBinding")
            pset = SubElement(SubElement(binding, "ssd:ParameterValues"), "ssv:ParameterSet",
                              {"version": "1.0", "name": SSP_PARAMETER_SET})
            params = SubElement(pset, "ssv:Parameters")
            for pname, kind, value in values:
                SubElement(SubElement(params, "ssv:Parameter", {"name": pname}), f"ssv:{kind}",
                           {"value": _literal(kind, value)})
    conns = SubElement(system, "ssd:Connections")
    for c in _ordered_connections(scenario):
        SubElement(conns, "ssd:Connection", {"startElement": c.src[0], "startConnector": c.src[1],
                                             "endElement": c.dst[0], "endConnector": c.dst[1]})
    st = scenario.settings
    SubElement(root, "ssd:DefaultExperiment", {"startTime": repr(st.start_time), "stopTime": repr(st.stop_time)})
    out_file.parent.mkdir(parents=True, exist_ok=True)
    partial = out_file.with_name(f".{out_file.name}.part")
    with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", _pretty(root))
        for f in sorted(set(files.values())):
            z.write(f, f"resources/{f.name}")
    partial.replace(out_file)
    bound = [inst.name for inst in scenario.instances.values() if _values(inst)]
    if bound:
        print(f"hydrocosim: parameter set '{SSP_PARAMETER_SET}' holds the scenario's values for {', '.join(bound)} "
              f"(ecos: --parameterSet {SSP_PARAMETER_SET}; libcosim applies it by default)", file=sys.stderr)
    return out_file


def ssp_parameter_set(ssp_file):
    """The component parameter bindings of an SSP as one fmpy ParameterSet ('component.variable' names),
    the form fmpy's simulate_ssp takes them in."""
    from fmpy.ssp.ssd import Parameter, ParameterSet, find_components, read_ssd
    ssd = read_ssd(str(ssp_file))
    out = ParameterSet(name="bindings")
    for comp in find_components(ssd.system):
        for binding in comp.parameterBindings:
            for pset in binding.parameterValues:
                for p in pset.parameters:
                    q = Parameter(name=f"{comp.name}.{p.name}")
                    q.type, q.value = p.type, (int(p.value) if p.type == "Integer" else float(p.value))
                    out.parameters.append(q)
    return out


def export_container(scenario, out_file, fmu_dir=DEFAULT_FMU_DIR):
    """Pack the coupled system (a scenario as plan_export gives it) as one FMI 2.0 co-simulation FMU with
    fmpy's container; returns its path.

    Every recorded variable becomes an output named '<instance>.<variable>', every parameter the scenario
    sets a parameter of the same name; connections are listed in feedthrough order. The container carries
    the runtime of the platforms every FMU inside has a binary for, and only those.
    """
    from fmpy.container_fmu import Configuration

    out_file = Path(out_file)
    files = fmu_paths(scenario, fmu_dir)
    if len({f.stem for f in files.values()}) != len(set(files.values())):
        raise InputError(f"{scenario.path}: instances: container needs FMU files with distinct names")
    components = _container_components(scenario, files)
    md = _container_description(scenario, components)
    mappings = _container_variables(scenario, md, components)
    config = Configuration(parallelDoStep=False, modelDescription=md, components=list(components.values()),
                           connections=_container_connections(scenario, components), variableMappings=mappings)
    platforms = set.intersection(*(_platforms(f) for f in set(files.values())))
    out_file.parent.mkdir(parents=True, exist_ok=True)
    _pack_container(config, out_file, platforms)
    return out_file


def _platforms(fmu):
    """The binaries/<platform> folders of an FMU file."""
    with zipfile.ZipFile(fmu) as z:
        return {n.split("/")[1] for n in z.namelist() if n.startswith("binaries/") and n.count("/") >= 2}


def _container_components(scenario, files):
    from fmpy import read_model_description
    from fmpy.container_fmu.config import Component
    descriptions = {path: read_model_description(str(path)) for path in set(files.values())}
    return {name: Component(name=name, filename=path, modelDescription=descriptions[path])
            for name, path in files.items()}


def _variable(components, inst_name, var_name):
    return next(v for v in components[inst_name].modelDescription.modelVariables if v.name == var_name)


def _container_description(scenario, components):
    """The container's model description: header, units of the FMUs inside, the scenario's experiment, time."""
    from fmpy.model_description import CoSimulation, DefaultExperiment, ModelDescription, ModelVariable
    st = scenario.settings
    md = ModelDescription(fmiVersion="2.0", modelName=scenario.path.stem, instantiationToken=f"{{{uuid.uuid4()}}}",
                          description=scenario.description or f"hydrocosim container of {scenario.path.name}",
                          generationTool="hydrocosim", variableNamingConvention="structured")
    md.coSimulation = CoSimulation(modelIdentifier="container_fmu", fixedInternalStepSize=st.step,
                                   canHandleVariableCommunicationStepSize=True)
    units = {u.name: u for c in components.values() for u in c.modelDescription.unitDefinitions}
    md.unitDefinitions = [units[k] for k in sorted(units)]
    md.defaultExperiment = DefaultExperiment(startTime="0.0", stopTime=repr(st.stop_time), stepSize=repr(st.step))
    # the container's runtime addresses its variables as value reference - 1: vr 0 is time
    md.modelVariables.append(ModelVariable(name="time", type="Real", causality="independent",
                                           variability="continuous", description="simulation time"))
    return md


def _container_variables(scenario, md, components):
    """The parameters and fixed inputs the scenario sets, and the recorded outputs, mapped to the FMUs inside."""
    from fmpy.model_description import ModelVariable, Unknown
    mappings = {}
    for inst in scenario.instances.values():
        for pname, kind, value in _values(inst):
            src = _variable(components, inst.name, pname)
            causality = "parameter" if src.causality == "parameter" else "input"
            v = ModelVariable(name=f"{inst.name}.{pname}", type=src.type, causality=causality,
                              variability="fixed" if causality == "parameter" else "continuous",
                              initial="exact" if causality == "parameter" else None)
            v.start = _literal(kind, value)
            md.modelVariables.append(v)
            mappings[v] = [(components[inst.name], src)]
    for inst_name, var_name in scenario.record:
        src = _variable(components, inst_name, var_name)
        v = ModelVariable(name=f"{inst_name}.{var_name}", type=src.type, causality="output",
                          variability="continuous", initial="calculated")
        v.unit = src.unit
        md.modelVariables.append(v)
        md.outputs.append(Unknown(variable=v))
        md.initialUnknowns.append(Unknown(variable=v))
        mappings[v] = [(components[inst_name], src)]
    return mappings


def _container_connections(scenario, components):
    import attrs
    from fmpy.container_fmu.config import Connection

    def connector(inst_name, var_name):
        # fmpy writes a connection's type unconverted: FMI 2 "Real" must read "Float64" in container.json
        v = _variable(components, inst_name, var_name)
        return attrs.evolve(v, type={"Real": "Float64", "Integer": "Int32"}.get(v.type, v.type))

    return [Connection(startElement=components[c.src[0]], startConnectors=[connector(*c.src)],
                       endElement=components[c.dst[0]], endConnectors=[connector(*c.dst)])
            for c in _ordered_connections(scenario)]


def _pack_container(config, out_file, platforms):
    """fmpy's container FMU written to out_file, keeping the binaries of the given platforms only."""
    from fmpy.container_fmu.cli import create_container_fmu
    with tempfile.TemporaryDirectory(prefix="hydrocosim_container_") as tmp:
        partial = Path(tmp) / out_file.name
        (Path(tmp) / "unzip").mkdir()  # create_container_fmu empties it first
        create_container_fmu(config, Path(tmp) / "unzip", partial)
        kept = Path(tmp) / f"kept_{out_file.name}"
        with zipfile.ZipFile(partial) as old, zipfile.ZipFile(kept, "w", zipfile.ZIP_DEFLATED) as new:
            for info in old.infolist():
                parts = info.filename.split("/")
                if parts[0] == "binaries" and len(parts) > 2 and parts[1] not in platforms:
                    continue
                new.writestr(info, old.read(info))
        shutil.move(kept, out_file)
