"""The hold rule: over a step each input is held at the mean of the polynomial (order 0, 1 or 2) through the
latest values of its source, at past communication points or with the new end-of-step value first."""
from functools import lru_cache

import numpy as np


@lru_cache(maxsize=256)
def point_weights(nodes, x):
    """Weights w_i so that sum w_i y(x_i) is the polynomial through nodes x_i evaluated at x."""
    weights = []
    for i, xi in enumerate(nodes):
        w = 1.0
        for j, xj in enumerate(nodes):
            if j != i:
                w *= (x - xj) / (xi - xj)
        weights.append(w)
    return tuple(weights)


@lru_cache(maxsize=256)
def hold_weights(nodes):
    """Weights w_i so that sum w_i y(x_i) is the mean over [0, 1] of the polynomial through nodes x_i: each Lagrange
    basis polynomial's coefficients (highest power first), integrated term by term and summed by Horner's rule at
    1, in plain floats (a variable step meets new nodes every step: no numpy objects to build)."""
    weights = []
    for i, xi in enumerate(nodes):
        poly = [1.0]
        for j, xj in enumerate(nodes):
            if j != i:
                f0, f1 = 1.0 / (xi - xj), -xj / (xi - xj)
                poly = [a * f0 + b * f1 for a, b in zip(poly + [0.0], [0.0] + poly)]
        y = 0.0
        for k, c in enumerate(poly):
            y = y * 1.0 + c / (len(poly) - k)
        weights.append(y * 1.0)
    return tuple(weights)


class History:
    """Connection values at the latest communication points, newest first, and the hold rule of order `order`."""

    def __init__(self, values, t, order):
        self.values, self.times, self.order = [values.copy()], [t], order
        self.peak = np.abs(values)

    @property
    def latest(self):
        return self.values[0]

    def push(self, values, t):
        self.values.insert(0, values.copy())
        self.times.insert(0, t)
        del self.values[3:], self.times[3:]
        self.peak = np.maximum(self.peak, np.abs(values))

    def nodes(self, t, h, order=None):
        k = min(self.order if order is None else order, len(self.values) - 1)
        return tuple((ht - t) / h for ht in self.times[:k + 1])

    def weights(self, t, h, fresh, order=None):
        """Hold weights over [t, t + h] (of the history's order, or a lower one): on past points, or on the end
        value (first) and past points."""
        past = self.nodes(t, h, order)
        return hold_weights((1.0,) + past[:len(past) - 1]) if fresh else hold_weights(past)

    def combine(self, weights, i=None):
        """sum_j weights[j] * values[j] (of connection i, or of all)."""
        if i is None:
            return sum((w * v for w, v in zip(weights, self.values)), np.zeros_like(self.values[0]))
        return sum(w * v[i] for w, v in zip(weights, self.values))

    def scale(self, values):
        """Per-connection scale for relative tests: |value| or the largest seen, never zero."""
        return np.maximum(np.maximum(np.abs(values), self.peak), 1e-12)

    def error(self, t, h, values, rtol):
        """Scaled difference between the extrapolation of the history to t + h and the computed values."""
        predicted = self.combine(point_weights(self.nodes(t, h), 1.0))
        return float(np.sqrt(np.mean(((values - predicted) / (rtol * self.scale(values))) ** 2)))
