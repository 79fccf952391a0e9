"""A small adaptive L-stable integrator for the stiff chamber states beyond the paper's model."""
import math

_D = 1.0 / (2.0 + math.sqrt(2.0))
_E32 = 6.0 + math.sqrt(2.0)


def lu_factor(a):
    """(lu, pivots) of a small dense matrix by Gaussian elimination with partial pivoting."""
    n = len(a)
    m = [list(row) for row in a]
    piv = list(range(n))
    for col in range(n):
        r = max(range(col, n), key=lambda i: abs(m[i][col]))
        if m[r][col] == 0.0:
            raise ArithmeticError("singular iteration matrix")
        if r != col:
            m[col], m[r] = m[r], m[col]
            piv[col], piv[r] = piv[r], piv[col]
        for i in range(col + 1, n):
            f = m[i][col] / m[col][col]
            m[i][col] = f
            if f:
                for c in range(col + 1, n):
                    m[i][c] -= f * m[col][c]
    return m, piv


def lu_solve(lu, piv, b):
    """x with a x = b from lu_factor(a)."""
    n = len(b)
    x = [b[p] for p in piv]
    for i in range(1, n):
        x[i] -= sum(lu[i][c] * x[c] for c in range(i))
    for i in reversed(range(n)):
        x[i] = (x[i] - sum(lu[i][c] * x[c] for c in range(i + 1, n))) / lu[i][i]
    return x


def rosenbrock23_fsal_step(f, t, y, h, jac, ft, f0):
    """One step of the L-stable Rosenbrock W-method of Shampine and Reichelt (MATLAB's ode23s: second order,
    a third-order error estimate) with f0 = f(t, y) given: (y_new, error estimate, f(t + h, y_new)); the last
    is the next step's f0 (first same as last), so a step costs two evaluations of f and one factorization."""
    n, d = len(y), _D
    hd = h * d
    lu, piv = lu_factor([[(1.0 if i == j else 0.0) - hd * jac[i][j] for j in range(n)] for i in range(n)])
    k1 = lu_solve(lu, piv, [f0[i] + hd * ft[i] for i in range(n)])
    f1 = f(t + 0.5 * h, [y[i] + 0.5 * h * k1[i] for i in range(n)])
    k2 = lu_solve(lu, piv, [f1[i] - k1[i] for i in range(n)])
    k2 = [k2[i] + k1[i] for i in range(n)]
    y_new = [y[i] + h * k2[i] for i in range(n)]
    f2 = f(t + h, y_new)
    k3 = lu_solve(lu, piv, [f2[i] - _E32 * (k2[i] - f1[i]) - 2.0 * (k1[i] - f0[i]) + hd * ft[i] for i in range(n)])
    return y_new, [h / 6.0 * (k1[i] - 2.0 * k2[i] + k3[i]) for i in range(n)], f2


def _pair_solve(l00, l01, l10, l11, swap, b0, b1):
    """lu_solve for two states from rosenbrock23_pair_step's factors: its operations in its order (sum() there
    starts from 0, so 0 + x here: -0.0 becomes 0.0 as there)."""
    if swap:
        b0, b1 = b1, b0
    b1 = (b1 - (0 + l10 * b0) - 0) / l11
    return (b0 - (0 + l01 * b1)) / l00, b1


def rosenbrock23_pair_step(f, t, y, h, jac, ft, f0):
    """rosenbrock23_fsal_step for two states (a cylinder's or a motor's pair of chambers) in scalars: lu_factor's
    pivoting and elimination and lu_solve's substitutions, each operation as there and in its order, so the same
    bits (tests/test_chambers_fast.py)."""
    hd = h * _D
    a00, a01 = 1.0 - hd * jac[0][0], 0.0 - hd * jac[0][1]
    a10, a11 = 0.0 - hd * jac[1][0], 1.0 - hd * jac[1][1]
    swap = abs(a10) > abs(a00)  # max() of lu_factor: the first of the largest
    if swap:
        a00, a01, a10, a11 = a10, a11, a00, a01
    if a00 == 0.0:
        raise ArithmeticError("singular iteration matrix")
    a10 = a10 / a00
    if a10:
        a11 -= a10 * a01
    if a11 == 0.0:
        raise ArithmeticError("singular iteration matrix")
    y0, y1, ft0, ft1, f00, f01 = y[0], y[1], ft[0], ft[1], f0[0], f0[1]
    k10, k11 = _pair_solve(a00, a01, a10, a11, swap, f00 + hd * ft0, f01 + hd * ft1)
    f1 = f(t + 0.5 * h, [y0 + 0.5 * h * k10, y1 + 0.5 * h * k11])
    f10, f11 = f1[0], f1[1]
    k20, k21 = _pair_solve(a00, a01, a10, a11, swap, f10 - k10, f11 - k11)
    k20, k21 = k20 + k10, k21 + k11
    y_new = [y0 + h * k20, y1 + h * k21]
    f2 = f(t + h, y_new)
    k30, k31 = _pair_solve(a00, a01, a10, a11, swap, f2[0] - _E32 * (k20 - f10) - 2.0 * (k10 - f00) + hd * ft0,
                           f2[1] - _E32 * (k21 - f11) - 2.0 * (k11 - f01) + hd * ft1)
    return y_new, [h / 6.0 * (k10 - 2.0 * k20 + k30), h / 6.0 * (k11 - 2.0 * k21 + k31)], f2


