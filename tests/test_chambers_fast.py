"""The fast chamber cores: the exact held-input step of the paper's balance (hydraulics.chamber_step_exact)
and the analytic linearization of the general balance (chambers.chamber_linearization) with the FSAL
Rosenbrock integration (stiff.integrate_stiff_fsal).

References are independent: scipy's Radau at rtol 1e-12, closed forms of the trivial cases, the semigroup
property of an exact flow, central finite differences of chamber_rates, and the old adaptive TR-BDF2 core
(hydraulics.integrate_chamber) for the substep counts on the seed's inputs.
"""
import math
import random

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from hydrocosim import integrator_checks as checks
from hydrocosim.models.hydraulic_cylinder import variables as cylinder_variables
from hydrocosim.physics import chambers, stiff
from hydrocosim.physics import hydraulics as hy
from hydrocosim.physics import kinematics as kin

P_SUPPLY, P_TANK = 1.5e6, 1e5
F1, F2 = 3.14e-4, 2.34e-4
RATE = 1.3e9 / 8.06e-5  # E / V1 of the seed's G1 at mid-stroke
K_MAX = 0.7 * 1e-6 * math.sqrt(2.0 / 800.0)  # mu U sqrt(2/rho) at the seed's peak opening


def radau(p0, h, rate, k, p_src, w):
    def f(t, y):
        x = p_src - y[0]
        return [rate * (k * math.copysign(math.sqrt(abs(x)), x) + w)]
    sol = solve_ivp(f, (0.0, h), [p0], method="Radau", rtol=1e-12, atol=1e-6)
    assert sol.success
    return sol.y[0, -1]


# (label, p0, h, rate, k, p_src, w): held inputs of one chamber over one step
CASES = [
    ("fill from tank, rod extending (w < 0)", 1e5, 1e-3, RATE, K_MAX, P_SUPPLY, -F1 * 0.02),
    ("fill, rod retracting (w > 0): p passes p_src", 1.2e6, 1e-3, RATE, K_MAX, P_SUPPLY, F1 * 0.2),
    ("fill, small opening, slow", 2e5, 1e-3, RATE, 0.05 * K_MAX, P_SUPPLY, -F1 * 1e-3),
    ("above supply, pushed back below it (w < 0)", 1.6e6, 1e-3, RATE, K_MAX, P_SUPPLY, -F1 * 0.3),
    ("above supply, settling above it (w > 0)", 2.5e6, 1e-3, RATE, K_MAX, P_SUPPLY, F1 * 0.05),
    ("drain to tank, chamber shrinking (w > 0)", 8e5, 1e-3, RATE, K_MAX, P_TANK, F2 * 0.05),
    ("drain, chamber growing (w < 0): p falls below tank", 1.5e5, 1e-3, RATE, K_MAX, P_TANK, -F2 * 0.2),
    ("below tank, refilled from it (w = 0)", 5e4, 5e-4, RATE, K_MAX, P_TANK, 0.0),
    ("fill, w = 0: reaches p_src in finite time and stays", 1e6, 1e-3, RATE, K_MAX, P_SUPPLY, 0.0),
    ("at p_src exactly, w > 0", P_SUPPLY, 1e-3, RATE, K_MAX, P_SUPPLY, F1 * 0.01),
    ("at p_src exactly, w < 0", P_SUPPLY, 1e-3, RATE, K_MAX, P_SUPPLY, -F1 * 0.01),
    ("stiff: small chamber, many time constants", 1e5, 1e-3, 50 * RATE, K_MAX, P_SUPPLY, -F1 * 0.05),
    ("valve shut (u = 0), w > 0", 3e5, 1e-3, RATE, 0.0, P_SUPPLY, F1 * 0.01),
    ("valve shut (u = 0), w < 0", 3e5, 1e-3, RATE, 0.0, P_TANK, -F1 * 0.01),
]


