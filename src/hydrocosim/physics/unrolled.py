"""The planar recursion of eq. 7 (dynamics.planar_mass_and_bias) unrolled for a chain of n links.

For a given n the loops over the links have a known length, so the recursion can be written as straight
line code: every per-link quantity a local variable, no tuples built and taken apart, no inner loops. The
source is generated once per n from the same formulas in the same order as the loop (so the results are
the same to the last bit, signed zeros included; tests/test_dynamics_fast.py checks it), compiled, and
kept. It takes half the time of the loop for three links.

The state's rate (planar_rate_and_terms_for) is the same recursion followed by the Cholesky factor of M and the
solve for q'' (physics.linalg's cholesky_factor and cholesky_substitute, written out in their order): one call per
stage of the mechanism's integration where there were four.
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
    return generated("planar_mass_and_bias", planar_source, n)


@functools.cache
def planar_rate_and_terms_for(n):
    """planar_rate_and_terms(chain, y, tau, gravity) -> (y' = (q', q''), L, h) for chains of n links, unrolled
    (eq. 7 with M = L L^T): in an FMU of the compiled build, this same source compiled with C doubles."""
    return generated("planar_rate_and_terms", planar_rate_source, n)


def generated(name, source, n):
    """The function `name` that source(n) defines: the compiled build's <name>_<n> where the FMU's core has it, else
    the source compiled here."""
    compiled = getattr(sys.modules.get(f"{__package__}.{COMPILED}"), f"{name}_{n}", None)
    if compiled is not None:
        return compiled
    namespace = {"math": math}
    exec(compile(source(n), f"<{name}, {n} links>", "exec"), namespace)  # noqa: S102
    return namespace[name]


def planar_source(n):
    """The source of the unrolled recursion for n links, returning (M, h)."""
    rows = ", ".join("[" + ", ".join(mass_entry(i, j) for j in range(n)) + "]" for i in range(n))
    lines = ["def planar_mass_and_bias(chain, q, qd, gravity):"] + recursion_lines(n, "q[{}]", "qd[{}]")
    lines.append(f"    return [{rows}], [{', '.join(f'h{k}' for k in range(n))}]")
    return "\n".join(lines) + "\n"


def planar_rate_source(n):
    """The source of the unrolled rate for n links, returning (y', L, h): the recursion, then M = L L^T row by
    row (cholesky_factor), L z = Q - h forward and L^T q'' = z back (cholesky_substitute)."""
    lines = ["def planar_rate_and_terms(chain, y, tau, gravity):", "    sqrt = math.sqrt"]
    lines += recursion_lines(n, "y[{}]", "y[{}]", offset=n)
    add = lines.append
    low = [[f"l{i}_{j}" if j <= i else "0.0" for j in range(n)] for i in range(n)]
    for i in range(n):
        for j in range(i):
            add(f"    l{i}_{j} = ({' - '.join([mass_entry(i, j)] + [f'l{i}_{k} * l{j}_{k}' for k in range(j)])})"
                f" / l{j}_{j}")
        add(f"    s = {' - '.join([mass_entry(i, i)] + [f'l{i}_{k} * l{i}_{k}' for k in range(i)])}")
        add("    if not s > 0.0:")
        add('        raise ValueError("matrix is not positive definite")')
        add(f"    l{i}_{i} = sqrt(s)")
    for i in range(n):
        add(f"    z{i} = ({' - '.join([f'(tau[{i}] - h{i})'] + [f'l{i}_{k} * z{k}' for k in range(i)])}) / l{i}_{i}")
    for i in reversed(range(n)):
        add(f"    a{i} = ({' - '.join([f'z{i}'] + [f'l{k}_{i} * a{k}' for k in range(i + 1, n)])}) / l{i}_{i}")
    rates = ", ".join([f"y[{n + k}]" for k in range(n)] + [f"a{k}" for k in range(n)])
    rows = ", ".join("[" + ", ".join(row) + "]" for row in low)
    add(f"    return [{rates}], [{rows}], [{', '.join(f'h{k}' for k in range(n))}]")
    return "\n".join(lines) + "\n"


def mass_entry(i, j):
    """The local holding M_ij (the recursion fills the upper triangle)."""
    return f"m{min(i, j)}_{max(i, j)}"


def recursion_lines(n, q, qd, offset=0):
    """The body of the unrolled recursion: the forward pass (each link's centre of mass and its force
    m (a_C - g)), then the backward pass (the subtree's force, moment, first moment and Izz moved from joint to
    joint, and M_kj for the joints beyond); q and qd format joint k's angle and rate (qd's at k + offset)."""
    lines = ["    cos, sin = math.cos, math.sin",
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
        add(f"    cq, sq = cos({q.format(k)}), sin({q.format(k)})")
        add(f"    ck, sk = cp{k} * cq - sp{k} * sq, sp{k} * cq + cp{k} * sq")
        add("    ca, sa = ca * ck - sa * sk, sa * ck + ca * sk")
        add(f"    omega += {qd.format(k + offset)}")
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
    return lines
