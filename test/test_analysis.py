"""Trial metrics against closed forms: RMS, transient, decay-rate fit, loop timing, gaps."""

import math

from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
import numpy as np
import pytest

from hydro_backstepping.tools.analysis import (
    fit_decay_rate,
    loop_timing,
    rms,
    spread,
    tracking_metrics,
    transient_end,
    unmatched_stamps,
    upper_envelope,
)

SAMPLE_TIME = 1e-3  # [s]


def sample_times(duration):
    return np.arange(0.0, duration, SAMPLE_TIME)


def test_rms_of_a_sine_over_whole_periods_is_amplitude_over_root_two():
    time = sample_times(2.0)
    assert rms(3e-6 * np.sin(2.0 * math.pi * 5.0 * time)) == pytest.approx(
        3e-6 / math.sqrt(2.0), rel=1e-12)


@given(arrays(float, st.integers(1, 200), elements=st.floats(-1e3, 1e3)))
def test_upper_envelope_is_the_running_maximum_from_the_end(values):
    envelope = upper_envelope(values)
    expected = [max(abs(v) for v in values[i:]) for i in range(values.size)]
    np.testing.assert_array_equal(envelope, expected)


def test_fit_of_a_pure_exponential_returns_its_rate_and_amplitude():
    """The window ends a decade above the value at mid-run: ln(10)/rate before t = 0.25 s."""
    time = sample_times(0.5)
    error = 2e-3 * np.exp(-37.0 * time)
    fit = fit_decay_rate(time, error)
    assert fit.rate == pytest.approx(37.0, rel=1e-9)
    assert math.exp(fit.log_amplitude) == pytest.approx(2e-3, rel=1e-9)
    assert fit.start == 0.0
    assert fit.end == pytest.approx(0.25 - math.log(10.0) / 37.0, abs=SAMPLE_TIME)
    assert fit.samples == round(fit.end / SAMPLE_TIME) + 1
    assert fit.residual < 1e-9


def test_decaying_oscillation_over_a_steady_ripple():
    """E = A exp(-lambda t) cos(w t) + b sin(W t): the envelope of the transient decays at lambda.

    The decaying part falls below the ripple amplitude b at t* = ln(A/b)/lambda; the transient
    ends between t* and the time the decaying term is a tenth of b; the fitted rate is within a
    few percent of lambda (the ripple adds to the envelope near the end of the window).
    """
    time = sample_times(2.0)
    amplitude, rate, ripple = 1e-3, 20.0, 1e-6
    error = (amplitude * np.exp(-rate * time) * np.cos(2.0 * math.pi * 7.0 * time)
             + ripple * np.sin(2.0 * math.pi * 3.0 * time))
    end = transient_end(time, error)
    crossing = math.log(amplitude / ripple) / rate
    assert crossing - 0.05 < end < math.log(10.0 * amplitude / ripple) / rate
    fit = fit_decay_rate(time, error)
    assert fit.rate == pytest.approx(rate, rel=0.05)
    metrics = tracking_metrics(time, error, end)
    assert metrics['max'] == pytest.approx(amplitude, rel=1e-9)
    assert ripple * 0.9 < metrics['max_settled'] <= 1.5 * ripple


def test_no_fit_without_a_transient():
    time = sample_times(2.0)
    assert fit_decay_rate(time, 1e-6 * np.sin(2.0 * math.pi * time)) is None
    assert fit_decay_rate(time[:5], np.exp(-100.0 * time[:5])) is None


def test_tracking_metrics_split_at_the_settling_time():
    time = sample_times(1.0)
    error = np.where(time < 0.25, 4e-3, -1e-6)
    metrics = tracking_metrics(time, error, settled_after=0.25)
    assert metrics['rms'] == pytest.approx(math.sqrt(0.25 * 16e-6 + 0.75 * 1e-12), rel=1e-9)
    assert metrics['max'] == 4e-3
    assert metrics['rms_settled'] == pytest.approx(1e-6, rel=1e-12)
    assert metrics['max_settled'] == pytest.approx(1e-6, rel=1e-12)


def test_spread_of_an_odd_count_is_its_middle_and_largest_values():
    values = np.random.default_rng(3).permutation(np.arange(1.0, 102.0))  # 1 .. 101
    result = spread(values)
    assert result['p50'] == 51.0
    assert result['p99'] == pytest.approx(100.0)  # 99 % of the way from the 1st to the 101st
    assert result['max'] == 101.0
    assert all(math.isnan(value) for value in spread([]).values())


def test_loop_timing_counts_late_steps_and_measures_rate():
    period = np.full(1000, 1e-3)
    period[[100, 500, 900]] = [2e-3, 1.6e-3, 1.4e-3]  # two beyond 1.5 periods, one within
    timing = loop_timing(period, np.full(1000, 50e-6), np.full(1000, 200e-6), 1e-3)
    assert timing['missed_periods'] == 2
    assert timing['rate'] == pytest.approx(1000.0 / (1.0 + 2e-3), rel=1e-12)
    assert timing['jitter'] == pytest.approx(np.std(period), rel=1e-12)
    assert timing['period']['max'] == 2e-3
    assert timing['compute_time']['p99'] == pytest.approx(50e-6)
    assert timing['sensor_latency']['p50'] == pytest.approx(200e-6)


def test_unmatched_stamps_counts_what_one_series_lost_inside_the_common_window():
    ticks = np.arange(100, 2000, dtype=np.int64) * 1_000_000  # [ns]
    stamps = {
        'spool': ticks,
        'cylinder': np.delete(ticks, [500, 501, 1700]),
        'piston': ticks[3:],  # started later: not a loss
        'rod': ticks[:-2],  # stopped earlier: not a loss
    }
    assert unmatched_stamps(stamps) == {'spool': 0, 'cylinder': 3, 'piston': 0, 'rod': 0}