@pytest.mark.parametrize("label, p0, h, rate, k, p_src, w", CASES, ids=[c[0] for c in CASES])
def test_exact_step_against_radau(label, p0, h, rate, k, p_src, w):
    """Measured: within 7e-7 Pa of Radau at rtol 1e-12 over these cases; the old TR-BDF2 core at the FMU's
    default tolerance (1.5e-4 Pa per substep) is off by up to 3.3e-2 Pa here, so 1e-4 Pa tells them apart."""
    ref = radau(p0, h, rate, k, p_src, w)
    p = hy.chamber_step_exact(p0, h, rate, k, p_src, w)
    assert abs(p - ref) <= 1e-4, (p, ref)
    if k == 0.0:
        assert p == pytest.approx(p0 + h * rate * w, rel=1e-15)


def test_exact_step_crosses_p_src_on_the_predicted_side():
    """Where w' = sign(p_src - p) w >= 0 the chamber reaches p_src after t0 = branch_end_time; past it, it
    continues on the other side (w != 0) or stays at p_src (w = 0)."""
    p0, w = 1.2e6, F1 * 0.2
    y0 = math.sqrt(P_SUPPLY - p0)
    t0 = hy.branch_end_time(y0, RATE, K_MAX, w)
    assert 0.0 < t0 < 1e-3
    assert hy.chamber_step_exact(p0, 0.99 * t0, RATE, K_MAX, P_SUPPLY, w) < P_SUPPLY
    assert hy.chamber_step_exact(p0, 1.01 * t0, RATE, K_MAX, P_SUPPLY, w) > P_SUPPLY
    assert abs(radau(p0, t0, RATE, K_MAX, P_SUPPLY, w) - P_SUPPLY) < 1e-3
    t0 = hy.branch_end_time(y0, RATE, K_MAX, 0.0)  # w = 0: 2 y0 / (rate k), then at rest
    assert t0 == pytest.approx(2.0 * y0 / (RATE * K_MAX), rel=1e-15)
    assert hy.chamber_step_exact(p0, 1.5 * t0, RATE, K_MAX, P_SUPPLY, 0.0) == P_SUPPLY


def test_exact_step_closed_forms():
    """w = 0: y = sqrt|p_src - p| falls linearly, y = y0 - rate k t / 2; at the equilibrium y* = -w'/k the
    pressure stays; u = 0: linear."""
    rng = random.Random(4)
    for _ in range(200):
        p_src = rng.choice((P_SUPPLY, P_TANK))
        p0 = rng.uniform(0.0, 3e6)
        rate, k = 10 ** rng.uniform(11, 14), K_MAX * 10 ** rng.uniform(-3, 0)
        y0, sigma = math.sqrt(abs(p_src - p0)), math.copysign(1.0, p_src - p0)
        h = rng.uniform(0.0, 1.0) * 2.0 * y0 / (rate * k)  # before p_src is reached
        y = y0 - 0.5 * rate * k * h
        assert hy.chamber_step_exact(p0, h, rate, k, p_src, 0.0) == pytest.approx(p_src - sigma * y * y,
                                                                                   rel=1e-12, abs=1e-9)
        w = -sigma * k * y0  # y0 is the equilibrium
        assert hy.chamber_step_exact(p0, 1e-3, rate, k, p_src, w) == pytest.approx(p0, rel=1e-12, abs=1e-9)
        w = rng.uniform(-1e-4, 1e-4)
        assert hy.chamber_step_exact(p0, 1e-3, rate, 0.0, p_src, w) == p0 + 1e-3 * rate * w


