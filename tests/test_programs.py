"""Valve opening programs: the paper's triangular throttle program and a piecewise-linear table."""
import random

import numpy as np
import pytest

from hydrocosim.physics import programs

U, TAU = 1e-6, 2.0


def test_triangular_program_key_values():
    assert programs.triangular_program(-1.0, U, TAU) == 0.0
    assert programs.triangular_program(0.0, U, TAU) == 0.0
    assert programs.triangular_program(TAU / 2, U, TAU) == pytest.approx(U, rel=1e-15)
    assert programs.triangular_program(TAU, U, TAU) == pytest.approx(0.0, abs=1e-22)
    for t in (TAU + 1e-9, 2.5, 10.0, 1e6):
        assert programs.triangular_program(t, U, TAU) == 0.0


def test_triangular_program_is_piecewise_linear():
    """Against the paper's formula and numpy.interp on the triangle (0,0), (tau/2,U), (tau,0)."""
    rng = random.Random(1)
    for amplitude, tau in ((U, TAU), (3.5e-7, 0.7), (-2e-6, 5.0)):
        for _ in range(50):
            t = rng.uniform(-0.5 * tau, 1.5 * tau)
            ref = float(np.interp(t, [0.0, tau / 2, tau], [0.0, amplitude, 0.0]))
            assert programs.triangular_program(t, amplitude, tau) == pytest.approx(
                ref, rel=1e-12, abs=1e-12 * abs(amplitude))
        # slopes +-2U/tau on each half, continuous at tau/2
        h = 1e-3 * tau
        for t, slope in ((0.2 * tau, 2 * amplitude / tau), (0.8 * tau, -2 * amplitude / tau)):
            fd = (programs.triangular_program(t + h, amplitude, tau)
                  - programs.triangular_program(t - h, amplitude, tau)) / (2 * h)
            assert fd == pytest.approx(slope, rel=1e-9)
        left = programs.triangular_program(tau / 2 - 1e-12, amplitude, tau)
        right = programs.triangular_program(tau / 2 + 1e-12, amplitude, tau)
        assert left == pytest.approx(right, rel=1e-9)


def test_triangular_program_nonnegative_for_positive_amplitude():
    for t in np.linspace(-1.0, 3.0, 401):
        u = programs.triangular_program(float(t), U, TAU)
        assert 0.0 <= u <= U * (1 + 1e-15)


def test_table_program_interpolates_and_holds():
    times = [0.0, 0.5, 1.0, 2.5, 3.0]
    values = [0.0, 1e-6, -5e-7, -5e-7, 2e-7]
    rng = random.Random(2)
    for _ in range(200):
        t = rng.uniform(-1.0, 4.0)
        ref = float(np.interp(t, times, values))  # holds the end values outside the table
        assert programs.table_program(t, times, values) == pytest.approx(ref, rel=1e-12, abs=1e-20)
    # exact at the knots, held outside
    for t, v in zip(times, values):
        assert programs.table_program(t, times, values) == pytest.approx(v, rel=1e-15, abs=1e-22)
    assert programs.table_program(-10.0, times, values) == values[0]
    assert programs.table_program(10.0, times, values) == values[-1]
    # midpoint of a segment is the mean of its ends
    assert programs.table_program(0.75, times, values) == pytest.approx(0.5 * (1e-6 - 5e-7), rel=1e-14)


def test_table_program_single_segment_and_nonuniform():
    assert programs.table_program(0.25, [0.0, 1.0], [2.0, 6.0]) == pytest.approx(3.0, rel=1e-15)
    times = [0.0, 0.01, 0.3, 0.31, 2.0]
    values = [1.0, -1.0, 4.0, 0.0, 0.5]
    for t in np.linspace(-0.1, 2.1, 97):
        assert programs.table_program(float(t), times, values) == pytest.approx(
            float(np.interp(t, times, values)), rel=1e-12, abs=1e-14)
