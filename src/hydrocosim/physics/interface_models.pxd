# Cython's augmenting declarations of interface_models.py: C doubles for the compiled build of the FMUs' core
# (hydrocosim.build); the .py stays the source, and what the pure build runs.
cimport cython

@cython.locals(n=cython.Py_ssize_t, k=cython.Py_ssize_t, stiffness=cython.double, damping=cython.double,
               rate=cython.double, t0=cython.double, q=cython.double, q0=cython.double, qd=cython.double,
               qd0=cython.double)
cpdef list impedance_torques(tau, imp, double dt, y, y0)
