"""Bookkeeping of the controller's sensor inputs: latest sample, age, validity, what is missing.

The controller node hands every received sample to a :class:`SensorWatch` and asks it once per
control period (:meth:`SensorWatch.poll`) whether the law may run.  A required sensor is not
usable when

- no sample has arrived yet (``waiting``: the reference clock has not started),
- its newest sample is older than ``stale_limit`` (stale),
- its newest sample is invalid: a non-finite value or velocity, a value outside the sensor's
  physical range (:func:`sensor_channels`, from the sensor table), or a timestamp earlier
  than the previous sample's.

While any required sensor is not usable the loop holds.  The verdict says whether the hold
is only late data (``late``: every problem is a stale sample, none missing or invalid) and
how long it has lasted (``held_for``): the
:class:`~hydro_backstepping.core.control_loop.ControlLoop` bridges a short late gap with the
last command and commands 0 N for a real loss (the spring centres the spool and the cylinder
stops).  A hold longer than ``restart_after`` ends with ``restart`` set, and the controller
then restarts from the measured state (estimator re-seeded; the reference's time runs on); a
shorter hold resumes in place.  ``python -m benchmarks resume`` measures the policies.

Timestamps are compared only with the same sensor's previous timestamp, never with this
machine's clock, so the plant may run on another host.  Receive times are this process's
steady clock [s]; staleness is measured on it.
"""

from dataclasses import dataclass
import math
from typing import NamedTuple

from hydro_backstepping.core.sensor_table import SENSORS

WAITING, RUNNING, HOLDING = 'waiting', 'running', 'holding'

# Margin of the physical ranges beyond the nominal span, as a fraction of that span: sensor
# noise and an end stop pressed slightly past its nominal position stay valid.
RANGE_MARGIN = 0.1


@dataclass(frozen=True)
class Channel:
    """One sensor input: its name (the topic), unit, physical range and whether the law needs it.

    Parameters
    ----------
    name : str
        Topic name, e.g. ``'cylinder/position'``; warnings name the sensor by it.
    unit : str
        Unit of the value, for messages.
    low, high : float
        Physical range of the value [unit]; a value outside is invalid.
    required : bool
        Whether the loop holds when this sensor is not usable.
    """

    name: str
    unit: str
    low: float
    high: float
    required: bool = True


class Sample(NamedTuple):
    """A valid sample of one sensor."""

    value: float  # [unit of the channel]
    velocity: float  # time derivative of value [unit/s]; None when the sensor gives none
    stamp: float  # sensor timestamp [s]
    receive_time: float  # steady time of receipt [s]


class Verdict(NamedTuple):
    """What the loop may do this period."""

    state: str  # WAITING, RUNNING or HOLDING
    problems: tuple  # (sensor name, reason) for each required sensor that is not usable
    restart: bool  # run from a controller restart: the first period after a long hold
    changed: bool  # the state differs from the previous poll's
    late: bool  # holding only for stale samples: every problem is data late, none is wrong
    held_for: float  # [s] since the hold began, 0 unless HOLDING


def sensor_channels(model, margin=RANGE_MARGIN):
    """Channels of the sensors of the table, with their ranges from the model.

    Each sensor's nominal range (``Sensor.span``, :mod:`~hydro_backstepping.core.sensor_table`)
    is widened by ``margin`` times its span; an optional sensor (the coil current) is not
    required: the law runs without it.

    Parameters
    ----------
    model : ModelParameters
    margin : float
        Widening of every range, as a fraction of its span [-].

    Returns
    -------
    tuple of Channel
    """
    def widened(sensor):
        low, high = sensor.span(model)
        extra = margin * (high - low)
        return Channel(sensor.topic, sensor.unit, low - extra, high + extra, sensor.required)

    return tuple(widened(sensor) for sensor in SENSORS)


