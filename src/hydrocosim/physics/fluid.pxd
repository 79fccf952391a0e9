# Cython's augmenting declarations of fluid.py: C doubles for the compiled build of the FMUs' core
# (hydrocosim.build); the .py stays the source, and what the pure build runs.
cimport cython
# math.exp as C's libm function (the one Python's math module calls)
from libc cimport math

# kappa stays a Python object: (p_atm / p) ** (1 / kappa) is then Python's float power, as in the pure module (Cython's
# own power of two doubles takes products for whole exponents)
@cython.locals(inv=cython.double, air=cython.double, oil=cython.double, x=cython.double)
cpdef double effective_bulk_modulus(double p, double e_fluid, double air_fraction, double p_atm, kappa,
                                    double e_line)
@cython.locals(q_int=cython.double)
cpdef (double, double, double) leakage_flows(double p1, double p2, double p_tank, double g_int, double g_ext1, double g_ext2)
cpdef double relief_flow(double p, double p_crack, double conductance)
cpdef double cavitation_rate(double p, double rate, double p_vapor)
@cython.locals(e=cython.double, air=cython.double, oil=cython.double, x=cython.double, g=cython.double,
               d_inv=cython.double)
cpdef double effective_bulk_modulus_slope(double p, double e_fluid, double air_fraction, double p_atm, kappa,
                                          double e_line)
cpdef double relief_slope(double p, double p_crack, double conductance)