def _controlled(step, linearize, f, y, h, atol, substep, max_steps, project, what):
    """The step-size control of the Rosenbrock integrations over [0, h]: step(t, y, dt, lin, f(t, y)) ->
    (y_new, error estimate, f(t + dt, y_new)), the linearization lin = linearize(t, y, f(t, y)) renewed at the
    start and after a rejected step, `project` applied to each accepted state. Returns (y, last substep, steps)."""
    t, dt, count = 0.0, (h if substep is None else min(substep, h)), 0
    fy = f(t, y)
    lin = None
    n = len(y)
    while h - t > 1e-15 * h:
        dt = min(dt, h - t)
        if lin is None:
            lin = linearize(t, y, fy)
        y_new, err, f_new = step(t, y, dt, lin, fy)
        e = abs(err[0]) / atol[0]
        for i in range(1, n):  # max(): the first of the largest
            ei = abs(err[i]) / atol[i]
            if ei > e:
                e = ei
        if not math.isfinite(e):
            e = 1e10
        if e <= 1.0:
            t += dt
            count += 1
            if project:
                projected = project(y_new)
                if projected != y_new:
                    y_new, f_new = projected, f(t, projected)
            y, fy = y_new, f_new
        else:
            lin = None
        dt *= min(4.0, max(0.2, 0.9 * e ** (-1.0 / 3.0))) if e > 0.0 else 4.0
        if count > max_steps or dt < 1e-14 * h:
            raise ArithmeticError(f"{what} did not converge")
    return y, dt, count


def integrate_stiff_fsal(f, y, h, atol, linearization, substep=None, project=None, max_steps=200000):
    """Advance y' = f(t, y) over t in [0, h] by the adaptive Rosenbrock W-method (ode23s; per state tolerance
    atol[i]; `project` maps each accepted state onto its admissible set) with a given linearization(t, y, f(t, y))
    -> (df/dy, df/dt) (analytic, say), formed at the start and after a rejected substep, and f evaluated only where
    the method needs it: the last stage f(t + h, y_new) of an accepted step is the
    next one's first (re-evaluated only where `project` moved the state). Returns (y, last substep, steps)."""
    one = rosenbrock23_pair_step if len(y) == 2 else rosenbrock23_fsal_step

    def step(t, y, dt, lin, fy):
        return one(f, t, y, dt, lin[0], lin[1], fy)
    return _controlled(step, linearization, f, y, h, atol, substep, max_steps, project,
                       "stiff chamber integration")


def rosenbrock23_driven_step(f, y, h, column, f0):
    """rosenbrock23_fsal_step for an autonomous system whose rates depend on y[0] alone (the rest are quadratures
    driven by it), with the Jacobian's only column `column` = df/dy0: W = I - h d J is solved in closed form.
    Returns (y_new, error estimate, f(y_new))."""
    n, hd = len(y), h * _D
    w0 = 1.0 - hd * column[0]
    if w0 == 0.0:
        raise ArithmeticError("singular iteration matrix")

    def solve(r):
        k0 = r[0] / w0
        return [k0] + [r[i] + hd * column[i] * k0 for i in range(1, n)]
    k1 = solve(f0)
    f1 = f([y[i] + 0.5 * h * k1[i] for i in range(n)])
    k2 = solve([f1[i] - k1[i] for i in range(n)])
    k2 = [k2[i] + k1[i] for i in range(n)]
    y_new = [y[i] + h * k2[i] for i in range(n)]
    f2 = f(y_new)
    k3 = solve([f2[i] - _E32 * (k2[i] - f1[i]) - 2.0 * (k1[i] - f0[i]) for i in range(n)])
    return y_new, [h / 6.0 * (k1[i] - 2.0 * k2[i] + k3[i]) for i in range(n)], f2


def integrate_driven(f, column, y, h, atol, substep=None, max_steps=200000):
    """integrate_stiff_fsal for y' = f(y) whose rates depend on y[0] alone (a stiff state and quadratures driven
    by it; column(y) = df/dy0): the same L-stable method and step control, each substep solved in closed form.
    A linear invariant of f (sum c_i f_i = 0) is kept to round-off. Returns (y, last substep, steps)."""
    def step(t, y, dt, col, fy):
        return rosenbrock23_driven_step(f, y, dt, col, fy)
    return _controlled(step, lambda t, y, fy: column(y), lambda t, y: f(y), y, h, atol, substep, max_steps, None,
                       "stiff integration")
