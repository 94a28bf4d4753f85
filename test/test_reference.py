"""References: exact derivatives up to the fifth, C^5 joins, envelopes and validation."""

import dataclasses
import itertools
import math
import random

import numpy as np
import pytest
import sympy

from hydro_backstepping.core.capability import RigCapability, within_capability
from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.core.reference import (
    REFERENCE_KINDS,
    Excitation,
    Hold,
    MultiSine,
    PointToPoint,
    Sine,
    blend,
    make_reference,
    within_stroke,
)

# Eighth-order central difference of the first derivative (error O(h^8)).
CENTRAL_8 = ((1, 4.0 / 5.0), (2, -1.0 / 5.0), (3, 4.0 / 105.0), (4, -1.0 / 280.0))

REFERENCES = {
    'sine': Sine(amplitude=0.05, frequency=0.5, offset=0.15, phase=0.3, ramp_time=1.0),
    'sine_without_ramp': Sine(amplitude=0.04, frequency=2.0, offset=0.12, ramp_time=0.0),
    'multisine': MultiSine(amplitudes=(0.03, 0.01, 0.002), frequencies=(0.5, 2.0, 7.0),
                           phases=(0.0, 1.0, -2.0), offset=0.16, ramp_time=0.7),
    'point_to_point': PointToPoint(waypoints=(0.10, 0.22, 0.22, 0.05), move_time=0.8,
                                   dwell_time=0.3),
}


def central_derivatives(reference, t, step):
    """Estimate x_d' ... x_d^(5) at t by central differences of x_d ... x_d^(4)."""
    ahead = {k: reference.sample(t + k * step) for k, _ in CENTRAL_8}
    behind = {k: reference.sample(t - k * step) for k, _ in CENTRAL_8}
    return [sum(weight * (ahead[k][order] - behind[k][order]) for k, weight in CENTRAL_8) / step
            for order in range(5)]


def blend_from_conditions():
    """Solve the twelve end conditions for a degree-11 polynomial, independently of the module."""
    tau = sympy.symbols('tau')
    coefficients = sympy.symbols('c0:12')
    polynomial = sum(c * tau ** power for power, c in enumerate(coefficients))
    conditions = [polynomial.subs(tau, 0), polynomial.subs(tau, 1) - 1]
    for order in range(1, 6):
        derivative = sympy.diff(polynomial, tau, order)
        conditions += [derivative.subs(tau, 0), derivative.subs(tau, 1)]
    solution = sympy.solve(conditions, coefficients)
    return tau, sympy.expand(polynomial.subs(solution))


