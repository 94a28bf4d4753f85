"""Peak speed counts the speed a reference reaches, its fade-in included."""

import math

import numpy as np
import pytest

from hydro_backstepping.core.reference import (
    Hold,
    MultiSine,
    PointToPoint,
    Sine,
    peak_speed,
)


def sampled_peak(reference, duration, samples=200001):
    return max(abs(reference.sample(t)[1]) for t in np.linspace(0.0, duration, samples))


@pytest.mark.parametrize('ramp_time', [0.0, 0.2, 1.0, 3.0])
def test_peak_speed_of_a_sine_is_what_it_reaches(ramp_time):
    sine = Sine(amplitude=0.05, frequency=1.2, ramp_time=ramp_time)
    steady = 0.05 * 2.0 * math.pi * 1.2
    assert peak_speed(sine) == pytest.approx(max(steady, sampled_peak(sine, ramp_time + 1.0)),
                                             rel=1e-6)
    assert peak_speed(sine) >= steady
    if ramp_time >= 1.0:  # a slow fade-in never outruns the sine
        assert peak_speed(sine) == pytest.approx(steady, rel=1e-9)


def test_a_fast_short_ramp_counts_when_it_does_speed_the_reference_up():
    """A 50 ms fade-in of a slow sine with an offset phase: the ramp itself is the fast part."""
    sine = Sine(amplitude=0.05, frequency=0.1, phase=math.pi / 2, ramp_time=0.05)
    assert peak_speed(sine) > 2.0 * 0.05 * 2.0 * math.pi * 0.1
    assert peak_speed(sine) == pytest.approx(sampled_peak(sine, 0.05), rel=1e-4)


def test_other_references_keep_their_peak():
    assert peak_speed(Hold()) == 0.0
    moves = PointToPoint()
    assert peak_speed(moves) == moves.max_abs_derivatives()[1]
    multi = MultiSine()
    assert peak_speed(multi) == pytest.approx(0.03 * math.pi + 0.01 * 4.0 * math.pi, rel=1e-9)