def test_exact_step_is_a_flow_and_monotone():
    """An exact solution composes: two half steps give the full step; and it keeps the order of start
    pressures (a scalar ODE's trajectories cannot cross). Over a wide random range of inputs, each of u,
    w either sign or zero, and start pressures on both sides of p_src."""
    rng = random.Random(11)
    worst = 0.0
    iterations = []
    for i in range(3000):
        p_src = rng.choice((P_SUPPLY, P_TANK, 2e7))
        rate = 10 ** rng.uniform(10, 15)
        k = 0.0 if i % 13 == 0 else K_MAX * 10 ** rng.uniform(-4, 2)
        w = 0.0 if i % 7 == 0 else rng.uniform(-1, 1) * 10 ** rng.uniform(-8, -3)
        p0 = p_src if i % 11 == 0 else rng.uniform(-0.2, 2.0) * p_src
        h = 10 ** rng.uniform(-6, -2)
        full = hy.chamber_step_exact(p0, h, rate, k, p_src, w, iterations)
        half = hy.chamber_step_exact(hy.chamber_step_exact(p0, 0.5 * h, rate, k, p_src, w), 0.5 * h, rate, k,
                                     p_src, w)
        scale = abs(p_src) + abs(p0) + abs(h * rate * w)
        worst = max(worst, abs(full - half) / scale)
        assert abs(full - half) <= 1e-12 * scale, (p0, h, rate, k, p_src, w, full, half)
        other = hy.chamber_step_exact(p0 + 1e-3 * p_src, h, rate, k, p_src, w)
        assert other >= full - 1e-12 * scale
    assert worst < 1e-12  # measured: 1.4e-14
    assert max(iterations) <= 16 and np.mean(iterations) < 4.5  # measured: mean 3.0, max 10


# ------------------------------------------------------------------ the seed's substeps, old core vs new

def seed_g1_inputs(reference):
    """(u, s, sd) of G1 on the seed's 1 ms grid, from the monolithic reference's q1, qd1."""
    a, L, b, d = (0.25, 0.0, 0.0), (0.0, 0.0, 0.0), (0.25, 0.0, 0.0), 0.395
    t = reference["time"]
    q, qd = reference["arm.q[1]"], reference["arm.qd[1]"]
    u = np.where(t <= 1.0, 2e-6 * t / 2.0, np.where(t <= 2.0, 2e-6 * (1.0 - t / 2.0), 0.0))
    s_sd = [kin.cylinder_kinematics(qi, a, L, b, d) for qi in q]
    return t, u, np.array([x[0] for x in s_sd]), np.array([x[1] for x in s_sd]) * qd


def test_substeps_on_the_seed_open_valve_steps(seed_reference):
    """G1's chambers over the seed's open-valve steps (held s, s' per step, u at the step end as the
    Gauss-Seidel master gives it): the old adaptive TR-BDF2 core at the FMU's default tolerance takes
    on average 9.1 substeps per chamber and step (18 per doStep; at most 32; 3 TR-BDF2 steps each,
    measured), the exact step one (2.6 Newton iterations on average). Asserted with margin: at least 6
    times fewer substeps, at least 6 times fewer Newton iterations than TR-BDF2 steps, and the two
    cores' pressures within 0.05 Pa of each other (the old core's error, measured 0.028 Pa)."""
    t, u, s, sd = seed_g1_inputs(seed_reference)
    h, atol = 1e-3, 1e-10 * P_SUPPLY
    p_old, p_new, subs = [P_TANK, P_TANK], [P_TANK, P_TANK], [None, None]
    old_substeps, newton, worst = [], [], 0.0
    for i in range(len(t) - 1):
        if u[i + 1] == 0.0:
            continue
        vol1, vol2 = hy.chamber_volumes(s[i], 8.06e-5, 7.28e-5, F1, F2)
        k = 0.7 * abs(u[i + 1]) * math.sqrt(2.0 / 800.0)
        args = ((1.3e9 / vol1, k, P_SUPPLY, -F1 * sd[i]), (1.3e9 / vol2, k, P_TANK, F2 * sd[i]))
        for c, (rate, kc, src, w) in enumerate(args):
            p_old[c], subs[c], n = checks.integrate_chamber(p_old[c], h, rate, kc, src, w, atol, subs[c])
            old_substeps.append(n)
            p_new[c] = hy.chamber_step_exact(p_new[c], h, rate, kc, src, w, newton)
            worst = max(worst, abs(p_old[c] - p_new[c]))
    mean_old = np.mean(old_substeps)
    assert len(old_substeps) > 3000
    assert mean_old >= 6.0 * 1.0, mean_old  # the exact step is one substep
    assert 3.0 * mean_old >= 6.0 * np.mean(newton), (mean_old, np.mean(newton))
    assert worst < 0.05


# ------------------------------------------------------------------ the general balance

