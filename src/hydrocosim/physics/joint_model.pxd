# Cython's augmenting declarations of joint_model.py: C doubles for the compiled build of the FMUs' core
# (hydrocosim.build); the .py stays the source, and what the pure build runs.
cimport cython
# math.sqrt as C's libm function (the one Python's math module calls)
from libc cimport math

cpdef double paper_kick(double qd, double w, double free, double minv, double p1, double p2, double f1, double f2,
                        double sp)
@cython.locals(f1=cython.double, f2=cython.double, v1=cython.double, v2=cython.double, e=cython.double,
               mu=cython.double, rho=cython.double, p_supply=cython.double, p_tank=cython.double,
               src1=cython.double, src2=cython.double, k=cython.double, dt=cython.double, w=cython.double,
               s=cython.double, qd_half=cython.double, q_mid=cython.double, vol1=cython.double, vol2=cython.double,
               sd=cython.double, _=cython.Py_ssize_t)
cpdef tuple paper_substeps(double h, Py_ssize_t n, double q, double qd, double sp, double p1, double p2, double free,
                           double minv, geometry, chambers, double u)
