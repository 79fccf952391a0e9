"""An FMU's ports as OSP-IS 1.0.1 describes them (`<modelName>_OspModelDescription.xml` beside the FMU, where
libcosim looks for it): written from the ports this project's models declare, and read back for an FMU this
project did not build, as is a scenario's `ports` table, checked against the FMU's variables.

OSP-IS groups an FMU's variables: an AngularMechanicalPort holds a Torque and an AngularVelocity group, a
HydraulicPort a Pressure and a VolumeFlowRate group. The port's side follows from its effort's causality (an
output: the effort side). Every other role of a port (a joint's angle, the interface models across a step, a
signal channel's values) is a group `<port>.<role>` of its own: the quantity OSP-IS has for it (`rod.angle` an
AngularDisplacement) or a Generic group (`rod.stiffness`). A signal channel is its role groups alone. Writer and
reader share the tables below: one mechanism, whatever the model.
"""
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path
from xml.dom.minidom import parseString

from .models.ports import EFFORT, EFFORT_SIDE, FLOW_SIDE, HYDRAULIC, KINDS, ROLES, ROTATIONAL, SIGNAL, Port, role_of
from .results import replaced_atomically

NAMESPACE = "https://open-simulation-platform.com/OspModelDescription/1.0.1"
VERSION = "1.0"  # OspModelDescription-1.0.1.xsd fixes the version attribute at 1.0
# the sequence of VariableGroupsType in OspModelDescription-1.0.1.xsd, up to the last group written here: a
# file lists its groups in this order
SCHEMA_ORDER = ("Generic", "Force", "Torque", "Voltage", "Pressure", "LinearVelocity", "AngularVelocity", "Current",
                "VolumeFlowRate", "LinearDisplacement", "AngularDisplacement", "Charge", "Volume",
                "LinearAcceleration", "AngularAcceleration", "LinearMechanicalPort", "AngularMechanicalPort",
                "ElectromagneticPort", "HydraulicPort")
# each power port kind's group, and the groups of its effort and flow inside it, in the schema's sequence
PORT_GROUPS = {ROTATIONAL: ("AngularMechanicalPort", (("Torque", "torque"), ("AngularVelocity", "rate"))),
               HYDRAULIC: ("HydraulicPort", (("Pressure", "pressure"), ("VolumeFlowRate", "flow")))}
# the group of every other role that is a quantity OSP-IS has; the rest (interface models, parameters) are Generic
ROLE_TYPES = {"angle": "AngularDisplacement", "measured_angle": "AngularDisplacement",
              "target_angle": "AngularDisplacement", "measured_rate": "AngularVelocity",
              "target_rate": "AngularVelocity", "load_pressure": "Pressure",
              "max_load_pressure": "Pressure"}
OSP_PORTS = {group: (kind, dict(inner)) for kind, (group, inner) in PORT_GROUPS.items()}
ROLE_GROUPS = {"Generic", *ROLE_TYPES.values()}  # the types a <port>.<role> group may have
SIGNAL_ROLES = {entry[0] for entry in ROLES[SIGNAL]}


class PortError(ValueError):
    """A port declaration that does not fit the FMU: the message says which port, role or variable."""


def _local(tag):
    return tag.rsplit("}", 1)[-1]


def _refs(group):
    return [v.get("ref") or v.get("name") for v in group.iter() if _local(v.tag) == "Variable"]


def _variable(group):
    refs = _refs(group)
    if len(refs) != 1 or not refs[0]:
        raise PortError(f"group {group.get('name')!r} must hold one variable, holds {len(refs)}")
    return refs[0]


def _variables(group):
    """A role group's variable, or the tuple of a vector role's (origin, orientation)."""
    refs = _refs(group)
    if not refs or not all(refs):
        raise PortError(f"group {group.get('name')!r} holds no variable")
    return refs[0] if len(refs) == 1 else tuple(refs)


def osp_file(fmu_path, model_name):
    """The OSP-IS model description beside an FMU (<modelName>_OspModelDescription.xml), or None."""
    path = Path(fmu_path).with_name(f"{model_name}_OspModelDescription.xml")
    return path if path.is_file() else None


def ports_from_osp(path, variables):
    """[Port] of an OSP-IS model description; variables: {name: scenario.Variable} of the FMU."""
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as error:
        raise PortError(f"not readable XML: {error}") from None
    groups = next((g for g in root if _local(g.tag) == "VariableGroups"), None)
    if groups is None:
        return []
    found, extra = {}, []
    for group in groups:
        tag, name = _local(group.tag), group.get("name")
        if tag in OSP_PORTS:
            kind, roles = OSP_PORTS[tag]
            found[name] = (kind, {roles[_local(g.tag)]: _variable(g) for g in group if _local(g.tag) in roles})
        elif tag in ROLE_GROUPS and name and "." in name:
            extra.append((name, _variables(group)))
    for name, var in extra:
        port, role = name.rsplit(".", 1)
        if port not in found and role in SIGNAL_ROLES:
            found[port] = (SIGNAL, {})
        if port in found:
            found[port][1][role] = var
    return [make_port(name, kind, roles, variables) for name, (kind, roles) in found.items()]


def ports_from_table(table, variables):
    """[Port] of a scenario's ports table: {port: {kind = ..., side = ... (power ports), role = variable, ...}}."""
    out = []
    for name, entry in table.items():
        if not isinstance(entry, dict):
            raise PortError(f"{name}: must be a table of kind, side and roles, got {entry!r}")
        entry = dict(entry)
        kind = entry.pop("kind", None)
        if kind not in KINDS:
            raise PortError(f"{name}.kind: must be one of {', '.join(repr(k) for k in KINDS)}, got {kind!r}")
        side = entry.pop("side", None)
        roles = {role: tuple(v) if isinstance(v, list) else v for role, v in entry.items()}
        out.append(make_port(name, kind, roles, variables, side))
    return out


