"""Sensor bookkeeping: waiting, staleness, invalid samples, holds and restarts, without ROS."""

import math

from hypothesis import given, settings
from hypothesis import strategies as st
import pytest

from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.core.sensor_watch import (
    HOLDING,
    RUNNING,
    WAITING,
    Channel,
    SensorWatch,
    sensor_channels,
)

PERIOD = 1e-3  # [s]
STALE_LIMIT = 5 * PERIOD  # [s]
REQUIRED = ('spool/position', 'cylinder/position', 'cylinder/piston_pressure',
            'cylinder/rod_pressure')
# A value well inside each sensor's range, with the default model.
NOMINAL = {'spool/position': 1e-4, 'cylinder/position': 0.15, 'cylinder/piston_pressure': 3.5e6,
           'cylinder/rod_pressure': 4.0e6, 'solenoid/current': 0.1}


def make_watch(restart_after=2 * STALE_LIMIT):
    return SensorWatch(sensor_channels(ModelParameters()), STALE_LIMIT, restart_after)


def feed_all(watch, time, names=tuple(NOMINAL)):
    """Give every sensor in ``names`` a nominal sample stamped and received at ``time``."""
    for name in names:
        assert watch.update(name, time, time, NOMINAL[name]) is None


def test_channel_ranges_are_the_physical_spans_widened_by_ten_percent():
    channels = {channel.name: channel for channel in sensor_channels(ModelParameters())}
    # z_max = 1 mm, L = 0.3 m, PT..2 PS = 0..14.342 MPa, F_max / K_i = 60 N / 25 N/A = 2.4 A.
    expected = {'spool/position': (-1.2e-3, 1.2e-3), 'cylinder/position': (-0.03, 0.33),
                'cylinder/piston_pressure': (-1.4342e6, 15.7762e6),
                'cylinder/rod_pressure': (-1.4342e6, 15.7762e6),
                'solenoid/current': (-2.88, 2.88)}
    assert set(channels) == set(expected)
    for name, (low, high) in expected.items():
        assert channels[name].low == pytest.approx(low, rel=1e-12)
        assert channels[name].high == pytest.approx(high, rel=1e-12)
        assert channels[name].required == (name in REQUIRED)


def test_waits_until_every_required_sensor_has_a_sample_and_names_the_missing_ones():
    watch = make_watch()
    verdict = watch.poll(0.0)
    assert verdict.state == WAITING and not verdict.changed
    assert [name for name, _ in verdict.problems] == list(REQUIRED)
    assert all(reason == 'no sample received yet' for _, reason in verdict.problems)
    feed_all(watch, 0.0, REQUIRED[:3])
    verdict = watch.poll(1e-3)
    assert verdict.state == WAITING
    assert verdict.problems == (('cylinder/rod_pressure', 'no sample received yet'),)
    feed_all(watch, 1e-3, REQUIRED[3:])  # the optional coil current never arrives
    verdict = watch.poll(1e-3)
    assert verdict == (RUNNING, (), False, True, False, 0.0)
    assert watch.poll(1.5e-3) == (RUNNING, (), False, False, False, 0.0)


def test_a_sensor_older_than_the_stale_limit_holds_the_loop_and_is_named():
    watch = make_watch()
    feed_all(watch, 0.0)
    assert watch.poll(0.0).state == RUNNING
    feed_all(watch, 4e-3, [name for name in REQUIRED if name != 'cylinder/position'])
    assert watch.poll(STALE_LIMIT).state == RUNNING  # exactly at the limit: still fresh
    verdict = watch.poll(6e-3)
    assert verdict.state == HOLDING and verdict.changed
    assert verdict.problems == (('cylinder/position',
                                 'stale: last sample 6.0 ms ago, limit 5.0 ms'),)
    assert verdict.late and verdict.held_for == 0.0  # only late data: the loop may coast
    verdict = watch.poll(7e-3)
    assert verdict.state == HOLDING and verdict.late
    assert verdict.held_for == pytest.approx(1e-3)
    # An invalid sample beside the late one is no longer only late data.
    watch.update('cylinder/rod_pressure', 7e-3, 7e-3, math.nan)
    assert not watch.poll(7e-3).late
    assert watch.stale_events == {'spool/position': 0, 'cylinder/position': 1,
                                  'cylinder/piston_pressure': 0, 'cylinder/rod_pressure': 0,
                                  'solenoid/current': 1}
    assert watch.hold_events == 1


@pytest.mark.parametrize('value, velocity, reason', [
    (math.nan, None, 'invalid: value nan m is not finite'),
    (math.inf, None, 'invalid: value inf m is not finite'),
    (0.331, None, 'invalid: value 0.331 m is outside its physical range [-0.03, 0.33]'),
    (-0.031, None, 'invalid: value -0.031 m is outside its physical range [-0.03, 0.33]'),
    (0.15, math.nan, 'invalid: velocity nan m/s is not finite'),
])
def test_an_invalid_sample_holds_until_the_next_valid_one(value, velocity, reason):
    watch = make_watch()
    feed_all(watch, 0.0)
    assert watch.poll(0.0).state == RUNNING
    assert watch.update('cylinder/position', 1e-3, 1e-3, value, velocity) == reason[9:]
    verdict = watch.poll(1e-3)
    assert verdict.state == HOLDING and not verdict.late  # wrong data, not late data
    assert verdict.problems == (('cylinder/position', reason),)
    assert watch.usable('cylinder/position', 1e-3) is None
    assert watch.update('cylinder/position', 2e-3, 2e-3, 0.151, 0.02) is None
    verdict = watch.poll(2e-3)
    # A one-period hold resumes without a restart.
    assert verdict == (RUNNING, (), False, True, False, 0.0)
    assert watch.usable('cylinder/position', 2e-3) == (0.151, 0.02, 2e-3, 2e-3)
    assert watch.invalid_samples['cylinder/position'] == 1


