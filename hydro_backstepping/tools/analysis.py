"""Metrics of a tracking trial, computed from plain arrays (no ROS): the report's arithmetic.

Transient.  A trial starts with some error e(0), which Theorem 1 makes decay exponentially
until it reaches the level that sampling, sensor noise and model mismatch leave.  The steady
level is taken as the peak |e| over the second half of the run, and the transient ends at the
first time after which |e| never again exceeds that peak (:func:`transient_end`).  It needs no
tuning and is at most the middle of the run.

Convergence rate.  Theorem 1 bounds |e(t)| by a decreasing function B(t) (eq. 58 as corrected in
:mod:`hydro_backstepping.core.conditions`), so |e(s)| <= B(s) <= B(t) for every s >= t: the upper
envelope E(t) = max over s >= t of |e(s)| obeys the same bound.  :func:`fit_decay_rate` fits
log E(t) = log E0 - lambda t by least squares over the transient, from the peak of |e| down to
ten times the steady level, where the steady error would start to bend it.  Fitting the
envelope rather than log |e| itself keeps the zero crossings of an oscillating error
(log |e| -> -inf) from dragging the fit.  A measured lambda at least the
theorem's min(alpha, mu) means the closed loop converged as fast as the proof promises.
"""

import math
from typing import NamedTuple

import numpy as np

MIN_FIT_SAMPLES = 10
MIN_FIT_DECADES = 0.5  # the envelope must fall by at least 10^0.5 over the fitted window
FIT_FLOOR_FACTOR = 10.0  # the fit stops where the envelope is this many steady peaks


class DecayFit(NamedTuple):
    """Least-squares fit of log E(t) = log_amplitude - rate t over [start, end]."""

    rate: float  # lambda [1/s]
    log_amplitude: float  # log E0, E0 in the unit of the error
    start: float  # first fitted time [s]
    end: float  # last fitted time [s]
    samples: int  # number of fitted samples
    residual: float  # RMS residual of the fit in log units (0: a pure exponential)


def rms(values):
    """Root mean square of ``values`` (nan for an empty array)."""
    values = np.asarray(values, dtype=float)
    return math.sqrt(np.mean(values ** 2)) if values.size else math.nan


def upper_envelope(values):
    """E[i] = max(|values[i:]|): the largest magnitude from each sample to the end."""
    return np.maximum.accumulate(np.abs(np.asarray(values, dtype=float))[::-1])[::-1]


def transient_end(time, error):
    """Time [s] after which |e| never exceeds its peak over the second half of the run.

    Parameters
    ----------
    time : numpy.ndarray
        Sample times [s], increasing.
    error : numpy.ndarray
        Tracking error e [m] at those times.
    """
    envelope = upper_envelope(error)
    return float(np.asarray(time)[np.argmax(envelope <= envelope[envelope.size // 2])])


def fit_decay_rate(time, error):
    """Fit the exponential decay of the envelope of |e| from its peak down to the steady level.

    The window runs from the largest |e| to the last sample whose envelope is still
    ``FIT_FLOOR_FACTOR`` times the steady peak, so the steady ripple adds at most a tenth to
    the envelope and does not flatten the fit.

    Parameters
    ----------
    time : numpy.ndarray
        Sample times [s], increasing.
    error : numpy.ndarray
        Tracking error e at those times (any unit).

    Returns
    -------
    DecayFit or None
        None when the window holds fewer than ``MIN_FIT_SAMPLES`` samples or the envelope
        falls by less than ``MIN_FIT_DECADES`` decades over it (no transient to speak of).
    """
    time = np.asarray(time, dtype=float)
    envelope = upper_envelope(error)
    above_floor = envelope > FIT_FLOOR_FACTOR * envelope[envelope.size // 2]
    start = int(np.argmax(np.abs(error)))
    stop = int(np.count_nonzero(above_floor))  # the envelope is non-increasing
    if stop - start < MIN_FIT_SAMPLES \
            or math.log10(envelope[start] / envelope[stop - 1]) < MIN_FIT_DECADES:
        return None
    fit_time, log_envelope = time[start:stop], np.log(envelope[start:stop])
    slope, intercept = np.polyfit(fit_time, log_envelope, 1)
    residual = rms(log_envelope - (intercept + slope * fit_time))
    return DecayFit(float(-slope), float(intercept), float(fit_time[0]), float(fit_time[-1]),
                    int(fit_time.size), residual)


def tracking_metrics(time, error, settled_after):
    """RMS and max |e| over the whole run and after ``settled_after`` [s], in e's unit."""
    error = np.asarray(error, dtype=float)
    settled = error[np.asarray(time) >= settled_after]
    return {
        'rms': rms(error),
        'max': float(np.max(np.abs(error))),
        'rms_settled': rms(settled),
        'max_settled': float(np.max(np.abs(settled))) if settled.size else math.nan,
    }


def spread(values):
    """Median, 99th percentile and maximum of ``values`` (nan for an empty array)."""
    values = np.asarray(values, dtype=float)
    if not values.size:
        return {'p50': math.nan, 'p99': math.nan, 'max': math.nan}
    p50, p99 = np.percentile(values, (50.0, 99.0))
    return {'p50': float(p50), 'p99': float(p99), 'max': float(np.max(values))}


def loop_timing(period, compute_time, sensor_latency, nominal_period):
    """Control-loop rate, period jitter, missed periods, step time and latency.

    Parameters
    ----------
    period : numpy.ndarray
        Time between consecutive control steps [s].
    compute_time : numpy.ndarray
        Time each control step took [s].
    sensor_latency : numpy.ndarray
        Age of the newest sensor sample when its command was published [s].
    nominal_period : float
        Configured control period [s].

    Returns
    -------
    dict
        ``rate`` [Hz] (1 / mean period), ``jitter`` [s] (standard deviation of the period),
        ``missed_periods`` (steps later than 1.5 nominal periods), and p50/p99/max [s] of the
        period, the step time and the latency.
    """
    period = np.asarray(period, dtype=float)
    period = period[np.isfinite(period) & (period > 0.0)]
    return {
        'nominal_period': nominal_period,
        'rate': 1.0 / float(np.mean(period)) if period.size else math.nan,
        'jitter': float(np.std(period)) if period.size else math.nan,
        'missed_periods': int(np.count_nonzero(period > 1.5 * nominal_period)),
        'period': spread(period),
        'compute_time': spread(compute_time),
        'sensor_latency': spread(sensor_latency),
    }


def unmatched_stamps(stamps):
    """Count, per series, the stamps it lacks that another series of the same ticks has.

    The plant stamps the samples of one tick alike on every sensor topic, so a message lost
    on one topic leaves its stamp on the others.  Only the window that every series covers
    counts (their recordings start and stop at slightly different times).

    Parameters
    ----------
    stamps : dict of str to numpy.ndarray
        Header stamps [ns] of each series.

    Returns
    -------
    dict of str to int
    """
    first = max(int(values[0]) for values in stamps.values())
    last = min(int(values[-1]) for values in stamps.values())
    within = {name: {int(v) for v in values if first <= v <= last}
              for name, values in stamps.items()}
    union = set().union(*within.values())
    return {name: len(union - values) for name, values in within.items()}
