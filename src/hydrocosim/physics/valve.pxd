# Cython's augmenting declarations of valve.py: C doubles for the compiled build of the FMUs' core
# (hydrocosim.build); the .py stays the source, and what the pure build runs. The spool's response (complex
# arithmetic, an order that is a number of either type) stays as it is, every value a Python object.
cimport cython
# math.sqrt as C's libm function (the one Python's math module calls)
from libc cimport math

@cython.locals(dp=cython.double)
cpdef double regularized_orifice_flow(double coefficient, double p_up, double p_down, double p_transition)
@cython.locals(d_h=cython.double)
cpdef double transition_pressure(double area, double mu, double rho, double nu, double re_crit)
cpdef double edge_coefficient(double mu, double rho, double q_rated, double u_rated, double dp_rated)
cpdef (double, double, double, double) edge_areas(double x, double overlap)
cpdef double bypass_area(double x, double area, double closing)
cpdef double saturate(double x, double limit)
@cython.locals(dp=cython.double, r2=cython.double)
cpdef double regularized_orifice_slope(double coefficient, double p_up, double p_down, double p_transition)
@cython.locals(dp=cython.double, r2=cython.double)
cpdef double regularized_orifice_transition_slope(double coefficient, double p_up, double p_down,
                                                  double p_transition)
cpdef double saturation_slope(double x, double limit)
