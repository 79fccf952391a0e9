# Cython's augmenting declarations of stiff.py for the compiled build of the FMUs' core (hydrocosim.build): the
# two-state W-method step in C doubles, and the step control's time and counts; the general n-state step as it is,
# every value a Python object (the pure module's arithmetic and errors). The .py stays the source, and what the
# pure build runs.
cimport cython

cdef (double, double) _pair_solve(double l00, double l01, double l10, double l11, bint swap, double b0, double b1)
@cython.locals(hd=cython.double, a00=cython.double, a01=cython.double, a10=cython.double, a11=cython.double,
               swap=cython.bint, y0=cython.double, y1=cython.double, ft0=cython.double, ft1=cython.double,
               f00=cython.double, f01=cython.double, k10=cython.double, k11=cython.double, f10=cython.double,
               f11=cython.double, k20=cython.double, k21=cython.double, k30=cython.double, k31=cython.double)
cpdef tuple rosenbrock23_pair_step(f, double t, y, double h, jac, ft, f0)
# the step control's time and counts in C; the error e a Python float (its power e ** (-1/3) Python's, which Cython's
# power of two doubles is not in general)
@cython.locals(t=cython.double, dt=cython.double, count=cython.Py_ssize_t, n=cython.Py_ssize_t, i=cython.Py_ssize_t)
cpdef tuple _controlled(step, linearize, f, y, double h, atol, substep, Py_ssize_t max_steps, project, what)