class SensorWatch:
    """Latest valid sample, validity and staleness of each sensor; the hold/resume decision.

    Parameters
    ----------
    channels : sequence of Channel
    stale_limit : float
        A sample older than this is stale [s], > 0.
    restart_after : float
        A hold longer than this ends in a restart [s], >= 0.

    Attributes
    ----------
    state : str
        WAITING until every required sensor has given a usable sample, then RUNNING or HOLDING.
    hold_events : int
        Transitions from RUNNING to HOLDING.
    stale_events, invalid_samples : dict of str to int
        Per sensor: transitions from fresh to stale seen by :meth:`poll`; invalid samples.
    samples : dict of str to Sample
        Per sensor: the newest valid sample, or None.  While the state is RUNNING every
        required sensor's is usable.
    """

    def __init__(self, channels, stale_limit, restart_after):
        if not stale_limit > 0.0:
            raise ValueError(f'stale_limit must be > 0 s, got {stale_limit!r}')
        if not restart_after >= 0.0:
            raise ValueError(f'restart_after must be >= 0 s, got {restart_after!r}')
        self.channels = {channel.name: channel for channel in channels}
        self.stale_limit = stale_limit
        self.restart_after = restart_after
        self.state = WAITING
        self.hold_events = 0
        self.stale_events = dict.fromkeys(self.channels, 0)
        self.invalid_samples = dict.fromkeys(self.channels, 0)
        self.samples = dict.fromkeys(self.channels)
        self._invalid_reason = dict.fromkeys(self.channels)
        self._last_stamp = dict.fromkeys(self.channels)
        self._stale = dict.fromkeys(self.channels, False)
        self._hold_start = None

    def update(self, name, receive_time, stamp, value, velocity=None):
        """Record a sample of sensor ``name``; return why it is invalid, or None when valid.

        Parameters
        ----------
        name : str
            Channel name.
        receive_time : float
            Steady time of receipt [s].
        stamp : float
            Sensor timestamp [s].
        value : float
            Measured value [unit of the channel].
        velocity : float or None
            Measured time derivative [unit/s]; None when the sensor gives none.
        """
        channel = self.channels[name]
        previous_stamp = self._last_stamp[name]
        self._last_stamp[name] = stamp
        if not math.isfinite(value):
            return self.reject(name, f'value {value!r} {channel.unit} is not finite')
        if not channel.low <= value <= channel.high:
            return self.reject(name, f'value {value:.6g} {channel.unit} is outside its physical '
                                     f'range [{channel.low:.6g}, {channel.high:.6g}]')
        if velocity is not None and not math.isfinite(velocity):
            return self.reject(name, f'velocity {velocity!r} {channel.unit}/s is not finite')
        if not math.isfinite(stamp):
            return self.reject(name, f'timestamp {stamp!r} s is not finite')
        if previous_stamp is not None and stamp < previous_stamp:
            return self.reject(name, f'timestamp went backwards by {previous_stamp - stamp:.6g} s')
        self.samples[name] = Sample(value, velocity, stamp, receive_time)
        self._invalid_reason[name] = None
        return None

    def reject(self, name, reason):
        """Mark sensor ``name`` invalid until its next valid sample; return ``reason``."""
        self.invalid_samples[name] += 1
        self._invalid_reason[name] = reason
        return reason

    def problem(self, name, now):
        """Why sensor ``name`` is not usable at steady time ``now`` [s], or None when it is."""
        sample = self.samples[name]
        reason = self._invalid_reason[name]
        if reason is None and sample is None:
            return 'no sample received yet'
        if reason is not None:
            return f'invalid: {reason}'
        age = now - sample.receive_time
        if age > self.stale_limit:
            return (f'stale: last sample {1e3 * age:.1f} ms ago, limit '
                    f'{1e3 * self.stale_limit:.1f} ms')
        return None

    def usable(self, name, now):
        """Return the newest sample of sensor ``name`` when usable at ``now`` [s], else None."""
        return self.samples[name] if self.problem(name, now) is None else None

    def poll(self, now):
        """Decide whether the loop runs at ``now`` [s]; see :class:`Verdict`."""
        problems = []
        late = True
        for name, channel in self.channels.items():
            sample = self.samples[name]
            stale = sample is not None and now - sample.receive_time > self.stale_limit
            if stale != self._stale[name]:
                self._stale[name] = stale
                if stale:
                    self.stale_events[name] += 1
            if channel.required:
                wrong = sample is None or self._invalid_reason[name] is not None
                if wrong or stale:
                    problems.append((name, self.problem(name, now)))
                    late = late and not wrong
        previous = self.state
        restart = False
        held_for = 0.0
        if problems:
            if previous == RUNNING:
                self.state = HOLDING
                self.hold_events += 1
                self._hold_start = now
            held_for = now - self._hold_start if self.state == HOLDING else 0.0
        else:
            restart = previous == HOLDING and now - self._hold_start > self.restart_after
            self.state = RUNNING
        return Verdict(self.state, tuple(problems), restart, self.state != previous,
                       bool(problems) and late, held_for)
