"""One control step: measurement in, solenoid force out, with everything a trial watches.

:class:`TrackingController` joins the reference, the state estimator, a control law and the
monitoring of Theorem 1's conditions.  The controller node and the offline simulator both drive
this same object, so what is tuned offline is what runs over DDS.

Laws (``LAWS``, one record each in :mod:`hydro_backstepping.core.laws`, which the step
dispatches through): ``backstepping`` (weighted, the default), ``backstepping_paper`` (all
weights one, as printed), ``pid`` (the baseline), and the laws of
:mod:`hydro_backstepping.core.extended_laws`: ``backstepping_integral`` (integral action in
the first step), ``backstepping_adaptive`` (that, with online estimates of the flow-gain
ratio, the load force and a friction force) and ``backstepping_observer`` (the integral and
the flow-gain ratio, with the load force from the piston observer's disturbance estimate), and
``backstepping_predictive`` (the observer law evaluated at the state the model predicts for
the middle of the hold, T/2 + ``extension.prediction_lead`` ahead; its memory moves with the
errors at the sample).  The extended laws integrate their memory once per period (forward
Euler); the integral holds while the force is limited and the error would deepen the limit
(clamping, as the PID), theta-hat holds while the command or the spool is at its limit, and
every estimate holds on a step that commands 0 N.  Whatever the
law, the backstepping errors are evaluated for monitoring with the configured backstepping
gains.

Delay.  On the wall clock a measurement is old when its step runs; :meth:`~TrackingController
.step`'s ``lead`` is that age.  The law then runs on the state the model predicts for the end of
the lead (:func:`~hydro_backstepping.core.model.predicted_state`, compiled), under the commands
this controller sent since the measurement, each from the time it was sent, and on the
reference at that time; the estimator takes, over each measurement's interval, the mean of the
commands that acted in it.  With no lead (lockstep, offline) both are the plain sampled loop's.

Safety.  The true plant can push a chamber pressure past PS or PT for a while (a spool that
shuts on a moving load intensifies the rod side), where condition (27) fails and the square
roots of the model are undefined.  The law then runs on the pressures moved back inside the
span by ``model.PRESSURE_GUARD`` and the step reports ``FAULT_CONDITION_27``: the loop keeps
steering the pressures back instead of letting go of a moving load.  Where the law cannot be
evaluated at all (a non-finite measurement, the piston outside the cylinder, zeta (49) not
positive, a non-finite result) the step commands 0 N, which lets the spring centre the spool
so the cylinder holds, and says why in ``fault``.  The force is limited to the solenoid's
+-F_max.
"""

from bisect import bisect_right
import math
from typing import NamedTuple

from hydro_backstepping.core.backstepping import CompiledLaw
from hydro_backstepping.core.conditions import pressure_margin, spool_margin
from hydro_backstepping.core.estimation import StateEstimator
from hydro_backstepping.core.extended_laws import Estimates, ExtensionGains, initial_estimates
from hydro_backstepping.core.laws import (
    LawInputs,
    inside_condition_27,
    law_named,
    predicted_within,
)
from hydro_backstepping.core.model import ModelDomainError, check_domain
from hydro_backstepping.core.pid import PositionPid

SPOOL_SATURATION = 0.9  # fraction of z_max beyond which the spool counts as at its stop

(FAULT_NONE, FAULT_DOMAIN, FAULT_ZETA, FAULT_NON_FINITE, FAULT_BAD_MEASUREMENT,
 FAULT_CONDITION_27) = range(6)
FAULT_NAMES = {
    FAULT_NONE: 'none',
    FAULT_DOMAIN: 'piston outside the cylinder (16): commanding 0 N',
    FAULT_ZETA: 'zeta (49) not positive: the law is singular, commanding 0 N',
    FAULT_NON_FINITE: 'the law gave a non-finite force: commanding 0 N',
    FAULT_BAD_MEASUREMENT: 'a non-finite measurement: commanding 0 N, estimator kept',
    FAULT_CONDITION_27: 'a pressure outside (PT, PS), condition (27): law on clipped pressures',
}
# Faults after which the step commands 0 N; FAULT_CONDITION_27 only flags the step.
REFUSING_FAULTS = frozenset((FAULT_DOMAIN, FAULT_ZETA, FAULT_NON_FINITE, FAULT_BAD_MEASUREMENT))


