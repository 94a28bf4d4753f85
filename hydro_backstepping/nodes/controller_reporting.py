"""What the controller node says of its loop: the log lines and the diagnostics status.

:class:`LoopMonitor` watches the :class:`~hydro_backstepping.core.control_loop.ControlLoop`
after each period: it logs holds, coasting, restarts, steps of the sensors' clock, law faults
and a violent start (throttled, :mod:`~hydro_backstepping.nodes.throttle`), tells in wall mode
when the machine does not hold the control rate, and builds the values of the node's
``diagnostics`` status (task ``TASK``; levels as :mod:`~hydro_backstepping.nodes.diagnostics`
defines them).
"""

import time

import numpy as np

from hydro_backstepping.core.control_loop import STATUS_FIELDS, OverrunWatch
from hydro_backstepping.core.laws import (
    DEFAULT_LAW,
    UNRESOLVED_MODES_LAW,
    configuration_problems,
    default_law,
    law_named,
)
from hydro_backstepping.core.sensor_watch import RUNNING, WAITING
from hydro_backstepping.core.tracking_controller import FAULT_NAMES
from hydro_backstepping.nodes.diagnostics import ERROR, NO_HARDWARE, OK, STALE, WARN
from hydro_backstepping.nodes.throttle import LogThrottle

TASK = 'control loop'  # the diagnostics status: "<node>: control loop"
HARDWARE_ID = NO_HARDWARE  # the controller drives the valve through the plant's topics
PLANT_SILENCE = 2.0  # [s] lockstep: no sample for this long is reported on diagnostics
START_ERROR = 5e-3  # [m] a larger tracking error at the reference's start is warned of
OVERRUN_THROTTLE = 10.0  # [s] between repeated warnings that the machine does not hold the rate
INACTIVE_MESSAGE = 'inactive: no commands (the last was 0 N)'  # the node's diagnostics, inactive


