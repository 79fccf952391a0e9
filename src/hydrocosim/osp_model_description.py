"""The ports of an FMU this project did not build: from an OSP-IS model description beside the FMU
(`<modelName>_OspModelDescription.xml`, read as libcosim reads it) or from a scenario's `ports` table, checked
against the FMU's variables.

OSP-IS groups an FMU's variables: an AngularMechanicalPort holds a Torque and an AngularVelocity group, a
HydraulicPort a Pressure and a VolumeFlowRate group. The port's side follows from its effort's causality (an
output: the effort side). The roles beyond a port's effort and flow (a joint's angle, the interface models across
a step) are groups named `<port>.<role>`: an AngularDisplacement or a Generic group (`rod.angle`,
`rod.stiffness`), the convention of this project's own OSP-IS files.
"""
import xml.etree.ElementTree as ET
from pathlib import Path

from .models.ports import EFFORT, EFFORT_SIDE, FLOW_SIDE, HYDRAULIC, KINDS, ROLES, ROTATIONAL, SIGNAL, Port, role_of

OSP_PORTS = {"AngularMechanicalPort": (ROTATIONAL, {"Torque": "torque", "AngularVelocity": "rate"}),
             "HydraulicPort": (HYDRAULIC, {"Pressure": "pressure", "VolumeFlowRate": "flow"})}
ROLE_GROUPS = ("AngularDisplacement", "Generic")  # <port>.<role> groups


class PortError(ValueError):
    """A port declaration that does not fit the FMU: the message says which port, role or variable."""


def _local(tag):
    return tag.rsplit("}", 1)[-1]


def _variable(group):
    refs = [v.get("ref") or v.get("name") for v in group.iter() if _local(v.tag) == "Variable"]
    if len(refs) != 1 or not refs[0]:
        raise PortError(f"group {group.get('name')!r} must hold one variable, holds {len(refs)}")
    return refs[0]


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
            extra.append((name, _variable(group)))
    for name, var in extra:
        port, role = name.rsplit(".", 1)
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