PAR = {v.name: v.start for v in cylinder_variables()}
EVERYTHING = dict(PAR, G_int=1e-13, G_ext1=2e-14, G_ext2=3e-14, V_line1=2e-5, V_line2=3e-5, E_line=5e9,
                  air_fraction=0.01, kappa=1.4, p_relief1=1.2e6, p_relief2=1.3e6, G_relief=1e-10, cavitation=1,
                  p_transition=1e4, Q_rated=2e-5, u_rated=1e-6, dp_rated=1e6, valve_order=2, u_sat=1.5e-6,
                  overlap=5e-8)


def variants():
    """Parameter sets with every effect of the balance on, in the combinations that change its form."""
    yield "all, second-order spool, overlap", EVERYTHING
    yield "all, first-order spool, underlap", dict(EVERYTHING, valve_order=1, overlap=-5e-8)
    yield "all, transition from Re_crit, instantaneous valve", dict(EVERYTHING, valve_order=0, Re_crit=50.0,
                                                                    p_transition=0.0, Q_rated=0.0)
    yield "all, isothermal air, no hose", dict(EVERYTHING, kappa=1.0, E_line=0.0)
    # the compensators meter to the highest load pressure: chambers below it see no supply edge in the Jacobian
    yield "all, flow sharing", dict(EVERYTHING, flow_sharing=1, p_LS_max=9e5)


def states(rng, par, n):
    """Random (p, s, sd, spool, u) away from the kinks of the balance (relief cracking, vapour pressure,
    edge opening, saturation), on both sides of each."""
    count = 0
    while count < n:
        p = [rng.choice((rng.uniform(5e3, 1.8e6), rng.uniform(1.5e2, 9e2))) for _ in range(2)]
        u = rng.uniform(-2e-6, 2e-6)
        spool = [rng.uniform(-2e-6, 2e-6), rng.uniform(-1e-4, 1e-4)][:chambers.spool_states(par)]
        x = chambers.spool_opening(spool, u, par)
        raw = spool[0] if spool else u
        kinks = [abs(abs(x) - abs(par["overlap"])) > 2e-9, par["u_sat"] <= 0 or abs(abs(raw) - par["u_sat"]) > 2e-9]
        kinks += [abs(pi - c) > 1e3 for pi in p for c in (par["p_relief1"], par["p_relief2"], par["p_vapor"])]
        kinks += [not par["flow_sharing"] or abs(pi - par["p_LS_max"]) > 1e3 for pi in p]
        if all(kinks):
            count += 1
            yield p, rng.uniform(-0.02, 0.02), rng.uniform(-0.05, 0.05), spool, u


