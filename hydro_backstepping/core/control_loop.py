"""The controller's loop, driven by an explicit time: samples in, one command per period out.

:class:`ControlLoop` is what the controller node runs and what the offline simulation runs: it
keeps the newest sample of each sensor in a
:class:`~hydro_backstepping.core.sensor_watch.SensorWatch`, decides each period whether the
law may run, steps the :class:`~hydro_backstepping.core.tracking_controller.TrackingController` and
keeps the loop's statistics.  It never reads a clock for its decisions: every call says what
time it is, in the clock of the caller (the steady clock in ``wall`` mode, simulated time in
``lockstep`` and offline), so the same sequence of calls gives the same commands on any
machine.  Only ``compute_time`` in the status is measured, on the performance counter.

Status (``STATUS_FIELDS``): the
:class:`~hydro_backstepping.core.tracking_controller.ControllerStatus` of the step, then
``period`` (time since the previous step), ``compute_time`` (from the call to the force) and
``sensor_latency`` (from the stamp of the encoder sample the law ran on to the step, in the
stamps' clock: the age of the state it commanded on), all in seconds.
Non-finite values are sent as 0 and counted.
"""

import math
import time
from typing import NamedTuple, Optional

from hydro_backstepping.core.sensor_table import CYLINDER_POSITION, measurement_of
from hydro_backstepping.core.sensor_watch import RUNNING, SensorWatch, sensor_channels
from hydro_backstepping.core.tracking_controller import FAULT_NAMES, ControllerStatus

TIMING_FIELDS = ('period', 'compute_time', 'sensor_latency')
STATUS_FIELDS = ControllerStatus._fields + TIMING_FIELDS

LATE_PERIOD = 1.5  # a step more than this many periods after the previous one is late
# The stale limit leaves room for the age of the samples on a machine that cannot hold the
# rate, where the law runs on the state predicted over that age; a shorter one holds and
# restarts the loop there (trials in docs/nodes.md, "Controller").
STALE_PERIODS = 20  # default: a sample older than this many periods is stale
# Bridging late samples with the last command for up to COAST_LIMIT and re-seeding the estimator
# at every resume is the policy of ``python -m benchmarks resume`` with the smallest mean
# excursion from the running reference (docs/benchmarks/, "Riding through a sensor loss").
RESTART_PERIODS = 0  # default: a longer hold restarts the controller from the measured state
COAST_LIMIT = 0.1  # [s] default: late samples keep the last command this long, then 0 N
PREDICT_DELAY = True  # default: the law runs on the state predicted over the sample's age


def seconds(nanoseconds):
    """Time [s] of an integer time in ns, as ``sec + 1e-9 nanosec`` of a ROS stamp gives it.

    The offline loop converts its tick times with this too, so that it computes with the very
    same floats as a node that reads them from message stamps.
    """
    sec, nanosec = divmod(nanoseconds, 1_000_000_000)
    return sec + 1e-9 * nanosec


def control_ratio(control_period, sensor_period):
    """Sensor periods per control period; ValueError unless a whole number of them.

    Parameters
    ----------
    control_period, sensor_period : float
        [s]

    Returns
    -------
    int
    """
    ratio = round(control_period / sensor_period)
    if ratio < 1 or round(1e9 * control_period) != ratio * round(1e9 * sensor_period):
        raise ValueError(
            f'the control period ({1e3 * control_period:g} ms) must be the sensor period '
            f'({1e3 * sensor_period:g} ms) or a whole multiple of it: choose control_rate = '
            f'sensor_rate / N')
    return ratio


class LoopOutput(NamedTuple):
    """What one period gives: the command, the status of the step, the verdict on the sensors."""

    force: float  # [N] to publish, finite: the last command while coasting, 0 while holding
    status: Optional[list]  # STATUS_FIELDS values when the law ran, else None
    verdict: object  # sensor_watch.Verdict