class ControllerStatus(NamedTuple):
    """Signals of one control step, in SI units; published and recorded as one array."""

    time: float  # reference time t [s] since the controller started
    reference_position: float  # x_d [m]
    reference_velocity: float  # x_d-dot [m/s]
    reference_acceleration: float  # x_d-ddot [m/s^2]
    estimated_position: float  # x used by the law [m]
    estimated_velocity: float  # x-dot used by the law [m/s]
    estimated_spool_velocity: float  # z-dot used by the law [m/s]
    tracking_error: float  # e = x_d - x (28) [m]
    filtered_error: float  # r (29) [m/s]
    force_error: float  # eta_f (30) [N]
    spool_function_error: float  # eta_z (31) [N/s]
    spool_velocity_error: float  # eta_1 (33) [m/s]
    lyapunov: float  # weighted V (60) [J]
    zeta: float  # (49), positive where the law is defined
    pressure_margin: float  # condition (27), fraction of PS - PT
    spool_margin: float  # condition (59): 1 - gamma |z|
    law_force: float  # u of the law before the actuator limit [N]
    force: float  # commanded u [N]
    fault: float  # FAULT_* code, 0 when the law ran


class CommandHistory:
    """The commands sent, each with the time [s] it acts from, in the clock of the stamps."""

    def __init__(self):
        self.forget()

    def forget(self):
        """Start the history over: 0 N since ever."""
        self._times, self._forces = [-math.inf], [0.0]

    def sent(self, time, force, latest_stamp):
        """Record that ``force`` [N] acts from ``time`` [s] on.

        What acted only before ``latest_stamp`` [s] (the start of the next interval) is
        dropped; None keeps all.
        """
        times, forces = self._times, self._forces
        if force == forces[-1]:
            return  # the same force acts on
        if time < times[-1]:  # a clock that went back: the newest command is all there is
            times[:], forces[:] = [-math.inf], forces[-1:]
        times.append(time)
        forces.append(force)
        if latest_stamp is not None:
            first = bisect_right(times, latest_stamp) - 1
            if first > 0:
                del times[:first], forces[:first]

    def segments(self, start, end):
        """(duration [s], force [N]) of each command that acted within [start, end].

        The first is the command acting at ``start``, also over an empty interval.
        """
        times, forces = self._times, self._forces
        index = bisect_right(times, start) - 1
        while True:
            following = times[index + 1] if index + 1 < len(times) else math.inf
            until = min(following, end)
            yield until - start, forces[index]
            if until >= end:
                return
            start, index = until, index + 1

    def mean(self, start, end):
        """Return the mean command [N] over [start, end]: what the estimator takes as held."""
        segments = list(self.segments(start, end))
        if len(segments) == 1:  # one command: exactly its value
            return segments[0][1]
        return sum(duration * force for duration, force in segments) / (end - start)


