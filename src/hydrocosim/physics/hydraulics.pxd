# Cython's augmenting declarations of hydraulics.py: C doubles for the compiled build of the FMUs' core
# (hydrocosim.build); the .py stays the source, and what the pure build runs.
cimport cython
# math.sqrt, .exp, .cos ... as C's libm functions (the same ones Python's math module calls), math.inf and the
# like from Python's module; a domain error gives NaN where Python raises ValueError (the callers check
# finiteness)
from libc cimport math

cpdef double signed_sqrt(double x)
cpdef double orifice_flow(double area, double p_up, double p_down, double mu, double rho)
cpdef tuple valve_sources(double u, double p_supply, double p_tank)
cpdef tuple valve_flows(double u, double p1, double p2, double p_supply, double p_tank, double mu, double rho)
@cython.locals(g=cython.double, k=cython.double, d1=cython.double, d2=cython.double)
cpdef tuple valve_interface(double u, double p1, double p2, double p_supply, double p_tank, double mu, double rho,
                            double dp_min=*)
cpdef tuple chamber_volumes(double s, double v1, double v2, double f1, double f2)
cpdef double orifice_conductance(double area, double p_src, double p, double mu, double rho, double dp_min=*)
@cython.locals(x=cython.double, w=cython.double, c=cython.double)
cpdef tuple relaxation_weights(double rate, double h)
@cython.locals(e1=cython.double, e2=cython.double, v1=cython.double, v2=cython.double, f1=cython.double,
               f2=cython.double, g1=cython.double, g2=cython.double, q1=cython.double, q2=cython.double,
               ramp1=cython.double, accel1=cython.double, ramp2=cython.double, accel2=cython.double,
               k1=cython.double, k2=cython.double, damp=cython.double, rate=cython.double)
cpdef tuple relaxing_chambers(moduli, vols, areas, conductances, inflows, double h, double s_prime)
cpdef double locked_chamber_energy(double p, double vol, double e)
cpdef double _log1p_defect(double b)
cpdef double _expm1_defect(double v, double e)
@cython.locals(b=cython.double)
cpdef double branch_end_time(double y0, double rate, double k, double w)
@cython.locals(z0=cython.double, q=cython.double, c=cython.double, root=cython.double, v=cython.double,
               hi=cython.double, lo=cython.double, tol=cython.double, e=cython.double, y=cython.double,
               g=cython.double, new=cython.double, dy=cython.double, count=cython.int)
cpdef tuple _branch_advance(double y0, double t, double rate, double k, double w, double scale)
@cython.locals(x=cython.double, sigma=cython.double, y0=cython.double, wb=cython.double, scale=cython.double,
               t=cython.double, t0=cython.double, d=cython.double)
cpdef double chamber_step_exact(double p, double h, double rate, double k, double p_src, double w, counts=*)