class LoopMonitor:
    """The log and the diagnostics of one control loop.

    Parameters
    ----------
    loop : ControlLoop
        The loop the node runs.
    logger : rclpy.impl.rcutils_logger.RcutilsLogger
        The node's logger.
    model : ModelParameters
        The shared model, to warn of a reference beyond the physics.
    clock : RigClock
        The rig's clocks: time mode and control period.
    silence : callable, optional
        Returns the steady time [s] since the plant's newest sample (lockstep: the plant is
        the clock).
    judge_rate : bool
        Whether to say when the machine does not hold the control rate (wall: it must; in
        lockstep no period is late).
    """

    def __init__(self, loop, logger, model, clock, silence=None, judge_rate=True):
        self._loop, self._logger, self._model = loop, logger, model
        self._time_mode, self._period = clock.time_mode, clock.control_period
        self._silence = silence
        self._problems = ()
        self._coasting = False  # the latest period kept the last command (late samples)
        self._overrun = OverrunWatch(self._period) if judge_rate else None
        self._overload = ''  # the overrun message while the loop does not hold its rate
        self._faults_reported = 0  # fault steps counted by the previous diagnostics
        self._clock_steps_reported = 0  # of the loop, logged
        self._log_due = LogThrottle()
        self._diagnostics_window = (None, 0)  # (loop time, ticks) of the previous diagnostics
        self.last_now = None  # loop time of the latest period [s]

    def stepped(self, now, output):
        """Log what the period that started at ``now`` [s] did, throttled.

        ``output`` is the period's :class:`~hydro_backstepping.core.control_loop.ControlLoop`
        step: a hold (no status) or a step of the law.
        """
        self.last_now = now
        verdict = output.verdict
        self._problems = verdict.problems
        coasted, self._coasting = self._coasting, self._loop.coasting(verdict)
        if output.status is None:
            self._warn_hold(verdict, coasted)
            return
        if verdict.changed and self._log_due('running'):
            self._logger.info(
                'all sensors usable: running' + (', controller restarted from the measured '
                                                 'state' if verdict.restart else ''))
        if self._loop.clock_steps != self._clock_steps_reported and self._log_due('clock'):
            self._clock_steps_reported = self._loop.clock_steps
            self._logger.warning(
                f'the sensor stamps jumped {self._loop.last_clock_step:.3f} s ahead of the '
                f'time that passed here (the clock of the sensors was set): the estimator '
                f'started again from the measurement and the reference runs on from where it '
                f'was ({self._loop.clock_steps} so far)')
        fault = self._loop.last_fault if int(output.status[STATUS_FIELDS.index('fault')]) else 0
        if fault and self._log_due('fault'):
            self._logger.warning(f'law fault: {FAULT_NAMES[fault]} '
                                 f'({self._loop.fault_counts[fault]} steps so far)')
        if output.status[0] == 0.0:  # the reference clock starts
            self._warn_start_error(output.status)

    def _warn_start_error(self, status):
        """Warn when the piston starts far from x_d(0): the law's first move is then violent."""
        error = status[STATUS_FIELDS.index('tracking_error')]
        if abs(error) > START_ERROR:
            self._logger.warning(
                f'the piston starts {1e3 * abs(error):.1f} mm from the reference start x_d(0) = '
                f'{status[STATUS_FIELDS.index("reference_position")]:.4g} m: the law closes that '
                f'gap at up to the force limit, with a large transient; start the plant there '
                f'(initial_piston_position) or move the reference (reference.offset)')

    def _warn_hold(self, verdict, coasted):
        """Log a period without the law, throttled; ``coasted``: the previous period coasted."""
        what = '; '.join(f'{name} {reason}' for name, reason in verdict.problems)
        if verdict.state == WAITING:
            if self._log_due('waiting'):
                self._logger.info(f'waiting for sensors, commanding 0 N: {what}')
        elif self._coasting:
            if self._log_due('coasting'):
                self._logger.warning(f'sensors late, keeping the last command for up to '
                                          f'{1e3 * self._loop.coast_limit:g} ms: {what}')
        elif verdict.changed or coasted:
            if self._log_due('holding'):
                self._logger.warning(f'holding at 0 N: {what}')
        elif self._log_due('holding'):
            self._logger.warning(f'still holding at 0 N: {what}')

    def warn_invalid(self, name, reason):
        """Log an invalid sample of sensor ``name`` (``reason`` None: valid), throttled."""
        if reason is not None and self._log_due(name):
            self._logger.warning(f'{name}: invalid sample: {reason}')

    def warn_beyond_physics(self, reference, law, pressure_range):
        """Warn, a line each, of what the rig cannot do (``laws.configuration_problems``).

        Nothing is refused: the trial then shows the physics at its limits, which the status
        (conditions (27), (59), the force limit) and the report flag.  Where ``law`` is the
        PID that the rig's rate makes its default law, one line says why.
        """
        for problem in configuration_problems(self._model, reference, law, self._period,
                                              pressure_range):
            self._logger.warning(problem)
        if law == UNRESOLVED_MODES_LAW == default_law(self._model, self._period):
            self._logger.info(
                f'law {law}: the default at {1.0 / self._period:g} Hz on this rig, where '
                f'{DEFAULT_LAW} needs control_rate >= '
                f'{law_named(DEFAULT_LAW).lowest_control_rate(self._model)} Hz; set law to '
                f'choose another')

    def summary(self):
        """Return the loop's diagnostics level and its state in a few words.

        STALE ``lockstep: no samples ...`` (the plant, the rig's clock, is silent) or
        ``waiting for sensors: <sensors>``; OK ``running``; WARN ``coasting: stale <sensor>``
        (late samples, the last command kept); ERROR ``holding: stale <sensor>`` (or
        ``invalid <sensor>``: 0 N, not controlling).
        """
        state = self._loop.watch.state
        silence = 0.0 if self._silence is None else self._silence()
        if silence > PLANT_SILENCE:
            return STALE, (f'lockstep: no samples for {silence:.1f} s, waiting for the plant '
                           f'(the clock of the rig)')
        if state == RUNNING:
            return OK, 'running'
        if state == WAITING:
            return STALE, 'waiting for sensors: ' + ', '.join(name for name, _ in self._problems)
        problems = ', '.join(f'{reason.split(":")[0]} {name}' for name, reason in self._problems)
        if self._coasting:
            return WARN, 'coasting: ' + problems
        return ERROR, 'holding: ' + problems

    def _judge_overrun(self):
        """In wall mode: say once a while when this machine does not hold the control rate."""
        if self._overrun is None:
            return
        message = self._overrun.update(time.monotonic(), self._loop.ticks, self._loop.late_periods)
        if message is not None:
            self._overload = message
            if self._log_due('overrun', OVERRUN_THROTTLE):
                self._logger.warning(message)
        elif not self._overrun.overloaded:
            self._overload = ''

    def diagnostics(self):
        """Return the diagnostics ``(level, message, values)`` since the previous call.

        The level is that of :meth:`summary`, raised from OK to WARN when the law faulted
        since the previous call or while the machine does not hold the control rate.
        """
        self._judge_overrun()
        loop, watch = self._loop, self._loop.watch
        now, ticks = self.last_now, loop.ticks
        start, start_ticks = self._diagnostics_window
        self._diagnostics_window = (now, ticks)
        recent = loop.recent_compute_times()
        p50, p99 = np.percentile(recent, (50, 99)) if len(recent) else (0.0, 0.0)
        values = {
            'state': watch.state,
            'law': loop.controller.law,
            'time_mode': self._time_mode,
            'control_rate [Hz]': 1.0 / self._period,
            'achieved_rate [Hz]': (ticks - start_ticks) / (now - start)
            if start is not None and now > start else 0.0,
            'compute_time_p50 [s]': p50,
            'compute_time_p99 [s]': p99,
            'steps': loop.steps,
            'late_periods': loop.late_periods,
            'holds': watch.hold_events,
            'coasts': loop.coasts,
            'restarts': loop.restarts,
            'clock_steps': loop.clock_steps,
            'non_finite_outputs': loop.non_finite_outputs,
            'problems': '; '.join(f'{name} {reason}' for name, reason in self._problems),
            'overload': self._overload,
        }
        values.update((f'stale_events.{name}', count)
                      for name, count in watch.stale_events.items())
        values.update((f'invalid_samples.{name}', count)
                      for name, count in watch.invalid_samples.items())
        values.update((f'faults.{code}', count) for code, count in loop.fault_counts.items()
                      if code)
        values['last_fault'] = FAULT_NAMES[loop.last_fault]
        faults = loop.steps - loop.fault_counts[0]
        level, message = self.summary()
        if level == OK and (faults != self._faults_reported or self._overload):
            level = WARN
        self._faults_reported = faults
        return level, message, values