class ControlLoop:
    """Sensor bookkeeping, hold/resume decision and the controller step of one period.

    Parameters
    ----------
    controller : TrackingController
    watch : SensorWatch
        Its stale and restart limits are in the clock of the times passed to :meth:`step`.
    statistics_window : int
        Compute times kept for the percentiles of the diagnostics (the last this many steps).
    coast_limit : float
        Longest hold [s] bridged with the last command when every problem is a late (stale)
        sample; a longer one, or any missing or invalid sample, commands 0 N.
    predict_delay : bool
        Run the law at the step's time on the state the model predicts over the encoder
        sample's age (``stamp_now`` of :meth:`step` less its stamp), not at the sample's time.

    Attributes
    ----------
    ticks, steps, late_periods, restarts, coasts, non_finite_outputs, clock_steps : int
        Periods run, periods where the law ran, late periods, restarts after a long hold,
        periods that kept the last command, non-finite values replaced by 0 in the output,
        steps of the sensors' clock (each restarts the controller too, not counted there).
    fault_counts : dict of int to int
        Steps per fault code of the controller.
    last_fault : int
        The most recent non-zero fault code (0 when none so far).
    compute_times : list of float
        Compute time [s] of the last ``statistics_window`` steps (a ring).
    """

    def __init__(self, controller, watch, statistics_window=1000, coast_limit=COAST_LIMIT,
                 predict_delay=PREDICT_DELAY):
        if not coast_limit >= 0.0:
            raise ValueError(f'coast_limit must be >= 0 s, got {coast_limit!r}')
        self.controller = controller
        self.watch = watch
        self.period = controller.period
        self.coast_limit = coast_limit
        self.predict_delay = predict_delay
        self.ticks = 0
        self.steps = 0
        self.late_periods = 0
        self.restarts = 0
        self.coasts = 0
        self._last_force = 0.0
        self.non_finite_outputs = 0
        self.clock_steps = 0
        self.last_clock_step = 0.0  # [s] the sensors' clock was set forward by, the latest time
        self.fault_counts = dict.fromkeys(FAULT_NAMES, 0)
        self.last_fault = 0
        self.compute_times = [0.0] * max(1, statistics_window)
        self._last_step = None
        self._last_stamp = None  # of the piston position the law last ran on
        self._last_law_step = None  # loop time of that step [s]
        # sample(name, receive_time, stamp, value, velocity=None): take a sample of a sensor;
        # return why it is invalid, or None.  reject(name, reason): mark it invalid until its
        # next valid sample.  The watch's own methods, bound here: called five times a period.
        self.sample = watch.update
        self.reject = watch.reject

    @classmethod
    def around(cls, controller, stale_periods=STALE_PERIODS, restart_periods=RESTART_PERIODS,
               coast_limit=COAST_LIMIT, predict_delay=PREDICT_DELAY, statistics_window=1000):
        """Return the loop around ``controller``: its model's sensors, limits in periods.

        The node's loop parameters (``stale_periods``, ``restart_periods``, ``coast_limit``,
        ``predict_delay``) are this method's keywords.
        """
        period = controller.period
        return cls(controller, SensorWatch(sensor_channels(controller.model),
                                           stale_periods * period, restart_periods * period),
                   statistics_window, coast_limit, predict_delay)

    def coasting(self, verdict):
        """Whether a period with ``verdict`` keeps the last command: late samples, short hold."""
        return verdict.late and verdict.held_for <= self.coast_limit

    def recent_compute_times(self):
        """Compute times [s] of the steps in the window, oldest first not guaranteed."""
        return self.compute_times[:min(self.steps, len(self.compute_times))]

    def step(self, now, stamp_now=None):
        """Run the period that starts at ``now`` [s]: the law when every sensor is usable.

        ``stamp_now`` [s] is the same instant in the clock of the samples' stamps (ROS time in
        ``wall`` mode); by default ``now``, as in lockstep and offline, where they are one.

        Returns
        -------
        LoopOutput
        """
        started = time.perf_counter()
        stamp_now = now if stamp_now is None else stamp_now
        period = self.period if self._last_step is None else now - self._last_step
        self._last_step = now
        self.ticks += 1
        if period > LATE_PERIOD * self.period:
            self.late_periods += 1
        watch = self.watch
        verdict = watch.poll(now)
        if verdict.state != RUNNING:
            if self.coasting(verdict):
                self.coasts += 1
                return LoopOutput(self._last_force, None, verdict)
            self.controller.hold(stamp_now)
            self._last_force = 0.0
            return LoopOutput(0.0, None, verdict)
        if verdict.restart:
            self.controller.restart()
            self.restarts += 1
        x, measurement = self._measurement()
        periods = self._periods_since_last_law_step(x.stamp, now)
        # The law runs at the time the encoder sampled, not at the step or the receipt: the
        # state and the reference belong to one instant, however the two loops are phased and
        # however long the sample took to come.  With predict_delay it runs at now, where the
        # command starts to act, on the state the model predicts from the sample's (an age
        # beyond the stale limit is an offset between the hosts' clocks, not a delay).
        lead = min(max(stamp_now - x.stamp, 0.0), watch.stale_limit) if self.predict_delay else 0.0
        status = self.controller.step(x.stamp, measurement, periods, lead)
        compute_time = time.perf_counter() - started
        self.compute_times[self.steps % len(self.compute_times)] = compute_time
        self.steps += 1
        fault = int(status.fault)
        self.fault_counts[fault] += 1
        if fault:
            self.last_fault = fault
        values = [*status, period, compute_time, stamp_now - x.stamp]
        if not all(map(math.isfinite, values)):
            for index, value in enumerate(values):
                if not math.isfinite(value):
                    values[index] = 0.0
                    self.non_finite_outputs += 1
        self._last_force = self.finite(status.force)
        return LoopOutput(self._last_force, values, verdict)

    def _measurement(self):
        """Return the encoder's sample and the Measurement of the usable samples."""
        samples = self.watch.samples  # RUNNING: every required sample is usable
        # An optional sensor's is the newest valid one, fresh or not: the law omits it.
        return samples[CYLINDER_POSITION.topic], measurement_of(samples)

    def _periods_since_last_law_step(self, stamp, now):
        """Return the control periods the encoder's ``stamp`` [s] is past the previous one.

        The sensors are sampled together: the encoder's stamps time the estimator's update.
        Stamps further on than the time that passed here, by more than the stale limit: the
        sensors' clock was set forward (a driver's clock stepped), nothing moved that far.  The
        estimator then starts again from this measurement (it cannot predict across hours),
        and the reference runs on from where it was.
        """
        periods = 1 if self._last_stamp is None else max(
            0, round((stamp - self._last_stamp) / self.period))
        if periods > 1:
            clock_step = (stamp - self._last_stamp) - (now - self._last_law_step)
            if clock_step > self.watch.stale_limit:
                self.controller.restart(clock_step)
                self.clock_steps += 1
                self.last_clock_step = clock_step
        self._last_stamp, self._last_law_step = stamp, now
        return periods

    def finite(self, force):
        """Return ``force`` [N], or 0 N (counted) when it is not finite."""
        if math.isfinite(force):
            return force
        self.non_finite_outputs += 1
        return 0.0


