"""Shared tools for checking the model and the law: random valid states, complex-step rates."""

import cmath
import math

import numpy as np

from hydro_backstepping.core import model as model_module


def random_states(model, count, seed):
    """Random states inside the model's domain, spread over the stroke and pressure span."""
    rng = np.random.default_rng(seed)
    low, high = model.stroke_limits
    span = model.supply_pressure - model.tank_pressure
    limit = model.spool_travel_limit
    for _ in range(count):
        yield model_module.ModelState(
            rng.uniform(low + 0.005, high - 0.005),
            rng.uniform(-0.3, 0.3),
            model.tank_pressure + span * rng.uniform(0.05, 0.95),
            model.tank_pressure + span * rng.uniform(0.05, 0.95),
            rng.uniform(-limit, limit),
            rng.uniform(-0.2, 0.2))


class PolynomialReference:
    """x_d(t) = sum c_k t^k / k!: every derivative exact, and it takes complex t."""

    def __init__(self, coefficients):
        self.coefficients = tuple(coefficients)

    @classmethod
    def random(cls, rng, model):
        """Coefficients of the size a 0.05 m sine at a few Hz would have."""
        scale = 2.0 * math.pi * 2.0
        centre = 0.5 * model.cylinder_length
        return cls([centre + rng.uniform(-0.05, 0.05)]
                   + [0.05 * scale ** k * rng.uniform(-1.0, 1.0) for k in range(1, 8)])

    def sample(self, t):
        """Return x_d and its first five derivatives at t."""
        c = self.coefficients
        return tuple(sum(c[d + j] * t ** j / math.factorial(j) for j in range(len(c) - d))
                     for d in range(6))


class ComplexStep:
    """Time derivatives along a vector field by complex steps: d/dt q = Im q(s + i h f) / h.

    Inside the context the model module computes ``sqrt`` and ``exp`` on complex numbers, so
    every function of the model and the law can be evaluated on a complex state.
    """

    step = 1e-30

    def __enter__(self):
        self._saved = model_module.sqrt, model_module.exp
        model_module.sqrt, model_module.exp = cmath.sqrt, cmath.exp
        return self

    def __exit__(self, *exc):
        model_module.sqrt, model_module.exp = self._saved

    def rate(self, function, state, velocity, t=0.0):
        """Return d/dt function(state, t) when the state moves at ``velocity``."""
        h = self.step
        moved = tuple(s + 1j * h * f for s, f in zip(state, velocity, strict=True))
        return np.asarray(function(moved, t + 1j * h)).imag / h


def assert_close(hand, independent, rtol, what):
    """Assert agreement to ``rtol`` relative to the larger of the two magnitudes."""
    hand, independent = np.asarray(hand).real, np.asarray(independent, float)
    scale = np.maximum(np.abs(hand), np.abs(independent))
    error = np.abs(hand - independent)
    worst = np.max(error / np.where(scale > 0, scale, 1.0))
    assert worst < rtol, f'{what}: relative error {worst:.3g} >= {rtol:g}'


class ComplexSine:
    """A ``reference.Sine`` (no ramp) through numpy: complex-step time derivatives reach it."""

    def __init__(self, sine):
        self.sine = sine

    def sample(self, t):
        """x_d ... x_d^(5) at ``t``, complex where ``t`` is."""
        sine = self.sine
        omega = 2 * np.pi * sine.frequency
        angle = omega * t + sine.phase
        waves = (np.sin(angle), np.cos(angle), -np.sin(angle), -np.cos(angle))
        return (sine.offset + sine.amplitude * waves[0],) + tuple(
            sine.amplitude * omega ** k * waves[k % 4] for k in range(1, 6))
