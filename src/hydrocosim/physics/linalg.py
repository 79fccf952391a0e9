"""Small dense linear algebra on tuples and lists (3-vectors, 3x3 and n x n matrices)."""
import math


def add(a, b):
    """a + b for 3-vectors."""
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def sub(a, b):
    """a - b for 3-vectors."""
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def scale(k, a):
    """k a for a scalar k and a 3-vector a."""
    return (k * a[0], k * a[1], k * a[2])


def dot(a, b):
    """a . b for 3-vectors."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross(a, b):
    """a x b for 3-vectors."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def norm(a):
    """Euclidean length of a 3-vector."""
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


def matvec(m, v):
    """m v for a 3x3 matrix m (tuple of rows) and a 3-vector v."""
    return (dot(m[0], v), dot(m[1], v), dot(m[2], v))


def tmatvec(m, v):
    """m^T v for a 3x3 matrix m and a 3-vector v."""
    return (
        m[0][0] * v[0] + m[1][0] * v[1] + m[2][0] * v[2],
        m[0][1] * v[0] + m[1][1] * v[1] + m[2][1] * v[2],
        m[0][2] * v[0] + m[1][2] * v[1] + m[2][2] * v[2],
    )


def matmul(a, b):
    """a b for 3x3 matrices."""
    bt = transpose(b)
    return tuple(tuple(dot(row, col) for col in bt) for row in a)


def transpose(m):
    """m^T for a 3x3 matrix."""
    return ((m[0][0], m[1][0], m[2][0]), (m[0][1], m[1][1], m[2][1]), (m[0][2], m[1][2], m[2][2]))


def madd(a, b):
    """a + b for 3x3 matrices."""
    return tuple(tuple(a[i][j] + b[i][j] for j in range(3)) for i in range(3))


def rotate_inertia(r, i):
    """R I R^T: an inertia tensor given in a child frame, expressed in the parent frame."""
    return matmul(matmul(r, i), transpose(r))


def point_mass_inertia(m, c):
    """m (|c|^2 E - c c^T): the parallel-axis term of mass m at offset c."""
    cc = dot(c, c)
    return tuple(
        tuple(m * ((cc if i == j else 0.0) - c[i] * c[j]) for j in range(3)) for i in range(3)
    )


def cholesky_factor(a):
    """The lower-triangular L with a = L L^T, for a symmetric positive definite matrix a (list of rows)."""
    n = len(a)
    if n == 3:
        return cholesky_factor3(a)
    low = []
    for i in range(n):
        ai, row = a[i], [0.0] * n
        for j in range(i):
            lj = low[j]
            s = ai[j]
            for k in range(j):
                s -= row[k] * lj[k]
            row[j] = s / lj[j]
        s = ai[i]
        for k in range(i):
            s -= row[k] * row[k]
        if not s > 0.0:
            raise ValueError("matrix is not positive definite")
        row[i] = math.sqrt(s)
        low.append(row)
    return low


def cholesky_substitute(low, b):
    """Solve L L^T x = b by forward and back substitution with a cholesky_factor L."""
    n = len(b)
    if n == 3:
        return cholesky_substitute3(low, b)
    y = [0.0] * n
    for i in range(n):
        row = low[i]
        s = b[i]
        for k in range(i):
            s -= row[k] * y[k]
        y[i] = s / row[i]
    x = y
    for i in reversed(range(n)):
        s = y[i]
        for k in range(i + 1, n):
            s -= low[k][i] * x[k]
        x[i] = s / low[i][i]
    return x


def cholesky_factor3(a):
    """cholesky_factor of a 3x3 matrix, written out."""
    (a00, _, _), (a10, a11, _), (a20, a21, a22) = a
    if not a00 > 0.0:
        raise ValueError("matrix is not positive definite")
    l00 = math.sqrt(a00)
    l10, l20 = a10 / l00, a20 / l00
    s = a11 - l10 * l10
    if not s > 0.0:
        raise ValueError("matrix is not positive definite")
    l11 = math.sqrt(s)
    l21 = (a21 - l20 * l10) / l11
    s = a22 - l20 * l20 - l21 * l21
    if not s > 0.0:
        raise ValueError("matrix is not positive definite")
    return [[l00, 0.0, 0.0], [l10, l11, 0.0], [l20, l21, math.sqrt(s)]]


def cholesky_substitute3(low, b):
    """cholesky_substitute for a 3x3 factor, written out."""
    (l00, _, _), (l10, l11, _), (l20, l21, l22) = low
    y0 = b[0] / l00
    y1 = (b[1] - l10 * y0) / l11
    x2 = (b[2] - l20 * y0 - l21 * y1) / l22 / l22
    x1 = (y1 - l21 * x2) / l11
    return [(y0 - l10 * x1 - l20 * x2) / l00, x1, x2]


def inverse_diagonal3(low):
    """inverse_diagonal for a 3x3 factor, written out."""
    (l00, _, _), (l10, l11, _), (l20, l21, l22) = low
    x00, x11, x22 = 1.0 / l00, 1.0 / l11, 1.0 / l22
    x10, x21 = -l10 * x00 * x11, -l21 * x11 * x22
    x20 = -(l20 * x00 + l21 * x10) * x22
    return [x00 * x00 + x10 * x10 + x20 * x20, x11 * x11 + x21 * x21, x22 * x22]


def inverse_diagonal(low):
    """diag (L L^T)^-1 for a cholesky_factor L: sum over i of (L^-1)_ik^2, with L^-1 by forward substitution."""
    n = len(low)
    if n == 3:
        return inverse_diagonal3(low)
    inv = [[0.0] * n for _ in range(n)]  # L^-1, lower triangular
    for i in range(n):
        row, out = low[i], inv[i]
        d = 1.0 / row[i]
        out[i] = d
        for j in range(i):
            s = 0.0
            for k in range(j, i):
                s -= row[k] * inv[k][j]
            out[j] = s * d
    return [sum(inv[i][k] * inv[i][k] for i in range(k, n)) for k in range(n)]


def cholesky_solve(a, b):
    """Solve a x = b for a symmetric positive definite n x n matrix a (list of rows)."""
    return cholesky_substitute(cholesky_factor(a), b)