class OverrunWatch:
    """Tell when a loop on the wall clock does not hold its rate.

    Every ``window`` seconds it compares the periods the loop ran with the ones it should
    have: more than ``late_share`` of them late or missing means this machine does not hold
    the rate, and :meth:`update` returns a one-line message with the measured rate and what to
    do instead.

    Parameters
    ----------
    period : float
        Control period [s].
    window : float
        Length of a judged window [s].
    late_share : float
        Share of late or missing periods that counts as an overrun.
    """

    def __init__(self, period, window=1.0, late_share=0.05):
        self.period = period
        self.window = window
        self.late_share = late_share
        self.overloaded = False
        self._start = None  # (time [s], ticks, late periods) at the start of the window

    def update(self, now, ticks, late_periods):
        """Judge the window ending at ``now`` [s]; return the message of an overrun, or None.

        Parameters
        ----------
        now : float
            Steady time [s].
        ticks, late_periods : int
            The loop's counters so far (:class:`ControlLoop`).
        """
        if self._start is None:
            self._start = (now, ticks, late_periods)
            return None
        start, start_ticks, start_late = self._start
        elapsed = now - start
        if elapsed < self.window:
            return None
        self._start = (now, ticks, late_periods)
        expected = elapsed / self.period
        ran = ticks - start_ticks
        late = max(late_periods - start_late, expected - ran)
        self.overloaded = late > self.late_share * expected
        if not self.overloaded:
            return None
        rate = ran / elapsed
        return (f'this machine does not hold {1.0 / self.period:g} Hz in wall mode: '
                f'{rate:.0f} Hz achieved, {100.0 * late / expected:.0f} % of the periods late '
                f'or missed over the last {elapsed:.1f} s; run in lockstep (time_mode: lockstep, '
                f"the trial's default) or at a rate it holds (control_rate <= {rate:.0f} Hz)")
