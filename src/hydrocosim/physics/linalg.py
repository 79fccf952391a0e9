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
    low = [[0.0] * n for _ in range(n)]
    for i in range(n):
        for j in range(i + 1):
            s = a[i][j] - sum(low[i][k] * low[j][k] for k in range(j))
            if i == j:
                if not s > 0.0:
                    raise ValueError("matrix is not positive definite")
                low[i][i] = math.sqrt(s)
            else:
                low[i][j] = s / low[j][j]
    return low


def cholesky_substitute(low, b):
    """Solve L L^T x = b by forward and back substitution with a cholesky_factor L."""
    n = len(b)
    y = [0.0] * n
    for i in range(n):
        y[i] = (b[i] - sum(low[i][k] * y[k] for k in range(i))) / low[i][i]
    x = [0.0] * n
    for i in reversed(range(n)):
        x[i] = (y[i] - sum(low[k][i] * x[k] for k in range(i + 1, n))) / low[i][i]
    return x


def cholesky_solve(a, b):
    """Solve a x = b for a symmetric positive definite n x n matrix a (list of rows)."""
    return cholesky_substitute(cholesky_factor(a), b)
