# Cython's augmenting declarations of chambers.py: C doubles for the compiled build of the FMUs' core
# (hydrocosim.build); the .py stays the source, and what the pure build runs. par stays the dict of the
# parameters, each value read from it as a Python float and, where it meets a C double, taken as one (exact).
cimport cython
from . cimport fluid, valve

cpdef Py_ssize_t spool_states(dict par)
@cython.locals(n=cython.Py_ssize_t, x=cython.double, xd=cython.double)
cpdef list spool_at(spool, double u, double t, dict par)
@cython.locals(n=cython.Py_ssize_t, xd=cython.double, xdd=cython.double)
cpdef list spool_rates(spool, double u, dict par)
@cython.locals(x=cython.double)
cpdef double spool_opening(spool, double u, dict par)
@cython.locals(v1=cython.double, v2=cython.double)
cpdef (double, double) volumes(double s, dict par)
@cython.locals(p_tr=cython.double)
cpdef double _edge_flow(double area, double up, double down, double c, dict par)
cpdef double meter_pressure(double p, dict par)
cpdef object one_way(dict par)
@cython.locals(c=cython.double, a_p1=cython.double, a_1t=cython.double, a_p2=cython.double, a_2t=cython.double,
               ps=cython.double, pt=cython.double, q_p1=cython.double, q_p2=cython.double)
cpdef (double, double, double, double) edge_flow_parts(double x, double p1, double p2, dict par)
@cython.locals(q_p1=cython.double, q_1t=cython.double, q_p2=cython.double, q_2t=cython.double)
cpdef (double, double) edge_flows(double x, double p1, double p2, dict par)
@cython.locals(qv1=cython.double, qv2=cython.double, l1=cython.double, l2=cython.double, q_int=cython.double,
               r1=cython.double, r2=cython.double)
cpdef (double, double, double, double, double, double, double) _all_flows(double p1, double p2, double x, dict par)
cpdef (double, double) net_valve_inflows(double qv1, double qv2, double l1, double l2, double r1, double r2)
@cython.locals(gi=cython.double)
cpdef (double, double) net_inflow_slopes(double g1, double g2, double p1, double p2, dict par)
cpdef double bulk_modulus(double p, dict par)
cpdef double bulk_modulus_slope(double p, dict par)
@cython.locals(p1=cython.double, p2=cython.double, qv1=cython.double, qv2=cython.double, l1=cython.double,
               l2=cython.double, _=cython.double, r1=cython.double, r2=cython.double, n1=cython.double,
               n2=cython.double, vol1=cython.double, vol2=cython.double, dp1=cython.double, dp2=cython.double)
cpdef list chamber_rates(p, double s, double sd, spool, double u, dict par)
@cython.locals(ps=cython.double, floor=cython.double, p_tr=cython.double, dtr=cython.double, d_up=cython.double,
               d_area=cython.double)
cpdef (double, double) _edge_slopes(double area, double up, double down, double c, dict par)
@cython.locals(c=cython.double, a_p1=cython.double, a_1t=cython.double, a_p2=cython.double, a_2t=cython.double,
               ps=cython.double, pt=cython.double, m1=cython.double, m2=cython.double)
cpdef tuple edge_slope_parts(double x, double p1, double p2, dict par)
@cython.locals(k1=cython.double, k2=cython.double)
cpdef (double, double, double, double) edge_flow_slopes(double x, double p1, double p2, dict par)
@cython.locals(p1=cython.double, p2=cython.double, x=cython.double, qv1=cython.double, qv2=cython.double,
               l1=cython.double, l2=cython.double, _=cython.double, r1=cython.double, r2=cython.double,
               vol1=cython.double, vol2=cython.double, g1=cython.double, g2=cython.double, dx1=cython.double,
               dx2=cython.double, gi=cython.double, n1=cython.double, n2=cython.double, dn11=cython.double,
               dn22=cython.double, e1=cython.double, e2=cython.double, de1=cython.double, de2=cython.double,
               xd=cython.double, pv=cython.double, i=cython.Py_ssize_t, pi=cython.double, rate=cython.double)
cpdef tuple chamber_linearization(p, double s, double sd, spool, double u, dict par)
cpdef list project(p, dict par)

# the balance a step of the W-method integrates: its methods C calls of the functions above
@cython.final
cdef class HeldBalance:
    cdef public double s, sd, u
    cdef public object spool
    cdef public dict par
    cpdef list rates(self, double t, p)
    cpdef tuple linearization(self, double t, p, f)
    cpdef list project(self, p)