class TrackingController:
    """Reference, state estimation, control law and monitoring for one cylinder.

    Parameters
    ----------
    model : ModelParameters
        The controller's model of the plant.
    law : str
        One of ``LAWS`` (:mod:`hydro_backstepping.core.laws`).
    backstepping_gains : BacksteppingGains
    pid_gains : PidGains
    reference
        Any reference of :mod:`hydro_backstepping.core.reference` (``sample(t)`` -> 6 floats).
    estimator_options : EstimatorOptions
    period : float
        Control period T [s].
    extension_gains : ExtensionGains, optional
        Gains of the extended laws; the defaults if not given.

    Attributes
    ----------
    reference_time : float
        Reference time [s] of the latest step, 0 before the clock starts.
    """

    def __init__(self, model, law, backstepping_gains, pid_gains, reference,
                 estimator_options, period, extension_gains=None):
        self._law = law_named(law)
        self.model = model
        self.period = period
        self._backstepping_gains = backstepping_gains
        self._reference = reference
        self._reseed = False  # the next step seeds the estimator from its measurement
        self._estimator = StateEstimator(
            model, period, estimator_options,
            lambda *arguments: self._compiled_law.predicted_state(*arguments))
        self._pid = PositionPid(model, pid_gains, period)
        self._start_time = None
        self.reference_time = 0.0
        self._commands = CommandHistory()
        self._last_stamp = None  # of the measurement of the latest step [s]
        self._last_state = None
        self._extension_gains = ExtensionGains() if extension_gains is None else extension_gains
        self._estimates = initial_estimates(model)
        self._take_settings()

    def _take_settings(self):
        """Set what the law evaluates with (the paper form drops every weight to one)."""
        self._law_gains = self._law.gains_of(self._backstepping_gains)
        self._compiled_law = CompiledLaw(self.model, self._law_gains)
        build = self._law.compiled_form
        self._inputs = LawInputs(
            self.model, self._law_gains, self._extension_gains, self._compiled_law,
            None if build is None else build(self.model, self._law_gains,
                                             self._extension_gains),
            self._estimator, self._reference, self.period)

    @property
    def law(self):
        """Name of the law in use."""
        return self._law.name

    @property
    def reference(self):
        """The reference x_d(t) in use."""
        return self._reference

    @property
    def estimates(self):
        """Memory of the extended laws (Estimates: integral of e, FL-hat, theta-hat, Fc-hat)."""
        return self._estimates

    def restart(self, clock_step=0.0):
        """Forget the estimator and integrator state; the reference clock runs on.

        The next step seeds the estimator from its measurement and the law takes the running
        reference from there: it never goes back to x_d(0).  The commands sent are kept: they
        are what acted meanwhile (the last one through a coast).  ``clock_step`` [s] is how
        far the clock of the measurements was set forward: the reference clock moves with
        it, so that x_d goes on from where it was instead of jumping ahead, and the commands'
        times, in the old clock, are forgotten.
        """
        if self._start_time is not None:
            self._start_time += clock_step
        self._reseed = True
        if clock_step:
            self._commands.forget()
        self._pid.reset()
        self._estimates = initial_estimates(self.model)

    def hold(self, time):
        """Record that the commands are overridden by 0 N from ``time`` [s] on (stale sensors).

        ``time`` is in the clock of the measurements' stamps.
        """
        self._commands.sent(time, 0.0, self._last_stamp)

    def configure(self, law=None, backstepping_gains=None, pid_gains=None, reference=None,
                  extension_gains=None):
        """Swap the law, gains or reference whole; a running loop never sees half a change."""
        if law is not None:
            record = law_named(law)
            if record is not self._law:
                self._pid.reset()
                self._estimates = initial_estimates(self.model)
            self._law = record
        if extension_gains is not None:
            self._extension_gains = extension_gains
        if backstepping_gains is not None:
            self._backstepping_gains = backstepping_gains
        if pid_gains is not None:
            self._pid.swap_gains(pid_gains)
        if reference is not None:
            self._reference = reference
        self._take_settings()

    def _refuse(self, now, fault, lead):
        """Command 0 N without touching the estimator; report the last good estimate."""
        self._commands.sent(now + lead, 0.0, self._last_stamp)
        elapsed = 0.0 if self._start_time is None else now - self._start_time
        self.reference_time = elapsed
        reference = self._reference.sample(elapsed)
        x, v, w = (0.0, 0.0, 0.0) if self._last_state is None else (
            self._last_state[0], self._last_state[1], self._last_state[5])
        return ControllerStatus(elapsed, reference[0], reference[1], reference[2], x, v, w,
                                reference[0] - x, *(0.0,) * 8, 0.0, 0.0, float(fault))

    def _estimate(self, now, measurement, periods):
        """Update the estimator with ``measurement``; return the state and the reference time.

        The first step, and the first after a restart, seeds the estimator from it.
        """
        if self._start_time is None:
            self._start_time = now
            self._reseed = True
        interval_start = self._last_stamp
        if self._reseed:
            self._reseed = False
            self._last_state = self._estimator.reset(measurement)
            self._pid.reset()
            periods = 1  # from the seed, which is this measurement
            interval_start = now - self.period
        elapsed = self.reference_time = now - self._start_time
        held = self._commands.mean(interval_start, now)
        self._last_stamp = now
        state = self._last_state = self._estimator.update(measurement, held, periods)
        return state, elapsed

    def _law_estimates(self):
        """Return the estimates the law runs on: FL-hat from the observer where it says so."""
        estimates, model = self._estimates, self.model
        if self._law.observed:  # FL-hat = FL - mL d-hat from the piston observer
            return Estimates(estimates.error_integral,
                             model.load_force - model.load_mass * self._estimator.disturbances[0],
                             estimates.flow_ratio, estimates.friction)
        return estimates

    def step(self, now, measurement, periods=1, lead=0.0):
        """Compute the force command for a measurement taken at time ``now`` [s] (its stamp).

        ``periods`` is how many control periods the measurement is past the previous one (1
        on time; more after a late period, 0 for the same one again), for the estimator.
        ``lead`` [s] is how long after ``now`` the command starts to act (the measurement's
        age at the step on the wall clock, 0 in lockstep): the law then runs at the state the
        model predicts for ``now + lead`` under the commands sent since ``now``, on the
        reference at that time, and the estimator takes the commands that acted over the
        measurement's interval, each for as long as it did.

        Returns
        -------
        ControllerStatus
            ``force`` is the command to send [N], within +-F_max and always finite.
        """
        for value in measurement:
            if value is not None and not math.isfinite(value):
                return self._refuse(now, FAULT_BAD_MEASUREMENT, lead)
        state, elapsed = self._estimate(now, measurement, periods)
        reference = self._reference.sample(elapsed)
        model, law = self.model, self._law
        law_state = inside_condition_27(model, state)
        fault = FAULT_NONE if law_state is state else FAULT_CONDITION_27
        acting_state, law_time, law_reference = state, elapsed, reference
        if lead > 0.0:
            ahead = carried(self._compiled_law, self._commands, law_state, now, lead)
            if ahead is not None:
                acting_state = law_state = ahead
                law_time = elapsed + lead
                law_reference = self._reference.sample(law_time)
        try:
            check_domain(model, law_state)
            errors, rates = law.evaluate(self._inputs, self._law_estimates(), law_state,
                                         law_reference, law_time)
            if not errors.zeta > 0.0:
                fault = FAULT_ZETA
        except ModelDomainError:
            fault, errors = FAULT_DOMAIN, None
        if law.positions_only:
            # The baseline needs positions only; the model's domain matters to monitoring.
            fault = FAULT_NONE
            law_force = self._pid.update(acting_state, law_reference)
        elif fault in REFUSING_FAULTS:
            law_force = 0.0
        else:
            law_force = errors.force
        if not math.isfinite(law_force):
            fault, law_force = FAULT_NON_FINITE, 0.0
        limit = model.solenoid_force_limit
        force = min(max(law_force, -limit), limit)
        self._commands.sent(now + lead, force, self._last_stamp)
        if law.extended and fault not in REFUSING_FAULTS:
            self._estimates = advanced_estimates(
                model, self._extension_gains, self._estimates, rates, law_force,
                self._last_state[4], self.period)
        return _status(model, elapsed, reference, state, errors, law_force, force, fault)