def test_blend_is_the_degree_11_polynomial_with_five_zero_derivatives_at_both_ends():
    tau, polynomial = blend_from_conditions()
    derivatives = [sympy.lambdify(tau, sympy.diff(polynomial, tau, order)) for order in range(6)]
    rng = random.Random(1)
    for value in [rng.random() for _ in range(50)] + [1e-3, 0.5, 0.999]:
        got = blend(value)
        for order in range(6):
            expected = derivatives[order](value)
            assert got[order] == pytest.approx(expected, rel=1e-12, abs=1e-12 * 10 ** order)
    assert blend(-0.5) == (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert blend(1.5) == (1.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def test_blend_peaks_match_the_roots_of_the_next_derivative():
    # Envelope constants used by max_abs_derivatives, recomputed with numpy's root finder.
    from hydro_backstepping.core.reference import _BLEND_PEAKS
    tau, polynomial = blend_from_conditions()
    coefficients = [float(c) for c in sympy.Poly(polynomial, tau).all_coeffs()[::-1]]
    blend_polynomial = np.polynomial.Polynomial(coefficients)
    for order in range(6):
        derivative = blend_polynomial.deriv(order) if order else blend_polynomial
        roots = derivative.deriv().roots()
        candidates = [0.0, 1.0] + [r.real for r in roots if abs(r.imag) < 1e-9 and
                                   0.0 <= r.real <= 1.0]
        peak = max(abs(derivative(c)) for c in candidates)
        assert _BLEND_PEAKS[order] == pytest.approx(peak, rel=1e-12)


# |s^(6)| at both ends of the blend: 6! * 462.
BLEND_SIXTH_AT_ENDS = 332640.0


def joins(reference):
    """List the times where the reference changes piece, with the jump of x^(6) there."""
    if isinstance(reference, Sine) and reference.ramp_time == 0.0:
        return []
    if isinstance(reference, PointToPoint):
        times = []
        start = reference.dwell_time
        for a, b in itertools.pairwise(reference.waypoints):
            jump = abs(b - a) * BLEND_SIXTH_AT_ENDS / reference.move_time ** 6
            times += [(start, jump), (start + reference.move_time, jump)]
            start += reference.move_time + reference.dwell_time
        return times
    # Ramped sines: x^(6) jumps by s^(6) g / ramp_time^6, g the sines without the ramp.
    sines = dataclasses.replace(reference, ramp_time=0.0)
    return [(t, abs(sines.sample(t)[0] - reference.offset) * BLEND_SIXTH_AT_ENDS
             / reference.ramp_time ** 6) for t in (0.0, reference.ramp_time)]


@pytest.mark.parametrize('name', sorted(REFERENCES))
def test_each_derivative_matches_the_central_difference_of_the_one_below(name):
    reference = REFERENCES[name]
    scale = reference.max_abs_derivatives()
    rng = random.Random(name)
    step = 1e-3
    checked = 0
    join_times = [t for t, _ in joins(reference)]
    while checked < 1500:
        t = rng.uniform(-0.5, 6.0)
        if any(abs(t - join) < 5 * step for join in join_times):
            continue  # the stencil would straddle a jump of x^(6)
        numeric_derivatives = central_derivatives(reference, t, step)
        analytic_derivatives = reference.sample(t)
        for order in range(1, 6):
            numeric, analytic = numeric_derivatives[order - 1], analytic_derivatives[order]
            # Relative to the envelope of the derivative: measured worst 3e-10 (truncation
            # h^8 x^(n+8) / 630 and rounding eps x^(n-1) / h); a wrong Leibniz term gives ~1e-2.
            assert abs(numeric - analytic) <= 1e-8 * scale[order], (name, t, order)
            checked += 1


def test_ramped_sine_matches_symbolic_differentiation():
    reference = REFERENCES['sine']
    t = sympy.symbols('t')
    tau, polynomial = blend_from_conditions()
    omega = 2 * sympy.pi * sympy.Rational(1, 2)
    ramped = (sympy.Rational(15, 100) + polynomial.subs(tau, t / 1)
              * sympy.Rational(5, 100) * sympy.sin(omega * t + sympy.Rational(3, 10)))
    plain = sympy.Rational(15, 100) + sympy.Rational(5, 100) * sympy.sin(
        omega * t + sympy.Rational(3, 10))
    during = [sympy.lambdify(t, sympy.diff(ramped, t, order)) for order in range(6)]
    after = [sympy.lambdify(t, sympy.diff(plain, t, order)) for order in range(6)]
    scale = reference.max_abs_derivatives()
    rng = random.Random(2)
    for time in [rng.uniform(0.0, 3.0) for _ in range(60)]:
        expected = [(during if time < 1.0 else after)[order](time) for order in range(6)]
        got = reference.sample(time)
        for order in range(6):
            assert got[order] == pytest.approx(expected[order], abs=1e-12 * scale[order])


def test_sine_without_ramp_is_the_plain_sine():
    reference = Sine(amplitude=0.02, frequency=1.5, offset=0.1, phase=0.4, ramp_time=0.0)
    omega = 2.0 * math.pi * 1.5
    for t in (-1.0, 0.0, 0.123, 2.7):
        got = reference.sample(t)
        angle = omega * t + 0.4
        expected = [0.1 + 0.02 * math.sin(angle)]
        expected += [0.02 * omega ** n * math.sin(angle + n * math.pi / 2) for n in range(1, 6)]
        assert got == pytest.approx(expected, rel=1e-12, abs=1e-15)


@pytest.mark.parametrize('name', ['point_to_point', 'sine', 'multisine'])
def test_derivatives_up_to_the_fifth_are_continuous_at_the_joins(name):
    reference = REFERENCES[name]
    scale = reference.max_abs_derivatives()
    gap = 1e-7
    for t, sixth_jump in joins(reference):
        left, right = reference.sample(t - gap), reference.sample(t + gap)
        for order in range(6):
            # Across a C^5 join each derivative changes by about 2 gap |x^(n+1)|, under 1e-5
            # of its envelope; a jump in x^(n) would show as a change of order scale[n].
            assert abs(right[order] - left[order]) <= 1e-5 * scale[order], (name, t, order)
        # The sixth derivative does jump, by the predicted amount (C^5, not C^6): one-sided
        # differences of x^(5) see it, so the check above would see a jump one order lower.
        sixth_left = (left[5] - reference.sample(t - 2 * gap)[5]) / gap
        sixth_right = (reference.sample(t + 2 * gap)[5] - right[5]) / gap
        assert abs(sixth_right - sixth_left) == pytest.approx(sixth_jump, rel=1e-2, abs=1e-3)


def test_point_to_point_timeline():
    reference = PointToPoint(waypoints=(0.1, 0.2, 0.05), move_time=1.0, dwell_time=0.5)
    assert reference.end_time == pytest.approx(3.0)
    assert reference.sample(-3.0) == (0.1, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert reference.sample(0.25) == (0.1, 0.0, 0.0, 0.0, 0.0, 0.0)
    # Half way through the first move: the blend is symmetric about tau = 1/2.
    middle = reference.sample(1.0)
    assert middle[0] == pytest.approx(0.15, abs=1e-15)
    assert middle[1] == pytest.approx(0.1 * 2772.0 / 1024.0, rel=1e-12)
    assert middle[2] == pytest.approx(0.0, abs=1e-12)
    assert reference.sample(1.75) == (0.2, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert reference.sample(3.0)[0] == pytest.approx(0.05, abs=1e-15)
    assert reference.sample(100.0) == (0.05, 0.0, 0.0, 0.0, 0.0, 0.0)


def test_hold_is_constant():
    assert Hold(0.2).sample(12.3) == (0.2, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert Hold(0.2).position_range() == (0.2, 0.2)


@pytest.mark.parametrize('name', sorted(REFERENCES))
def test_envelopes_hold_on_a_dense_sampling(name):
    reference = REFERENCES[name]
    samples = np.array([reference.sample(t) for t in np.linspace(-0.5, 8.0, 40001)])
    peaks = np.abs(samples).max(axis=0)
    bounds = np.array(reference.max_abs_derivatives())
    assert np.all(peaks <= bounds * (1.0 + 1e-12))
    lowest, highest = reference.position_range()
    assert samples[:, 0].min() >= lowest - 1e-12
    assert samples[:, 0].max() <= highest + 1e-12
    if name in ('point_to_point', 'sine_without_ramp'):
        # These envelopes are exact, not just bounds.
        np.testing.assert_allclose(peaks, bounds, rtol=1e-4)
        assert samples[:, 0].min() == pytest.approx(lowest, abs=1e-9)
        assert samples[:, 0].max() == pytest.approx(highest, abs=1e-9)


@pytest.mark.parametrize(('cls', 'parameters', 'message'), [
    (Sine, {'amplitude': -0.01}, r'Sine amplitude = -0.01 m is outside its allowed range \[0'),
    (Sine, {'frequency': 0.0}, r'Sine frequency = 0.0 Hz is outside .*\(0, inf\)'),
    (Sine, {'ramp_time': -1.0}, r'Sine ramp_time = -1.0 s'),
    (Sine, {'phase': math.nan}, r'Sine phase = nan rad'),
    (Sine, {'offset': 'middle'}, r'Sine offset must be a number in m'),
    (MultiSine, {'amplitudes': ()}, r'MultiSine amplitudes must be a list of at least 1 '),
    (MultiSine, {'frequencies': (1.0, -2.0)}, r'MultiSine frequencies\[1\] = -2.0 Hz'),
    (MultiSine, {'frequencies': (1.0,)}, r'as many frequencies \(1\) .* amplitudes \(2\)'),
    (MultiSine, {'phases': (0.0, 1.0, 2.0)}, r'phases \(3, or none\)'),
    (PointToPoint, {'waypoints': (0.1,)}, r'waypoints must be a list of at least 2 number'),
    (PointToPoint, {'move_time': 0.0}, r'PointToPoint move_time = 0.0 s'),
    (PointToPoint, {'dwell_time': -0.1}, r'PointToPoint dwell_time = -0.1 s'),
    (Hold, {'position': math.inf}, r'Hold position = inf m'),
])
def test_invalid_parameters_are_rejected_with_the_name_and_range(cls, parameters, message):
    with pytest.raises(ValueError, match=message):
        cls(**parameters)


def test_make_reference_builds_each_kind_and_rejects_unknown_names():
    assert make_reference('sine', amplitude=0.02) == Sine(amplitude=0.02)
    assert make_reference('multisine', amplitudes=[0.01], frequencies=[1.0]) == MultiSine(
        amplitudes=(0.01,), frequencies=(1.0,))
    assert make_reference('point_to_point', waypoints=[0.1, 0.2]) == PointToPoint(
        waypoints=(0.1, 0.2))
    assert make_reference('hold', position=0.1) == Hold(0.1)
    assert make_reference('excitation', components=4) == Excitation(components=4)
    assert set(REFERENCE_KINDS) == {'sine', 'multisine', 'point_to_point', 'hold', 'excitation'}
    with pytest.raises(ValueError, match='valid kinds are: sine, multisine, point_to_point, '
                                         'hold, excitation'):
        make_reference('square')
    with pytest.raises(ValueError, match=r"amplitud .*'sine'.*valid parameters are: amplitude"):
        make_reference('sine', amplitud=0.02)


def test_within_stroke_reports_the_violated_value():
    model = ModelParameters()  # stroke [0.025, 0.275] m
    assert within_stroke(Sine(), model)
    low = within_stroke(Sine(amplitude=0.05, offset=0.07), model, margin=0.005)
    assert not low
    assert 'x_d = 0.02 m, below [0.03, 0.27] m' in low.reason
    high = within_stroke(PointToPoint(waypoints=(0.1, 0.272)), model, margin=0.005)
    assert not high
    assert 'x_d = 0.272 m, above [0.03, 0.27] m' in high.reason
    assert within_stroke(PointToPoint(waypoints=(0.1, 0.272)), model, margin=0.0)
    with pytest.raises(ValueError, match='margin = -0.001 m'):
        within_stroke(Hold(), model, margin=-0.001)


EXCITATION_RIGS = {
    'default': ModelParameters(),
    'long_heavy': ModelParameters(cylinder_length=1.1, dead_length=0.05, load_mass=400.0,
                                  piston_area=5e-3, rod_side_area=3e-3, supply_pressure=2e7,
                                  load_force=5e3),
    'short_light': ModelParameters(cylinder_length=0.14, dead_length=0.02, load_mass=1.0),
}


@pytest.mark.parametrize('base_share', [0.0, 0.7])
@pytest.mark.parametrize('rig', EXCITATION_RIGS)
def test_excitation_stays_within_the_rigs_stroke_speed_and_force(rig, base_share):
    model = EXCITATION_RIGS[rig]
    excitation = Excitation(base_share=base_share, ramp_periods=1.0)
    reference = excitation.fitted_to(model)
    assert reference.frequencies == tuple(excitation.lowest_frequency * h
                                          for h in excitation.harmonics())
    assert reference.frequencies[0] == excitation.lowest_frequency
    assert reference.frequencies[-1] == pytest.approx(excitation.highest_frequency)
    assert reference.ramp_time == pytest.approx(1.0 / excitation.lowest_frequency)
    low, high = model.stroke_limits
    assert reference.offset == pytest.approx(0.5 * (low + high))
    times = np.linspace(0.0, 8.0, 40001)  # two periods of the 0.25 Hz base, ramp included
    samples = np.array([reference.sample(t)[:3] for t in times])
    # Each component's velocity amplitude grows as its frequency to velocity_slope; with a
    # base_share the lowest's is base_share of itself plus the others' peak velocity.
    velocities = [a * 2 * math.pi * f for a, f in zip(reference.amplitudes,
                                                        reference.frequencies, strict=True)]
    sloped = [v / (f / reference.frequencies[0]) ** excitation.velocity_slope
              for v, f in zip(velocities, reference.frequencies, strict=True)]
    if base_share:
        fast = MultiSine((0.0, *reference.amplitudes[1:]), reference.frequencies,
                         reference.phases, 0.0, 0.0)
        fast_speed = max(abs(fast.sample(t)[1]) for t in np.linspace(0.0, 4.0, 40001))
        assert velocities[0] / (velocities[0] + fast_speed) == pytest.approx(base_share,
                                                                             rel=2e-3)
        sloped = sloped[1:]
    assert np.allclose(sloped, sloped[0])
    reach = np.abs(samples[:, 0] - reference.offset).max()
    speed = np.abs(samples[:, 1]).max()
    acceleration = np.abs(samples[:, 2]).max()
    capability = RigCapability.of(model)
    speed_limit = excitation.speed_fraction * min(capability.extending_speed,
                                                  capability.retracting_speed)
    acceleration_limit = excitation.acceleration_fraction * capability.acceleration
    stroke_limit = excitation.stroke_fraction * 0.5 * (high - low)
    shares = [reach / stroke_limit, speed / speed_limit, acceleration / acceleration_limit]
    assert max(shares) == pytest.approx(1.0, abs=0.01)  # the binding budget is used in full
    assert within_stroke(reference, model)
    assert within_capability(model, reference)


def test_a_short_ramp_in_scales_the_excitation_down_to_its_budgets():
    model = EXCITATION_RIGS['default']
    excitation = Excitation(base_share=0.7, ramp_periods=0.25)
    reference = excitation.fitted_to(model)
    steady = Excitation(base_share=0.7, ramp_periods=1.0).fitted_to(model)
    ratio = reference.amplitudes[0] / steady.amplitudes[0]
    assert ratio < 0.9  # the 1 s fade-in of a 4 s component asks more speed than its period
    assert np.allclose(np.array(reference.amplitudes) / np.array(steady.amplitudes), ratio)
    capability = RigCapability.of(model)
    speed_limit = excitation.speed_fraction * min(capability.extending_speed,
                                                  capability.retracting_speed)
    speed = max(abs(reference.sample(t)[1]) for t in np.linspace(0.0, 5.0, 25001))
    assert speed == pytest.approx(speed_limit, rel=0.01)


def test_excitation_rejects_a_band_upside_down_and_an_immovable_load():
    with pytest.raises(ValueError, match='highest_frequency .* must be above lowest_frequency'):
        Excitation(lowest_frequency=2.0, highest_frequency=1.0)
    with pytest.raises(ValueError, match='Excitation speed_fraction = 0.0 is outside'):
        Excitation(speed_fraction=0.0)
    held = ModelParameters().holding_force_range[1]
    with pytest.raises(ValueError, match='the rig cannot move its load'):
        Excitation().fitted_to(ModelParameters(load_force=held))