@pytest.mark.parametrize("label, par", list(variants()), ids=[v[0] for v in variants()])
def test_analytic_jacobian_against_finite_differences(label, par):
    """d(dp_i/dt)/dp_j and the rate's time derivative through the spool against central differences of
    chamber_rates (relative increments 1e-6): within 1e-5 of the entry (measured: at most 4.2e-7, the
    differences' own truncation and rounding); a wrong term of any effect would be off by O(1)."""
    rng = random.Random(hash(label) % 1000)
    seen = set()
    for p, s, sd, spool, u in states(rng, par, 60):
        jac, dfdt = chambers.chamber_linearization(p, s, sd, spool, u, par)
        assert jac == chambers.chamber_jacobian(p, s, sd, spool, u, par)
        f0 = chambers.chamber_rates(p, s, sd, spool, u, par)
        for j in range(2):
            dp = 1e-6 * max(abs(p[j]), 1e4)
            hi, lo = list(p), list(p)
            hi[j] += dp
            lo[j] -= dp
            fh, fl = chambers.chamber_rates(hi, s, sd, spool, u, par), chambers.chamber_rates(lo, s, sd, spool, u, par)
            for i in range(2):
                fd = (fh[i] - fl[i]) / (2.0 * dp)
                size = abs(fd) + abs(f0[i]) / max(abs(p[j]), 1e4) * 1e-3
                assert abs(jac[i][j] - fd) <= 1e-5 * size + 1e-12, (label, p, s, sd, spool, u, i, j, jac, fd)
        if spool:
            dt = 1e-7 * par["tau_valve"]
            fh = chambers.chamber_rates(p, s, sd, chambers.spool_at(spool, u, dt, par), u, par)
            fl = chambers.chamber_rates(p, s, sd, chambers.spool_at(spool, u, -dt, par), u, par)
            for i in range(2):
                fd = (fh[i] - fl[i]) / (2.0 * dt)
                assert abs(dfdt[i] - fd) <= 1e-5 * (abs(fd) + abs(f0[i]) / par["tau_valve"] * 1e-3) + 1e-12, \
                    (label, p, spool, u, i, dfdt, fd)
        else:
            assert dfdt == [0.0, 0.0]
        conductances = chambers.net_inflow_conductances(p, spool, u, par)
        for i in range(2):  # the flow part of the diagonal, without the modulus' slope
            dp = 1e-6 * max(abs(p[i]), 1e4)
            hi, lo = list(p), list(p)
            hi[i] += dp
            lo[i] -= dp
            key = ("Qv1", "leak1", "Q_relief1") if i == 0 else ("Qv2", "leak2", "Q_relief2")
            net = [chambers.flows(q, spool, u, par) for q in (hi, lo)]
            fd = abs((net[0][key[0]] + net[0][key[1]] - net[0][key[2]]) -
                     (net[1][key[0]] + net[1][key[1]] - net[1][key[2]])) / (2.0 * dp)
            assert conductances[i] == pytest.approx(fd, rel=1e-5, abs=1e-18)
        seen.add(tuple(pi <= par["p_vapor"] for pi in p))
    assert len(seen) >= 3  # cavitating and free chambers both exercised


def held_balance(par, s, sd, spool, u):
    def f(t, p):
        return chambers.chamber_rates(p, s, sd, chambers.spool_at(spool, u, t, par), u, par)

    def linearization(t, p, _):
        return chambers.chamber_linearization(p, s, sd, chambers.spool_at(spool, u, t, par), u, par)
    return f, linearization


def test_the_two_state_step_gives_the_n_state_steps_bits():
    """rosenbrock23_pair_step against rosenbrock23_fsal_step (lu_factor, lu_solve) on random two-state problems:
    pivoting either way, zero and signed-zero entries: the same values to the last bit (repr),
    or the same error. It fails where a sum is grouped otherwise (checked: the third stage's right-hand side)."""
    rng = random.Random(3)

    def f(t, y):
        return [-3e3 * y[0] + 1e2 * y[1] + t, 2e2 * y[0] - 5e4 * y[1] - 0.0]

    def pick():
        return rng.choice([0.0, -0.0, 1.0, rng.uniform(-1.0, 1.0), rng.uniform(-1e6, 1e6), 1e-300])
    swapped = 0
    for _ in range(20000):
        jac, y, ft, f0 = [[pick(), pick()], [pick(), pick()]], [pick(), pick()], [pick(), pick()], [pick(), pick()]
        h = rng.choice([1e-3, 1e-5, 0.3])
        said = []
        for step in (stiff.rosenbrock23_fsal_step, stiff.rosenbrock23_pair_step):
            try:
                said.append(repr(step(f, 0.0, y, h, jac, ft, f0)))
            except ArithmeticError as error:
                said.append(repr(error))
        assert said[0] == said[1], (jac, y, ft, f0, h)
        swapped += abs(h * stiff._D * jac[1][0]) > abs(1.0 - h * stiff._D * jac[0][0])
    assert swapped > 1000, swapped  # the pivoting taken both ways


