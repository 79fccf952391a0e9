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


def plan_export(scenario, target, interface_models=True):
    """The scenario under the target host's semantics, with interface models unless told otherwise."""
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
    note = (f"{target}: {host} steps every unit at a fixed {st.step:g} s with inputs held (Jacobi, "
            f"extrapolation 0), outputs {propagation}")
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


def export(scenario, target, out, fmu_dir=DEFAULT_FMU_DIR, interface_models=True):
    """Export the scenario for the target's host; returns (path written, the plan's one-line note, the stiffness
    check's warnings for the plan at its start)."""
    from .master.algorithms import Jacobi
    from .master.stiffness import start_warnings
    plan = plan_export(scenario, target, interface_models)
    writer = {"osp": export_osp, "ssp": export_ssp, "container": export_container}[target]
    path = writer(plan.scenario, out, fmu_dir=fmu_dir)
    return path, plan.note, start_warnings(plan.scenario, fmu_paths(plan.scenario, fmu_dir),
                                           Jacobi(plan.scenario.settings))


def export_osp(scenario, out_dir, fmu_dir=DEFAULT_FMU_DIR):
    """Write out_dir/OspSystemStructure.xml and the FMUs it names for a scenario as plan_export gives it;
    returns the XML's path."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    files = fmu_paths(scenario, fmu_dir)
    root = Element("OspSystemStructure", {"xmlns": "http://opensimulationplatform.com/MSMI/OSPSystemStructure",
                                          "version": "0.1"})
    SubElement(root, "StartTime").text = repr(scenario.settings.start_time)
    SubElement(root, "BaseStepSize").text = repr(scenario.settings.step)
    SubElement(root, "Algorithm").text = "fixedStep"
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
    conns = SubElement(root, "Connections")
    for c in scenario.connections:
        vc = SubElement(conns, "VariableConnection")
        SubElement(vc, "Variable", {"simulator": c.src[0], "name": c.src[1]})
        SubElement(vc, "Variable", {"simulator": c.dst[0], "name": c.dst[1]})
    path = out_dir / "OspSystemStructure.xml"
    path.write_bytes(_pretty(root))
    return path


SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"


def export_ssp(scenario, out_file, fmu_dir=DEFAULT_FMU_DIR):
    """Write an SSP 1.0 archive for a scenario as plan_export gives it; returns its path."""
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
                              {"version": "1.0", "name": inst.name})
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
