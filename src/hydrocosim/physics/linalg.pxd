# Cython's augmenting declarations of linalg.py: C doubles for the compiled build of the FMUs' core
# (hydrocosim.build); the .py stays the source, and what the pure build runs.
cimport cython
# math.sqrt, .exp, .cos ... as C's libm functions (the same ones Python's math module calls), math.inf and the
# like from Python's module; a domain error gives NaN where Python raises ValueError (the callers check
# finiteness)
from libc cimport math

@cython.locals(a00=cython.double, a10=cython.double, a11=cython.double, a20=cython.double, a21=cython.double,
               a22=cython.double, l00=cython.double, l10=cython.double, l20=cython.double, s=cython.double,
               l11=cython.double, l21=cython.double)
cpdef list cholesky_factor3(a)
@cython.locals(l00=cython.double, l10=cython.double, l11=cython.double, l20=cython.double, l21=cython.double,
               l22=cython.double, y0=cython.double, y1=cython.double, x2=cython.double, x1=cython.double)
cpdef list cholesky_substitute3(low, b)
@cython.locals(l00=cython.double, l10=cython.double, l11=cython.double, l20=cython.double, l21=cython.double,
               l22=cython.double, x00=cython.double, x11=cython.double, x22=cython.double, x10=cython.double,
               x21=cython.double, x20=cython.double)
cpdef list inverse_diagonal3(low)