@pytest.mark.parametrize("valve_order", [0, 1, 2])
def test_fsal_integration_against_radau_and_its_evaluation_count(valve_order):
    """The general balance with held inputs over 5 ms (the excavator boom's cylinder data, every chamber
    effect but cavitation on, so that the reference sees a smooth right-hand side) by integrate_stiff_fsal
    with the analytic linearization: within the tolerance's reach of Radau at rtol 1e-12; f evaluated
    2 times per attempted step plus once at the start (first same as last); integrate_stiff, the same method with
    a finite-difference linearization, needs 3 more per Jacobian."""
    par = dict(EVERYTHING, cavitation=0, valve_order=valve_order, tau_valve=2e-3, u_sat=0.0, overlap=0.0,
               Q_rated=2.5e-3, u_rated=1e-4, dp_rated=1e6, p_supply=2e7, p_tank=5e5, p_relief1=2.8e7,
               p_relief2=2.8e7, G_relief=1e-8, V1=0.0099, V2=0.0087, F1=0.0143, F2=0.0124, E=1.4e9,
               V_line1=2e-3, V_line2=2e-3, rho=850.0, air_fraction=0.005)
    s, sd, u, h = 0.1, 0.03, 6e-5, 5e-3
    spool = [-2e-5, 1e-3][:valve_order]
    p0 = [6e6, 2e6]
    f, lin = held_balance(par, s, sd, spool, u)
    calls = []

    def counted(t, p):
        calls.append(t)
        return f(t, p)
    linearizations = []

    def counted_lin(t, p, fp):
        linearizations.append(t)
        return lin(t, p, fp)
    atol = [1e-7 * par["p_supply"]] * 2
    p, _, steps = stiff.integrate_stiff_fsal(counted, p0, h, atol, counted_lin)
    rejected = len(linearizations) - 1  # a new linearization at the start and after each rejected step
    assert len(calls) == 2 * (steps + rejected) + 1
    assert rejected <= steps // 4
    sol = solve_ivp(f, (0.0, h), p0, method="Radau", rtol=1e-12, atol=1e-6)
    err = max(abs(a - b) for a, b in zip(p, sol.y[:, -1]))
    assert err < 50 * atol[0], err  # measured: up to 32 atol (second order: the local errors add up)
    fine, _, _ = stiff.integrate_stiff_fsal(f, p0, h, [1e-2 * atol[0]] * 2, lin)
    err_fine = max(abs(a - b) for a, b in zip(fine, sol.y[:, -1]))
    assert 14.0 < err / err_fine < 35.0, (err, err_fine)  # 100x tighter: ~21.5x smaller, O(tol^(2/3))
    calls_fd = []

    def counted_fd(t, p):
        calls_fd.append(t)
        return f(t, p)
    p_fd, _ = checks.integrate_stiff(counted_fd, p0, h, atol, [par["p_supply"]] * 2)
    # the same method with a finite-difference Jacobian: the same result up to the W-method's dependence on
    # the Jacobian, far below the tolerance (measured: < 2e-5 Pa)
    assert max(abs(a - b) for a, b in zip(p_fd, p)) < 1e-3 * atol[0]
    assert len(calls_fd) > len(calls)


# ------------------------------------------------------------------ the cylinder's kinematics in one pass

def test_cylinder_kinematics_second_matches_the_separate_functions():
    """(s, s', s'') in closed form against cylinder_kinematics and transfer_function_derivative (matrix
    products), and s'' against a central difference of s', for random geometry and joint axes."""
    rng = random.Random(2)
    for _ in range(300):
        a, L, b = ([rng.uniform(-1, 1) for _ in range(3)] for _ in range(3))
        c = kin.rpy_matrix([rng.uniform(-math.pi, math.pi) for _ in range(3)]) if rng.random() < 0.7 \
            else kin.IDENTITY
        q, d = rng.uniform(-4, 4), rng.uniform(0.1, 1.0)
        s, sp, spp = kin.cylinder_kinematics_second(q, a, L, b, d, c)
        s_ref, sp_ref = kin.cylinder_kinematics(q, a, L, b, d, c)
        spp_ref = kin.transfer_function_derivative(q, a, L, b, c)
        assert s == pytest.approx(s_ref, rel=1e-13, abs=1e-14)
        assert sp == pytest.approx(sp_ref, rel=1e-12, abs=1e-13)
        assert spp == pytest.approx(spp_ref, rel=1e-11, abs=1e-12)
        dq = 1e-5
        fd = (kin.transfer_function(q + dq, a, L, b, c) - kin.transfer_function(q - dq, a, L, b, c)) / (2 * dq)
        assert spp == pytest.approx(fd, rel=1e-6, abs=1e-8)
