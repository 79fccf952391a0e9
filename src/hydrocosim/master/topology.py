"""What the connections of a scenario form, apart from FMI: the order in which outputs pass through direct
feedthrough, and the power bonds between cylinders and joints."""
from ..errors import InputError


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


def start_values(scenario):
    """The connections whose input is read as its value at the step's start (an initial condition of the unit's
    model across the step, never held by the hold rule): an input declared so where the inputs it names are
    connected or set (models.Var.at_start_with), such as a cylinder's q and qd with its joint model's Minv."""
    given = {c.dst for c in scenario.connections}
    given |= {(inst.name, k) for inst in scenario.instances.values() for k, v in inst.inputs.items() if v}
    out = []
    for i, c in enumerate(scenario.connections):
        spec = scenario.instances[c.dst[0]].variables[c.dst[1]].spec
        if spec is not None and any((c.dst[0], name) in given for name in spec.at_start_with):
            out.append(i)
    return out


def power_bonds(scenario):
    """(effort connection, flow connection) for each cylinder on a joint: Gk.Q -> arm.Q[j], arm.qd[j] -> Gk.qd."""
    into = {c.dst: i for i, c in enumerate(scenario.connections)}
    bonds = []
    for i, c in enumerate(scenario.connections):
        inst = scenario.instances[c.src[0]]
        if inst.model == "HydraulicCylinder" and c.src[1] == "Q":
            flow = into.get((c.src[0], "qd"))
            if flow is not None:
                f = scenario.connections[flow]
                if f.src[0] == c.dst[0] and f.src[1] == "qd" + c.dst[1][1:]:
                    bonds.append((i, flow))
    return bonds


def supply_bonds(scenario):
    """(effort connection, flow connection) for each consumer on a supply: S.p_s -> Gk.p_s, Gk.Q_supply -> S.Q[j]."""
    into = {c.dst: i for i, c in enumerate(scenario.connections)}
    bonds = []
    for i, c in enumerate(scenario.connections):
        if scenario.instances[c.src[0]].model == "HydraulicSupply" and c.src[1] == "p_s" and c.dst[1] == "p_s":
            for var in scenario.instances[c.src[0]].variables:
                flow = into.get((c.src[0], var)) if var.startswith("Q[") else None
                if flow is not None and scenario.connections[flow].src == (c.dst[0], "Q_supply"):
                    bonds.append((i, flow))
    return bonds