def test_a_timestamp_going_backwards_is_invalid_and_the_next_later_one_recovers():
    watch = make_watch()
    feed_all(watch, 0.0)
    assert watch.update('cylinder/rod_pressure', 1e-3, 10.0, 4e6) is None
    reason = watch.update('cylinder/rod_pressure', 2e-3, 9.997, 4e6)
    assert reason == 'timestamp went backwards by 0.003 s'
    assert watch.poll(2e-3).problems == (('cylinder/rod_pressure', f'invalid: {reason}'),)
    # Compared with the previous sample, not the largest stamp seen: a sensor whose clock was
    # reset recovers at its second sample.
    assert watch.update('cylinder/rod_pressure', 3e-3, 9.998, 4e6) is None
    assert watch.poll(3e-3).state == RUNNING
    assert watch.update('cylinder/rod_pressure', 4e-3, 9.998, 4e6) is None  # equal: valid


def test_only_a_hold_longer_than_restart_after_ends_in_a_restart():
    watch = make_watch(restart_after=10e-3)
    feed_all(watch, 0.0)
    watch.poll(0.0)
    watch.update('spool/position', 1e-3, 1e-3, math.nan)
    assert watch.poll(1e-3).state == HOLDING
    feed_all(watch, 11e-3)
    assert watch.poll(11e-3) == (RUNNING, (), False, True, False, 0.0)  # held exactly 10 ms
    watch.update('spool/position', 12e-3, 12e-3, math.nan)
    assert watch.poll(12e-3).state == HOLDING
    feed_all(watch, 22.5e-3)
    assert watch.poll(22.5e-3) == (RUNNING, (), True, True, False, 0.0)  # held 10.5 ms
    assert watch.poll(23e-3) == (RUNNING, (), False, False, False, 0.0)  # once only
    assert watch.hold_events == 2


def test_the_optional_current_never_holds_the_loop():
    watch = make_watch()
    feed_all(watch, 0.0)
    assert watch.update('solenoid/current', 1e-3, 1e-3, 3.0) is not None  # beyond 2.88 A
    assert watch.poll(1e-3).state == RUNNING
    assert watch.usable('solenoid/current', 1e-3) is None
    assert watch.usable('cylinder/position', 1e-3) == (0.15, None, 0.0, 0.0)


def test_constructor_rejects_limits_that_are_not_positive():
    channels = (Channel('cylinder/position', 'm', 0.0, 0.3),)
    with pytest.raises(ValueError, match='stale_limit must be > 0 s'):
        SensorWatch(channels, 0.0, 0.0)
    with pytest.raises(ValueError, match='restart_after must be >= 0 s'):
        SensorWatch(channels, 1e-3, math.nan)


# Segments of a run: (periods, sensors silent throughout, sensor and kind of its first sample).
SEGMENTS = st.lists(st.tuples(
    st.integers(1, 25), st.sets(st.sampled_from(REQUIRED)), st.sampled_from(REQUIRED),
    st.sampled_from(['valid', 'valid', 'nan', 'range', 'backwards'])), max_size=12)


@settings(max_examples=300, deadline=None)
@given(SEGMENTS)
def test_the_verdict_matches_an_independent_reading_of_the_rules(segments):
    # Independent model: per sensor the receive time of its last sample if that was valid
    # (else None) and the stamp it carried; the hold start; whether the loop ever ran.
    watch = make_watch()
    last_valid, last_stamp = dict.fromkeys(REQUIRED), dict.fromkeys(REQUIRED)
    ever_running, hold_start, step = False, None, 0
    for periods, silent, faulty, kind in segments:
        for period in range(periods):
            step += 1
            now = step * PERIOD
            for name in REQUIRED:
                if name in silent:
                    continue
                sample_kind = kind if name == faulty and period == 0 else 'valid'
                stamp = now - 1.0 if sample_kind == 'backwards' else now
                value = {'nan': math.nan, 'range': 1e9}.get(sample_kind, NOMINAL[name])
                previous = last_stamp[name]
                watch.update(name, now, stamp, value)
                last_stamp[name] = stamp
                in_order = previous is None or stamp >= previous
                last_valid[name] = now if math.isfinite(value) and value < 1e9 and in_order \
                    else None
            usable = all(last_valid[name] is not None and now - last_valid[name] <= STALE_LIMIT
                         for name in REQUIRED)
            verdict = watch.poll(now)
            assert (not verdict.problems) == usable
            if usable:
                assert verdict.state == RUNNING
                assert verdict.restart == (hold_start is not None
                                           and now - hold_start > 2 * STALE_LIMIT)
                ever_running, hold_start = True, None
            else:
                assert verdict.state == (HOLDING if ever_running else WAITING)
                if ever_running and hold_start is None:
                    hold_start = now
