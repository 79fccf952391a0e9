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
@cython.locals(a0=cython.double, a1=cython.double, a2=cython.double, l0=cython.double, l1=cython.double,
               l2=cython.double, b0=cython.double, b1=cython.double, b2=cython.double, c00=cython.double,
               c01=cython.double, c02=cython.double, c10=cython.double, c11=cython.double, c12=cython.double,
               c20=cython.double, c21=cython.double, c22=cython.double, w0=cython.double, w1=cython.double,
               w2=cython.double, cq=cython.double, sq=cython.double, ms=cython.double, mc=cython.double,
               m00=cython.double, m01=cython.double, m02=cython.double, m10=cython.double, m11=cython.double,
               m12=cython.double, m20=cython.double, m21=cython.double, m22=cython.double, d00=cython.double,
               d01=cython.double, d02=cython.double, d10=cython.double, d11=cython.double, d12=cython.double,
               d20=cython.double, d21=cython.double, d22=cython.double, r0=cython.double, r1=cython.double,
               r2=cython.double, length=cython.double, t0=cython.double, t1=cython.double, t2=cython.double)
cpdef tuple cylinder_kinematics(double q, a, L, b, double d, c=*)
