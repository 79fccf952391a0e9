# Cython's augmenting declarations of integrators.py: C doubles for the compiled build of the FMUs' core
# (hydrocosim.build); the .py stays the source, and what the pure build runs.
cimport cython
# math.sqrt, .exp, .cos ... as C's libm functions (the same ones Python's math module calls), math.inf and the
# like from Python's module; a domain error gives NaN where Python raises ValueError (the callers check
# finiteness)
from libc cimport math

@cython.locals(hh=cython.double, h6=cython.double)
cpdef tuple rk43_step(f, double t, y, double h, k1)
@cython.locals(t_end=cython.double, dt=cython.double, wanted=cython.double, total=cython.double, e=cython.double,
               a=cython.double, b=cython.double, proposed=cython.double,
               grown=cython.double, count=cython.Py_ssize_t, n=cython.Py_ssize_t)
cpdef tuple integrate_rk43(f, double t, y, double h, double rtol, double atol, substep=*, max_steps=*)