def make_port(name, kind, roles, variables, side=None):
    """A checked Port: every role one of its kind's, every variable the FMU's, the side given or (for a power port)
    told by its effort's causality."""
    for role, var in roles.items():
        try:
            role_of(kind, role)
        except KeyError as error:
            raise PortError(f"{name}.{role}: {error.args[0]}") from None
        for v in (var if isinstance(var, tuple) else (var,)):
            if not isinstance(v, str) or v not in variables:
                raise PortError(f"{name}.{role}: the FMU has no variable {v!r}")
    if kind != SIGNAL:
        effort = roles.get(EFFORT[kind])
        if effort is None:
            raise PortError(f"{name}: a {kind} needs its {EFFORT[kind]}")
        told = EFFORT_SIDE if variables[effort].causality == "output" else FLOW_SIDE
        if side is not None and side != told:
            raise PortError(f"{name}.side: {side!r}, but its {EFFORT[kind]} {effort} is an "
                            f"{variables[effort].causality}: the {told} side")
        side = told
    order = [r[0] for r in ROLES[kind]]
    return Port(name, kind, side, tuple(sorted(roles.items(), key=lambda item: order.index(item[0]))))


def port_groups(port):
    """The OSP-IS groups that describe a port, (type, name, variables, inner groups) each: a power port's group
    holding its effort's and flow's (`<port>.torque`, `<port>.rate`), and a group `<port>.<role>` per other role."""
    types, out, inside = dict(ROLE_TYPES), [], ()
    if port.kind in PORT_GROUPS:
        group, inner = PORT_GROUPS[port.kind]
        types.update({role: kind for kind, role in inner})
        if all(port.var(role) for _, role in inner):  # the schema's port group needs both
            inside = [role for _, role in inner]
            out.append((group, port.name, (), tuple((kind, f"{port.name}.{role}", (port.var(role),), ())
                                                    for kind, role in inner)))
    for role, var in port.roles:
        if role not in inside:
            out.append((types.get(role, "Generic"), f"{port.name}.{role}", var if isinstance(var, tuple) else (var,),
                        ()))
    return out


def fmu_description(fmu_path):
    """(modelName, {variable: (causality, unit or None)}, {unit: its BaseUnit's attributes or None}) of an FMU's
    modelDescription.xml."""
    with zipfile.ZipFile(fmu_path) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    declared = {t.get("name"): next(iter(t)).get("unit") for t in root.iter("SimpleType") if len(t)}
    variables = {}
    for sv in root.iter("ScalarVariable"):
        kind = next(iter(sv), None)
        unit = None if kind is None else kind.get("unit") or declared.get(kind.get("declaredType"))
        variables[sv.get("name")] = (sv.get("causality", "local"), unit)
    units = {}
    for unit in root.iter("Unit"):
        base = unit.find("BaseUnit")
        units[unit.get("name")] = None if base is None else dict(base.attrib)
    return root.get("modelName"), variables, units


def _group(parent, group, variables):
    kind, name, refs, inner = group
    element = ET.SubElement(parent, kind, {"name": name})
    for sub in inner:
        _group(element, sub, variables)
    for ref in refs:
        unit = variables[ref][1]
        ET.SubElement(element, "Variable", {"ref": ref, **({"unit": unit} if unit else {})})


def description_xml(ports, variables, units):
    """The OSP-IS 1.0.1 model description of ports (bytes): the units its variables have, then its groups in
    the schema's order; variables and units as fmu_description gives them."""
    groups = sorted((g for port in ports for g in port_groups(port)), key=lambda g: SCHEMA_ORDER.index(g[0]))
    root = ET.Element("OspModelDescription", {"xmlns": NAMESPACE, "version": VERSION})
    definitions = ET.SubElement(root, "UnitDefinitions")
    used = {variables[v][1] for port in ports for v in port.variables()} - {None, ""}
    for name in sorted(used):
        unit = ET.SubElement(definitions, "Unit", {"name": name})
        if units.get(name) is not None:
            ET.SubElement(unit, "BaseUnit", units[name])
    listed = ET.SubElement(root, "VariableGroups")
    for group in groups:
        _group(listed, group, variables)
    return parseString(ET.tostring(root, "utf-8")).toprettyxml(indent="  ", encoding="utf-8")


def write_model_description(fmu_path, ports, folder=None):
    """Write `<modelName>_OspModelDescription.xml` of an FMU's ports into folder (default: beside the FMU), unless
    it is there as it would be written; returns its path."""
    name, variables, units = fmu_description(fmu_path)
    missing = [v for port in ports for v in port.variables() if v not in variables]
    if missing:
        raise PortError(f"{fmu_path}: the FMU has no variable {missing[0]!r} of its ports")
    path = Path(folder if folder is not None else Path(fmu_path).parent) / f"{name}_OspModelDescription.xml"
    data = description_xml(ports, variables, units)
    if not path.is_file() or path.read_bytes() != data:
        with replaced_atomically(path) as partial:  # builds may run side by side
            partial.write_bytes(data)
    return path


def group_variables(path):
    """{group name: its variables, those of the groups inside it first} of an OSP-IS file, inner groups by their
    own names too: the variables a VariableGroupConnection pairs in order, as libcosim pairs them."""
    root = ET.parse(path).getroot()
    out = {}

    def flatten(group):
        refs = [v for sub in group if _local(sub.tag) != "Variable" for v in flatten(sub)]
        refs += [sub.get("ref") for sub in group if _local(sub.tag) == "Variable"]
        out[group.get("name")] = refs
        return refs

    for groups in (g for g in root if _local(g.tag) == "VariableGroups"):
        for group in groups:
            flatten(group)
    return out
