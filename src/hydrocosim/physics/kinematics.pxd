# Cython's augmenting declarations of kinematics.py: C doubles for the compiled build of the FMUs' core
# (hydrocosim.build); the .py stays the source, and what the pure build runs.
cimport cython
# math.sqrt, .exp, .cos ... as C's libm functions (the same ones Python's math module calls), math.inf and the
# like from Python's module; a domain error gives NaN where Python raises ValueError (the callers check
# finiteness)
from libc cimport math

@cython.locals(v0=cython.double, v1=cython.double, v2=cython.double, cq=cython.double, sq=cython.double,
               rx=cython.double, ry=cython.double, rz=cython.double, t0=cython.double, t1=cython.double,
               u0=cython.double, u1=cython.double, length=cython.double, z=cython.double, rr1=cython.double)
cpdef tuple stroke_kinematics(double q, arm, b, double d)
cpdef double rod_force(double p1, double p2, double f1, double f2)
cpdef double generalized_force(double n, double s_prime)
