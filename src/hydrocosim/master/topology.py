"""What the connections of a scenario form, apart from FMI: the order in which outputs pass through direct
feedthrough, and the bonds between the ports the instances declare (models.ports): the cylinders' rods on joints,
the consumers on supplies, whatever the models' names."""
from dataclasses import dataclass

from ..errors import InputError
from ..models.ports import EFFORT, EFFORT_SIDE, FLOW, FLOW_SIDE, HYDRAULIC, ROTATIONAL, role_of


def propagation_levels(scenario):
    """Connections grouped by depth in the direct-feedthrough graph; an algebraic loop is an InputError."""
    into = {c.dst: i for i, c in enumerate(scenario.connections)}
    depth, visiting = {}, set()

    def level(node, path):
        # node is an output (inst, var): its depth is 1 + the deepest connected input it depends on
        if node in depth:
            return depth[node]
        if node in visiting:
            loop = " -> ".join(f"{a}.{b}" for a, b in path + [node])
            raise InputError(f"{scenario.path}: connections: algebraic loop through direct feedthrough: {loop}")
        visiting.add(node)
        inst, var = node
        d = 0
        for dep in scenario.instances[inst].variables[var].depends:
            c = into.get((inst, dep))
            if c is not None:
                d = max(d, 1 + level(scenario.connections[c].src, path + [node, (inst, dep)]))
        visiting.discard(node)
        depth[node] = d
        return d

    levels = {}
    for i, c in enumerate(scenario.connections):
        levels.setdefault(level(c.src, []), []).append(i)
    return [levels[k] for k in sorted(levels)]


@dataclass(frozen=True)
class Bond:
    """Two ports of one kind joined through their effort and flow (models.ports): the connection carrying the
    effort side's effort to the flow side, the one carrying the flow back and, for a rotational flange, the one
    carrying the angle with it (None if there is none)."""
    kind: str
    effort_side: tuple  # (instance name, Port)
    flow_side: tuple
    effort: int
    flow: int
    angle: int | None = None

    def interface_pairs(self):
        """((source instance, variable), (destination instance, variable)) of each interface model across the
        bond: a role both ports have, from the side that gives it to the side that takes it."""
        out = []
        for role in self.effort_side[1].interface_roles():
            mine, theirs = self.effort_side[1].var(role), self.flow_side[1].var(role)
            if theirs is None:
                continue
            giver = role_of(self.kind, role)[3]
            effort_end, flow_end = (self.effort_side[0], mine), (self.flow_side[0], theirs)
            out.append((effort_end, flow_end) if giver == EFFORT_SIDE else (flow_end, effort_end))
        return out


def bonds(scenario):
    """Every bond of the scenario's connections: an effort going from an effort-side port to a flow-side port of
    the same kind whose flow comes back, found by the ports the instances declare; in connection order."""
    into = {c.dst: i for i, c in enumerate(scenario.connections)}
    out = []
    for i, c in enumerate(scenario.connections):
        src, dst = scenario.instances[c.src[0]], scenario.instances[c.dst[0]]
        for mine in src.ports:
            if mine.side != EFFORT_SIDE or mine.var(EFFORT.get(mine.kind)) != c.src[1]:
                continue
            for theirs in dst.ports:
                if theirs.kind != mine.kind or theirs.side != FLOW_SIDE or theirs.var(EFFORT[mine.kind]) != c.dst[1]:
                    continue
                flow = into.get((src.name, mine.var(FLOW[mine.kind])))
                if flow is None or scenario.connections[flow].src != (dst.name, theirs.var(FLOW[mine.kind])):
                    continue
                angle = into.get((src.name, mine.var("angle"))) if mine.kind == ROTATIONAL else None
                if angle is not None and scenario.connections[angle].src != (dst.name, theirs.var("angle")):
                    angle = None
                out.append(Bond(mine.kind, (src.name, mine), (dst.name, theirs), i, flow, angle))
    return out


def given_inputs(scenario):
    """(instance, input) of every input that a connection feeds or the scenario sets to a value that is not 0."""
    given = {c.dst for c in scenario.connections}
    return given | {(inst.name, k) for inst in scenario.instances.values() for k, v in inst.inputs.items() if v}


def modelled(bond, given):
    """(the effort side models the other across a step, the flow side does): their interface inputs given."""
    (e, effort), (f, flow) = bond.effort_side, bond.flow_side
    taken = {role for role in effort.interface_roles() if flow.var(role) is not None}
    effort_in = [(e, effort.var(r)) for r in taken if role_of(bond.kind, r)[3] == FLOW_SIDE]
    flow_in = [(f, flow.var(r)) for r in taken if role_of(bond.kind, r)[3] == EFFORT_SIDE]
    return any(x in given for x in effort_in), any(x in given for x in flow_in)


def start_values(scenario):
    """The connections whose input is read as its value at the step's start, never held by the hold rule: what
    a unit's model across the step starts from. A rotational flange's angle and rate into an effort side whose
    joint model is connected; its torque into a flow side whose actuator model is; a hydraulic port's flow into
    an effort side (a supply) whose consumer model is."""
    given, out = given_inputs(scenario), set()
    for bond in bonds(scenario):
        effort_models, flow_models = modelled(bond, given)
        if bond.kind == ROTATIONAL:
            if effort_models:
                out |= {bond.flow} | ({bond.angle} if bond.angle is not None else set())
            if flow_models:
                out.add(bond.effort)
        elif bond.kind == HYDRAULIC and effort_models:
            out.add(bond.flow)
    return sorted(out)


def power_bonds(scenario):
    """(effort connection, flow connection) of each rotational bond: an actuator's torque on a joint, its rate."""
    return [(b.effort, b.flow) for b in bonds(scenario) if b.kind == ROTATIONAL]


def supply_bonds(scenario):
    """(effort connection, flow connection) of each hydraulic bond: a supply's pressure, a consumer's flow."""
    return [(b.effort, b.flow) for b in bonds(scenario) if b.kind == HYDRAULIC]
