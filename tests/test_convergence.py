"""Convergence order of the co-simulation against the monolithic reference, on the seed scenario.

The full matrix (4 s, steps 4 to 0.25 ms, both Gauss-Seidel orders, Jacobi) is
benchmarks/verify_convergence.py, its output docs/convergence_table.md. Here, affordable cuts of it:
Gauss-Seidel over 0-1 s (the valve ramp up to its peak at tau/2 = 1 s), Jacobi over 0-0.1 s. The error
is the largest |q_k - q_k,ref| over the grid and the three joints; the observed order between two
steps h and h/2 is log2(e(h) / e(h/2)).

Why these orders: an input is held constant over a step at the step-mean of the extrapolating
polynomial. With order 0 the mean itself is off by O(h): first order. With order 1 or 2 the mean is
right to O(h^2) or better, but the constant hold still misses the input's variation inside the step
(its first moment), a local error O(h^3) in the state: second order, for order 2 as for order 1.

Every bound is a band around the measured value that excludes the measured value minus one (an order
drop) and, where it means something, plus one. Measured values: at commit 8f4adcf (docs/convergence_table.md),
and in brackets with the uncommitted cylinder/master rework of 13 Dec 2026 (held q taken at mid-step,
locked-fluid compression), which changes the errors but not the orders.
"""
import functools
import math

import numpy as np
import pytest

from conftest import SEED
from hydrocosim.master import co_simulate
from hydrocosim.reference import solve_reference
from hydrocosim.scenario import load_scenario

JOINTS = ("arm.q[1]", "arm.q[2]", "arm.q[3]")
CYLINDERS_FIRST = ("program", "G1", "G2", "G3", "arm")   # the seed's order
MECHANISM_FIRST = ("program", "arm", "G1", "G2", "G3")
GS_STOP, GS_GRID = 1.0, 0.5e-3          # the reference's dense grid: the smallest step used below
JACOBI_STOP, JACOBI_GRID = 0.1, 0.0625e-3


@functools.cache
def reference(stop, grid):
    """One dense reference solve per horizon on the finest grid; coarser steps stride it."""
    n = int(round(stop / grid))
    return solve_reference(load_scenario(SEED, stop_time=stop), times=grid * np.arange(n + 1))


@functools.cache
def q_error(fmu_dir, algorithm, order, extrapolation, step, stop, grid):
    sc = load_scenario(SEED, step=step, stop_time=stop, algorithm=algorithm, extrapolation=extrapolation)
    if order is not None:
        sc.settings.order = list(order)
    res = co_simulate(sc, fmu_dir=fmu_dir)
    ref = reference(stop, grid)
    stride = int(round(step / grid))
    assert np.allclose(res.time, ref.time[::stride], rtol=0, atol=1e-9)
    err = max(float(np.max(np.abs(res[n] - ref[n][::stride]))) for n in JOINTS)
    assert math.isfinite(err) and err < 1e-2, err  # a stable run, not one that went off
    return err


def observed_orders(fmu_dir, algorithm, order, extrapolation, steps_ms, stop, grid):
    errors = [q_error(str(fmu_dir), algorithm, order, extrapolation, h * 1e-3, stop, grid) for h in steps_ms]
    return [math.log2(a / b) for a, b in zip(errors[:-1], errors[1:])], errors


def gauss_seidel(fmu_dir, order, extrapolation, steps_ms):
    return observed_orders(fmu_dir, "gauss-seidel", order, extrapolation, steps_ms, GS_STOP, GS_GRID)


def jacobi(fmu_dir, extrapolation, steps_ms):
    return observed_orders(fmu_dir, "jacobi", None, extrapolation, steps_ms, JACOBI_STOP, JACOBI_GRID)


def test_gauss_seidel_zero_order_hold_is_first_order(fmu_dir):
    """Cylinders first, extrapolation 0, h = 4, 2, 1 ms: measured orders 1.00, 1.00
    (errors 3.2e-3, 1.6e-3, 8.0e-4 rad) [the same]."""
    orders, errors = gauss_seidel(fmu_dir, CYLINDERS_FIRST, 0, (4.0, 2.0, 1.0))
    for p in orders:
        assert 0.7 <= p <= 1.4, (orders, errors)


def test_gauss_seidel_linear_extrapolation_is_second_order(fmu_dir):
    """Cylinders first, extrapolation 1, h = 1, 0.5 ms: measured order 2.09 (errors 7.6e-6, 1.8e-6 rad)
    [2.06 (2.6e-5, 6.3e-6 rad)].
    (From 2 ms the ratio is 3.2, pre-asymptotic: at 2 ms the run is close to its stability limit,
    at 4 ms it is unstable.)"""
    orders, errors = gauss_seidel(fmu_dir, CYLINDERS_FIRST, 1, (1.0, 0.5))
    for p in orders:
        assert 1.6 <= p <= 2.7, (orders, errors)


@pytest.mark.parametrize("order, measured", [
    (CYLINDERS_FIRST, "2.24, 2.15 (errors 1.6e-5, 3.3e-6, 7.4e-7 rad) [2.06, 2.13 (2.9e-5, 7.1e-6, 1.6e-6 rad)]"),
    (MECHANISM_FIRST, "2.04, 2.18 (errors 1.9e-5, 4.7e-6, 1.0e-6 rad) [2.00, 2.00 (5.7e-5, 1.4e-5, 3.6e-6 rad)]"),
], ids=["cylinders-first", "mechanism-first"])
def test_gauss_seidel_quadratic_extrapolation_is_second_order(fmu_dir, order, measured):
    """Extrapolation 2, h = 2, 1, 0.5 ms, both orders of stepping: second order, not third (the
    constant hold caps it), measured orders as in the parameter. At 4 ms the run is unstable."""
    orders, errors = gauss_seidel(fmu_dir, order, 2, (2.0, 1.0, 0.5))
    for p in orders:
        assert 1.6 <= p <= 2.7, (measured, orders, errors)


def test_jacobi_zero_order_hold_is_first_order_at_small_steps(fmu_dir):
    """Jacobi, extrapolation 0, 0-0.1 s, h = 0.125, 0.0625 ms: measured order 1.18 (errors 9.9e-6,
    4.4e-6 rad; 1.08 from 0.0625 to 0.03125 ms) [1.02 (1.9e-5, 9.6e-6 rad)]. Larger steps look of
    higher order (2.7 from 0.5 to 0.25 ms, 1.6 from 0.25 to 0.125 ms) only because the growth of the
    locked-fluid modes, about exp(w^2 h t / 2), shrinks with h too."""
    orders, errors = jacobi(fmu_dir, 0, (0.125, 0.0625))
    for p in orders:
        assert 0.7 <= p <= 1.4, (orders, errors)


def test_jacobi_linear_extrapolation_is_second_order(fmu_dir):
    """Jacobi, extrapolation 1, 0-0.1 s, h = 0.5, 0.25 ms: measured order 2.03 (errors 3.9e-6,
    9.5e-7 rad) [2.01 (1.7e-6, 4.2e-7 rad)]."""
    orders, errors = jacobi(fmu_dir, 1, (0.5, 0.25))
    for p in orders:
        assert 1.6 <= p <= 2.7, (orders, errors)