def carried(compiled, commands, state, start, lead):
    """``state`` at ``start`` [s] carried over ``lead`` [s] under the ``commands`` sent.

    Along the model's vector field (``compiled``'s prediction), each command held while it
    acted; None where the state leaves the model's domain or the span of (27) on the way.
    """
    def carry(state):
        for duration, force in commands.segments(start, start + lead):
            state = compiled.predicted_state(state, force, duration)
        return state

    return predicted_within(compiled, carry, state)


def _status(model, elapsed, reference, state, errors, law_force, force, fault):
    """Return the ControllerStatus of a step (``errors`` None: outside the law's domain)."""
    if errors is None:
        r = eta_f = eta_z = eta_1 = zeta = lyapunov = 0.0
    else:
        r, eta_f, eta_z, eta_1, zeta, lyapunov = errors[2:]
    x, v, piston_pressure, rod_pressure, z, w = state
    return ControllerStatus(
        elapsed, reference[0], reference[1], reference[2], x, v, w, reference[0] - x,
        r, eta_f, eta_z, eta_1, lyapunov, zeta,
        pressure_margin(model, piston_pressure, rod_pressure), spool_margin(model, z),
        law_force, force, float(fault))


def advanced_estimates(model, extension, estimates, rates, law_force, spool_position, period):
    """One forward-Euler period of the extended laws' memory, with clamping anti-windup."""
    limit = model.solenoid_force_limit
    deepens = ((law_force > limit and rates.error_integral > 0.0)
               or (law_force < -limit and rates.error_integral < 0.0))
    integral = estimates.error_integral + (0.0 if deepens else period * rates.error_integral)
    bound = extension.load_force_bound
    load_force = min(max(estimates.load_force + period * rates.load_force,
                         model.load_force - bound), model.load_force + bound)
    # theta-hat holds while the command or the spool is at its limit: there the gradient
    # would read the force the stops withhold as a flow gain too small.
    saturated = (abs(law_force) > limit
                 or abs(spool_position) > SPOOL_SATURATION * model.spool_travel_limit)
    flow_ratio = estimates.flow_ratio if saturated else min(max(
        estimates.flow_ratio + period * rates.flow_ratio, extension.flow_ratio_min),
        extension.flow_ratio_max)
    friction = min(max(estimates.friction + period * rates.friction, 0.0),
                   extension.friction_bound)
    return Estimates(integral, load_force, flow_ratio, friction)
