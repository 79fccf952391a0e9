"""The planar recursion of eq. 7 (dynamics.planar_mass_and_bias) unrolled for a chain of n links.

For a given n the loops over the links have a known length, so the recursion can be written as straight
line code: every per-link quantity a local variable, no tuples built and taken apart, no inner loops. The
source is generated once per n from the same formulas in the same order as the loop (so the results are
the same to the last bit, signed zeros included; tests/test_dynamics_fast.py checks it), compiled, and
kept. It takes half the time of the loop for three links.
"""
import functools
import math
import sys

MAX_LINKS = 12  # beyond, the loop: the generated code grows with n^2
COMPILED = "unrolled_compiled"  # the compiled build's module of them, where the FMU's core has one


@functools.cache
def planar_mass_and_bias_for(n):
    """planar_mass_and_bias(chain, q, qd, gravity) -> (M, h) for chains of n links, unrolled (eq. 7): in an FMU of
    the compiled build, this same source compiled with C doubles (hydrocosim.build.unrolled_sources)."""
    compiled = getattr(sys.modules.get(f"{__package__}.{COMPILED}"), f"planar_mass_and_bias_{n}", None)
    if compiled is not None:
        return compiled
    namespace = {"math": math}
    exec(compile(planar_source(n), f"<planar_mass_and_bias, {n} links>", "exec"), namespace)  # noqa: S102
    return namespace["planar_mass_and_bias"]


def planar_source(n):
    """The source of the unrolled recursion for n links: the forward pass (each link's centre of mass and
    its force m (a_C - g)), then the backward pass (the subtree's force, moment, first moment and Izz moved
    from joint to joint, and M_kj for the joints beyond)."""
    lines = ["def planar_mass_and_bias(chain, q, qd, gravity):",
             "    cos, sin = math.cos, math.sin",
             "    gx, gy = gravity[0], gravity[1]",
             "    (" + " ".join(f"(cp{k}, sp{k}, lx{k}, ly{k}, m{k}, cx{k}, cy{k}, jo{k})," for k in range(n))
             + ") = chain.plane",
             "    ca, sa, ox, oy, omega = 1.0, 0.0, 0.0, 0.0, 0.0"]
    add = lines.append
    for k in range(n):
        if k:  # O_k - O_{k-1} in the base frame, turning at the parent's rate
            add(f"    sx{k - 1}, sy{k - 1} = ca * lx{k} - sa * ly{k}, sa * lx{k} + ca * ly{k}")
            add("    o2 = omega * omega")
            add(f"    ox, oy = ox - o2 * sx{k - 1}, oy - o2 * sy{k - 1}")
        add(f"    cq, sq = cos(q[{k}]), sin(q[{k}])")
        add(f"    ck, sk = cp{k} * cq - sp{k} * sq, sp{k} * cq + cp{k} * sq")
        add("    ca, sa = ca * ck - sa * sk, sa * ck + ca * sk")
        add(f"    omega += qd[{k}]")
        add(f"    ex{k}, ey{k} = ca * cx{k} - sa * cy{k}, sa * cx{k} + ca * cy{k}")
        add("    o2 = omega * omega")
        add(f"    fx{k}, fy{k} = m{k} * (ox - gx - o2 * ex{k}), m{k} * (oy - gy - o2 * ey{k})")
    add("    fx = fy = torque = mc = bx = by = jc = 0.0")
    columns = []  # per joint j beyond: the names of (its subtree's Izz, first moment x, y; O_j - O_k x, y)
    for k in reversed(range(n)):
        if k + 1 < n:
            add(f"    torque += sx{k} * fy - sy{k} * fx")
            add(f"    jc += 2.0 * (sx{k} * bx + sy{k} * by) + mc * (sx{k} * sx{k} + sy{k} * sy{k})")
            add(f"    bx, by = bx + mc * sx{k}, by + mc * sy{k}")
            moved = []
            for j, cj, cbx, cby, dx, dy in columns:
                add(f"    dx{j}, dy{j} = {dx} + sx{k}, {dy} + sy{k}")
                add(f"    m{k}_{j} = {cj} + dx{j} * {cbx} + dy{j} * {cby}")
                moved.append((j, cj, cbx, cby, f"dx{j}", f"dy{j}"))
            columns = moved
        add(f"    torque += ex{k} * fy{k} - ey{k} * fx{k}")
        add(f"    fx, fy = fx + fx{k}, fy + fy{k}")
        add(f"    jc, bx, by, mc = jc + jo{k}, bx + m{k} * ex{k}, by + m{k} * ey{k}, mc + m{k}")
        add(f"    h{k} = torque")
        add(f"    m{k}_{k}, cj{k}, cbx{k}, cby{k} = jc, jc, bx, by")
        columns.append((k, f"cj{k}", f"cbx{k}", f"cby{k}", "0.0", "0.0"))
    rows = ", ".join("[" + ", ".join(f"m{min(i, j)}_{max(i, j)}" for j in range(n)) + "]" for i in range(n))
    add(f"    return [{rows}], [{', '.join(f'h{k}' for k in range(n))}]")
    return "\n".join(lines) + "\n"
