# Cython's augmenting declarations of rod.py: C doubles for the compiled build of the FMUs' core
# (hydrocosim.build); the .py stays the source, and what the pure build runs.
cimport cython
# math.exp and math.tanh as C's libm functions (the ones Python's math module calls)
from libc cimport math

cpdef double end_stop_force(double s, double sd, double s_min, double s_max, double k, double c)
@cython.locals(peak=cython.double, dry=cython.double)
cpdef double friction_force(double sd, double b_visc, double f_coulomb, double f_static, double v_stribeck,
                            double v_slip)
@cython.locals(peak=cython.double, g=cython.double, level=cython.double, dlevel=cython.double, th=cython.double)
cpdef double friction_slope(double sd, double b_visc, double f_coulomb, double f_static, double v_stribeck,
                            double v_slip)
cpdef double end_stop_damping(double s, double sd, double s_min, double s_max, double k, double c)
cpdef double end_stop_damping_slope(double s, double sd, double s_min, double s_max, double k, double c)
@cython.locals(lo=cython.double, hi=cython.double, f0=cython.double, df0=cython.double, slope0=cython.double,
               v=cython.double, f=cython.double, df=cython.double, g=cython.double, f1=cython.double,
               df1=cython.double, g1=cython.double, slope=cython.double, step=cython.double, nxt=cython.double)
cpdef double dissipative_kick(double v_free, double weight, force)

# the force a kick under the rod's friction and stops takes: its arguments C doubles, its calls C calls
@cython.final
cdef class JointDamping:
    cdef public double s, sp, b_visc, f_coulomb, f_static, v_stribeck, v_slip, s_min, s_max, k, c
    cdef public bint stops
    @cython.locals(sp=cython.double, sd=cython.double, n=cython.double, dn=cython.double)
    cpdef tuple at(self, double rate)
