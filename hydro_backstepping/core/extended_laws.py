"""Extensions of the paper's law for a plant that departs from the model.

Integral, adaptive and disturbance-observer laws.  All keep the four design steps of
:mod:`hydro_backstepping.core.backstepping` and the weighted Lyapunov function
V = 1/2 mL r^2 + 1/2 c_f eta_f^2 + 1/2 c_z eta_z^2 + 1/2 c_1 eta_1^2.

Integral action (``backstepping_integral``).  The first step filters the error through
r = e-dot + alpha e + kappa epsilon with epsilon-dot = e (29 augmented): F_d (35) gains
mL kappa e and its derivatives, and the closed loop (36), (41), (54), (57) and V-dot (63) are
exactly the paper's.  r -> 0 now means e = r s / (s^2 + alpha s + kappa): a load force the
model has wrong, or any error that is slow against sqrt(kappa), no longer leaves an offset in
e, because the integral takes it up (epsilon settles, e goes to zero).  Assumption: s^2 +
alpha s + kappa is Hurwitz, which kappa > 0 and alpha > 0 ensure; the bound (58) then holds
for r, and e follows r through that filter.

Adaptive backstepping (``backstepping_adaptive``), in the manner of Yao, Bu, Reedy and Chiu
(IEEE/ASME TMech 2000): the true plant's flow gains are theta kP, theta kR with an unknown
ratio theta, its load force FL is unknown and the seals add a friction Fc S; the law runs on
the model with the estimates theta-hat, FL-hat (:class:`AdaptedModel`), with Fc-hat S added to
F_d as a known force (S = tanh(x_d-dot / v_c) of the reference, so its derivatives are exact:
desired compensation) and with the integral action above.  Then

    mL r-dot   = eta_f - k1 r - FL-tilde - Fc-tilde S                   (36)
    eta_f-dot  = eta_z - k2 eta_f - r / c_f + theta-tilde beta_e g0 z   (41)

with FL-tilde = FL-hat - FL (and so on) and g0 the spool gain (32) of the model's own flow
gains (F-dot = H + theta beta_e g0 z, (38)); (41) holds as written while FL-hat and Fc-hat are
right (otherwise their errors enter it through F_d-dot too).  With V_a = V + FL-tilde^2 /
(2 Gamma_L) + Fc-tilde^2 / (2 Gamma_c) + theta-tilde^2 / (2 Gamma_q) the updates

    FL-hat-dot    = Proj(Gamma_L r)
    Fc-hat-dot    = Proj(Gamma_c r S)
    theta-hat-dot = Proj(-Gamma_q c_f eta_f beta_e g0 z)

cancel those terms in V_a-dot; the projection keeps each estimate inside its known bounds
(``flow_ratio_min..max``, FL +- ``load_force_bound``, [0, ``friction_bound``]) and only adds
terms that are never positive.  What the design leaves out: the upper steps differentiate F_d
and f_d along the model with the estimates held constant (certainty equivalence, as Yao's
adaptive robust control does for the terms it cannot compute); a tuning-function design would
add the rates of the estimates and the regressors of the parameter errors to (41), (54), (57).
There V_a-dot picks up terms proportional to the parameter errors and the estimates' rates,
which the projection bounds and the feedback dominates: the errors are then uniformly
ultimately bounded, and obey (63) again once the estimates stop at the truth.  With every rate
zero it is the integral law.

Disturbance observer (``backstepping_observer``): the integral law with the theta-hat update,
and FL-hat = FL - mL d-hat from the piston observer's disturbance estimate d-hat
(:mod:`hydro_backstepping.core.estimation`), which takes up a wrong load force and friction at the
observer's bandwidth rather than at an adaptation rate.  The proof is the adaptive law's with
FL-tilde the observer's error, bounded by the observer's own convergence.

Prediction over the hold (``backstepping_predictive``): the observer law, evaluated at the
state the model predicts for the middle of the hold.  The command computed from the sample at
t_k acts over [t_k, t_k + T] through the solenoid's current lag tau, so on average it acts
about T/2 + tau late, and the continuous-time proof says nothing about that delay; at 1 kHz it
is most of the error the observer law leaves on a noiseless plant.  Here the law is evaluated
at t_k + Delta, Delta = T/2 + ``prediction_lead``: the state is carried over Delta along the
adapted model's vector field (:func:`~hydro_backstepping.core.model.predicted_state`, midpoint
steps of at most 0.25 ms, the spool under the applied force the spool observer estimates),
epsilon by Delta e, and the reference is sampled at t_k + Delta.  The command that will act
over the hold is what the law is computing, so the first pass predicts under the applied force
and each further pass (``prediction_passes``, 2) predicts again under the mean over Delta of
the force the last pass's command gives through the current lag, u + (F_g - u) tau / Delta (1 -
exp(-Delta / tau)): a fixed-point step of that algebraic loop.  Where the prediction leaves the
model's domain the law runs on the last state it could predict, or as estimated.  The theta-hat
update and epsilon-dot = e use the errors at t_k, as estimated: a gradient evaluated at a
predicted state is biased by the very flow-gain error it should measure (evaluated there,
theta-hat runs to its bound on a 1.2x flow gain).  What changes in the proof: nothing in V, V_a
and V_a-dot of the continuous design; the held command is u of the continuous law at t_k +
Delta on the model's prediction, so the sampled loop differs from the continuous one by the
prediction error over Delta (O(Delta) times the model's error in the vector field, Lipschitz in
the errors on a matched plant, plus O(Delta^2) terms of the discretisation) instead of by a
delay of T/2 + tau.  V_a-dot gains that perturbation, which the damping terms -k1 r^2 ... -k4
c_1 eta_1^2 dominate when Delta times the Lipschitz constants is small against the rates k_i:
the errors are then uniformly ultimately bounded, as for the sampled observer law.  The bound
is not smaller on every plant (docs/paper.md).  :func:`predictive_law` at a zero horizon is the
observer law; the controller always predicts at least T/2 ahead, and falls back to the observer
law only where the prediction leaves the model's domain.

Compiled.  One step of the predictive law, every pass, the fallback and the rates of its
memory, is :func:`predictive_step`, plain Python and ``register_jitable`` as the functions of
the law it calls: :func:`predictive_evaluation` runs it as Python (for the tests),
:class:`CompiledPredictiveLaw` compiled by numba in one call, which the controller runs.
"""

from dataclasses import dataclass
import math
from typing import NamedTuple

import numba
from numba.extending import register_jitable

from hydro_backstepping.core import model as model_functions
from hydro_backstepping.core.backstepping import (
    GAINS_RECORD,
    MODEL_RECORD,
    BacksteppingOutput,
    BacksteppingTuning,
    adapted_record,
    check_compiled,
    coupling_weights,
    law_with_signals,
    operating_point,
    operating_point_zeta,
    record_type,
    record_values,
)
from hydro_backstepping.core.capability import (
    RigFrequencies,
    extending_speed,
    retracting_speed,
    widest_opening,
)
from hydro_backstepping.core.model import (
    ModelState,
    load_force,
    predicted_state,
    smooth_flow,
    spool_gain,
    valve_force,
    within_guarded_domain,
)
from hydro_backstepping.core.specs import check_ranges, spec

# ExtensionGains.for_model: adaptation rates as fractions of the law's rate lambda, bounds as
# fractions of the largest force PS AP, v_c as a fraction of the valve's no-load speed.
FLOW_ADAPTATION = 0.4
LOAD_ADAPTATION = 0.047
FRICTION_ADAPTATION = 0.15
LOAD_FORCE_BOUND = 0.25
FRICTION_BOUND = 0.12
FRICTION_VELOCITY = 0.005
PASS_LIMIT = 1.0  # [rad] of the spool's mode over T/2 below which the prediction passes twice

NO_COMPENSATION = (0.0, 0.0, 0.0, 0.0)  # no known force beyond N (10), piston_step



@dataclass(frozen=True)
class ExtensionGains:
    """Gains of the integral, adaptive and observer laws; swapped whole, like the others."""

    integral: float = spec(
        1.0e4, '1/s^2', 0.0, 1.0e8,
        'kappa: r = e-dot + alpha e + kappa integral(e); s^2 + alpha s + kappa sets how fast '
        'the integral takes up an offset.')
    flow_ratio_rate: float = spec(
        0.1, '1/J', 0.0, 1.0e3,
        'Gamma_q: theta-hat-dot = -Gamma_q c_f eta_f beta_e g0 z (adaptive, observer).')
    flow_ratio_min: float = spec(
        0.5, '', 0.05, 1.0, 'Lowest true flow gain over the model flow gain (projection).')
    flow_ratio_max: float = spec(
        2.0, '', 1.0, 20.0, 'Highest true flow gain over the model flow gain (projection).')
    load_force_rate: float = spec(
        1.0e3, 'N/m', 0.0, 1.0e9, 'Gamma_L: FL-hat-dot = Gamma_L r (adaptive).')
    load_force_bound: float = spec(
        2.0e3, 'N', 0.0, 1.0e6, 'FL-hat stays within FL +- this bound (projection).')
    friction_rate: float = spec(
        1.0e4, 'N/m', 0.0, 1.0e9,
        'Gamma_c: Fc-hat-dot = Gamma_c r S(x_d-dot) (adaptive).')
    friction_bound: float = spec(
        1.0e3, 'N', 0.0, 1.0e5, 'Fc-hat stays within [0, this bound] (projection).')
    friction_velocity: float = spec(
        2.0e-3, 'm/s', 1.0e-5, 1.0,
        'v_c of the friction shape S(v) = tanh(v / v_c), evaluated at the reference velocity.')
    prediction_lead: float = spec(
        0.0, 's', 0.0, 0.01,
        'Delta - T/2: the predictive law is evaluated at t_k + T/2 + this (the current lag '
        'tau would make up for the solenoid; noise favours less).')
    prediction_passes: int = spec(
        2, '', 1, 5,
        'Predictions per step: the first carries the spool under the applied force, each '
        'further one under the command the last pass computed (through the current lag).')

    def __post_init__(self):
        """Reject values outside their ranges."""
        check_ranges(self)

    @classmethod
    def for_model(cls, model, period):
        """Return the default extension gains of ``model`` controlled every ``period`` [s].

        From the backstepping law's default rate lambda and coupling w1
        (:meth:`~hydro_backstepping.core.backstepping.BacksteppingTuning.for_model`):

        - kappa = (lambda / 1.5)^2: s^2 + alpha s + kappa with alpha = lambda has its poles at
          lambda / 1.5 and a damping ratio of 0.75;
        - Gamma_q = omega_q^2 / (c_f Y0^2), omega_q = ``FLOW_ADAPTATION`` lambda: theta-tilde
          and eta_f (41) form a loop of natural frequency sqrt(Gamma_q c_f) Y, Y = beta_e g0 z
          the regressor, here at the operating point with the valve wide open (Y0);
        - Gamma_L = mL omega_L^2 and Gamma_c = mL omega_c^2 with omega_L, omega_c fractions of
          lambda: FL-tilde and r (36) form a loop of natural frequency sqrt(Gamma / mL);
        - the bounds of FL-hat and Fc-hat fractions of the largest force PS AP, and v_c a
          fraction of the wide-open valve's no-load speed;
        - a second prediction pass where the spool moves less than ``PASS_LIMIT`` radians of
          its mode over the horizon T/2 (omega_s T/2): the second pass is a fixed-point step
          on the command the spool answers within the hold, which diverges on a slow loop
          (250 Hz against the default spool's 632 rad/s).
        """
        tuning = BacksteppingTuning.for_model(model, period)
        rate = tuning.alpha
        force_weight = coupling_weights(model, (tuning.coupling_force,) * 3)[0]
        regressor = model.bulk_modulus * operating_point_zeta(model) * widest_opening(model)
        largest_force = model.supply_pressure * model.piston_area
        return cls(
            integral=(rate / 1.5) ** 2,
            flow_ratio_rate=(FLOW_ADAPTATION * rate) ** 2 / (force_weight * regressor ** 2),
            load_force_rate=model.load_mass * (LOAD_ADAPTATION * rate) ** 2,
            load_force_bound=LOAD_FORCE_BOUND * largest_force,
            friction_rate=model.load_mass * (FRICTION_ADAPTATION * rate) ** 2,
            friction_bound=FRICTION_BOUND * largest_force,
            friction_velocity=FRICTION_VELOCITY * min(extending_speed(model, 0.0),
                                                      retracting_speed(model, 0.0)),
            prediction_passes=2 if 0.5 * period * RigFrequencies.of(model, period).spool
            <= PASS_LIMIT else 1)


class AdaptedModel:
    """The controller's model with its flow gains times theta-hat and its load force FL-hat.

    A read-only view: every other parameter is the model's (no copy, no validation per step).
    """

    def __init__(self, model, flow_ratio, load_force):
        self._model = model
        self.piston_flow_gain = model.piston_flow_gain * flow_ratio
        self.rod_flow_gain = model.rod_flow_gain * flow_ratio
        self.load_force = load_force

    def __getattr__(self, name):
        return getattr(self._model, name)


class PlainLaw:
    """The law on an adapted model in plain Python, as ``CompiledLaw`` evaluates it compiled.

    :func:`extended_law` evaluates through either; this one takes complex numbers (the
    complex-step checks), the compiled one is what the controller runs.
    """

    def __init__(self, model, gains):
        self._model, self._gains = model, gains

    def adapted(self, state, reference, integral, compensation, flow_ratio, load_force):
        """Return (BacksteppingOutput, g) of the law on the model adapted by theta-hat, FL-hat."""
        output, signals = law_with_signals(AdaptedModel(self._model, flow_ratio, load_force),
                                           self._gains, state, reference, integral,
                                           compensation)
        return output, signals.spool_gain


class Estimates(NamedTuple):
    """The memory of the extended laws."""

    error_integral: float  # epsilon = integral of e [m*s]
    load_force: float  # FL-hat [N]
    flow_ratio: float  # theta-hat [-]
    friction: float  # Fc-hat [N]


def initial_estimates(model):
    """Estimates at the start: no integral, the model's FL and flow gains, no friction."""
    return Estimates(0.0, model.load_force, 1.0, 0.0)


def friction_shape(reference, velocity):
    """S = tanh(x_d-dot / v_c) and its first three time derivatives along the reference.

    Parameters
    ----------
    reference : sequence of 6 floats
        x_d [m] and its first five derivatives.
    velocity : float
        v_c [m/s].

    Returns
    -------
    tuple of 4 float
        S [-], S-dot [1/s], S-ddot [1/s^2], S^(3) [1/s^3].
    """
    y1, y2, y3, y4 = (value / velocity for value in reference[1:5])
    shape, slope = _tanh(y1)  # S and dS/dy
    curvature = -2.0 * shape * slope  # d2S/dy2
    third = -2.0 * slope * (slope - 2.0 * shape * shape)  # d3S/dy3
    return (shape, slope * y2, curvature * y2 * y2 + slope * y3,
            third * y2 ** 3 + 3.0 * curvature * y2 * y3 + slope * y4)


def _tanh(value):
    """Return tanh and 1 - tanh^2 (without cancellation), through the model module's exp.

    Complex steps pass through it, as through the model.
    """
    decay = model_functions.exp(-2.0 * value if value.real >= 0.0 else 2.0 * value)
    magnitude = (1.0 - decay) / (1.0 + decay)
    slope = 4.0 * decay / (1.0 + decay) ** 2
    return (magnitude if value.real >= 0.0 else -magnitude), slope


@register_jitable
def _project(value, rate, low, high):
    """Proj: the rate, or 0 where it would push ``value`` out of [low, high]."""
    if (value >= high and rate > 0.0) or (value <= low and rate < 0.0):
        return 0.0
    return rate


def extended_law(model, gains, extension, state, reference, estimates, law, evaluator=None):
    """Evaluate an extended law and the rates of its memory.

    Parameters
    ----------
    model : ModelParameters
        The controller's model.
    gains : BacksteppingGains
    extension : ExtensionGains
    state : ModelState
    reference : sequence of 6 floats
        x_d [m] and its first five derivatives.
    estimates : Estimates
        For ``backstepping_observer`` the caller puts the observer's load force in.
    law : str
        ``backstepping_integral``, ``backstepping_adaptive`` or ``backstepping_observer``.
    evaluator : CompiledLaw or PlainLaw, optional
        What evaluates the law on the adapted model (default: ``PlainLaw(model, gains)``).

    Returns
    -------
    tuple
        (BacksteppingOutput, Estimates of the time derivatives [m, N/s, 1/s, N/s]); the
        memory a law does not use has rate 0.
    """
    evaluator = evaluator or PlainLaw(model, gains)
    integral = (extension.integral, estimates.error_integral)
    if law == 'backstepping_integral':
        output, _ = evaluator.adapted(state, reference, integral, NO_COMPENSATION, 1.0,
                                      model.load_force)
        return output, Estimates(output.tracking_error, 0.0, 0.0, 0.0)
    adaptive = law == 'backstepping_adaptive'
    shape = friction_shape(reference, extension.friction_velocity) if adaptive else None
    compensation = (tuple(estimates.friction * value for value in shape) if adaptive
                    else NO_COMPENSATION)
    output, gain = evaluator.adapted(state, reference, integral, compensation,
                                     estimates.flow_ratio, estimates.load_force)
    model_gain = gain / estimates.flow_ratio  # g0 of (32): the model's kP, kR
    flow_rate = -(extension.flow_ratio_rate * gains.force_weight * output.force_error
                  * model.bulk_modulus * model_gain * state[4])
    r = output.filtered_error
    load_bound = extension.load_force_bound
    return output, Estimates(
        output.tracking_error,
        _project(estimates.load_force, extension.load_force_rate * r,
                 model.load_force - load_bound, model.load_force + load_bound)
        if adaptive else 0.0,
        _project(estimates.flow_ratio, flow_rate, extension.flow_ratio_min,
                 extension.flow_ratio_max),
        _project(estimates.friction, extension.friction_rate * r * shape[0], 0.0,
                 extension.friction_bound) if adaptive else 0.0)


@register_jitable
def desired_force(model, gains, state, reference, integral=(0.0, 0.0)):
    """F_d of (35) alone (no derivatives), with integral action, for ``model``'s load force."""
    kappa, error_integral = integral
    x, v = state[0], state[1]
    e = reference[0] - x  # (28)
    e_rate = reference[1] - v
    r = e_rate + gains.alpha * e + kappa * error_integral  # (29)
    return (model.load_mass * (reference[2] + gains.alpha * e_rate + kappa * e)
            + load_force(model, x, v) + gains.k1 * r)  # (35)


def predictive_law(model, gains, extension, state, reference, predicted, estimates):
    """Evaluate ``backstepping_predictive``: the observer law at a predicted state.

    Parameters
    ----------
    model, gains, extension, state, reference, estimates
        As for :func:`extended_law` (``state`` and ``reference`` at t_k; FL-hat from the
        observer in ``estimates``).
    predicted : tuple or None
        (state, reference, horizon Delta [s]) at t_k + Delta, or None to evaluate at t_k.

    Returns
    -------
    tuple
        (BacksteppingOutput at t_k + Delta, Estimates of the rates evaluated at t_k).
    """
    if predicted is None:
        return extended_law(model, gains, extension, state, reference, estimates,
                            'backstepping_observer')
    ahead_state, ahead_reference, horizon = predicted
    adapted = AdaptedModel(model, estimates.flow_ratio, estimates.load_force)
    output = _output_ahead(adapted, gains, extension, state, reference, ahead_state,
                           ahead_reference, horizon, estimates.error_integral)
    error_rate, flow_ratio_rate = _memory_rates(model, adapted, gains, extension, state,
                                                reference, estimates.error_integral,
                                                estimates.flow_ratio)
    return output, Estimates(error_rate, 0.0, flow_ratio_rate, 0.0)


@register_jitable
def _output_ahead(adapted, gains, extension, state, reference, ahead_state, ahead_reference,
                  horizon, error_integral):
    """Return the predictive law's BacksteppingOutput: the observer law at t_k + Delta.

    ``adapted`` is the model adapted by theta-hat and FL-hat, ``ahead_state`` and
    ``ahead_reference`` are at t_k + Delta, ``horizon`` is Delta [s]; epsilon is carried over
    Delta by the error at t_k.
    """
    ahead_integral = error_integral + horizon * (reference[0] - state[0])
    return law_with_signals(adapted, gains, ahead_state, ahead_reference,
                            (extension.integral, ahead_integral), NO_COMPENSATION)[0]


@register_jitable
def _memory_rates(model, adapted, gains, extension, state, reference, error_integral,
                  flow_ratio):
    """Return the rates (epsilon-dot [m], theta-hat-dot [1/s]) of the predictive law, at t_k.

    epsilon-dot = e and the theta-hat update from eta_f (30) at t_k, as estimated; a
    prediction pass does not change them.
    """
    eta_f = (desired_force(adapted, gains, state, reference,
                           (extension.integral, error_integral))
             - valve_force(model, state[2], state[3]))  # (30) at t_k
    model_gain = spool_gain(model, state[0], smooth_flow(model, state[4], state[2],
                                                         state[3])).value  # g0 (32)
    flow_rate = -(extension.flow_ratio_rate * gains.force_weight * eta_f
                  * model.bulk_modulus * model_gain * state[4])
    return reference[0] - state[0], _project(flow_ratio, flow_rate, extension.flow_ratio_min,
                                             extension.flow_ratio_max)


@register_jitable
def held_force(model, command, applied_force, horizon, lag):
    """Mean over ``horizon`` [s] of the solenoid force a held ``command`` [N] gives.

    The command limited to +-F_max, reached from ``applied_force`` [N] through the current
    lag ``lag`` [s] (0: at once): u + (F_g - u) tau / Delta (1 - exp(-Delta / tau)).
    """
    limit = model.solenoid_force_limit
    command = min(max(command, -limit), limit)
    if lag > 0.0:
        return command + (applied_force - command) * lag / horizon * -math.expm1(-horizon / lag)
    return command


@register_jitable
def _prediction(adapted, state, force, horizon):
    """Return (whether it stays in the guarded domain, the state ``horizon`` [s] ahead).

    Along ``adapted``'s vector field with ``force`` [N] held
    (:func:`~hydro_backstepping.core.model.predicted_state`); a prediction the arithmetic
    refuses (plain Python raises where the compiled form gives nan or inf) leaves it too.
    """
    try:
        ahead = predicted_state(adapted, state, force, horizon)
    except Exception:  # the one form numba compiles; its arithmetic never raises
        return False, state
    return within_guarded_domain(adapted, ahead), ahead


@register_jitable
def predictive_step(model, adapted, gains, extension, state, reference, reference_ahead,
                    horizon, error_integral, flow_ratio, applied_force, lag):
    """One step of ``backstepping_predictive``, every prediction pass included.

    Parameters
    ----------
    model : ModelParameters
        The controller's model.
    adapted
        The same with the flow gains times theta-hat and the load force FL-hat
        (:class:`AdaptedModel`, or its numba record).
    gains : BacksteppingGains
    extension : ExtensionGains
    state : ModelState
        The estimate at t_k.
    reference, reference_ahead : sequence of 6 floats
        x_d and its first five derivatives at t_k and at t_k + Delta.
    horizon : float
        Delta [s].
    error_integral, flow_ratio : float
        epsilon [m*s] and theta-hat [-].
    applied_force : float
        The solenoid force the spool observer estimates [N].
    lag : float
        The current lag tau the spool observer assumes [s].

    Returns
    -------
    tuple
        (BacksteppingOutput at t_k + Delta, epsilon-dot [m], theta-hat-dot [1/s]).  The
        first pass predicts under ``applied_force``, each further one (``prediction_passes``)
        under :func:`held_force` of the last pass's command; where the first leaves the
        guarded domain the law runs at t_k (the observer law), where a later one does, on the
        last pass's result.
    """
    state = ModelState(state[0], state[1], state[2], state[3], state[4], state[5])
    inside, ahead = _prediction(adapted, state, applied_force, horizon)
    if not inside:
        output = _output_ahead(adapted, gains, extension, state, reference, state, reference,
                               0.0, error_integral)
    else:
        output = _output_ahead(adapted, gains, extension, state, reference, ahead,
                               reference_ahead, horizon, error_integral)
        for _ in range(int(extension.prediction_passes) - 1):
            force = held_force(model, output.force, applied_force, horizon, lag)
            inside, ahead = _prediction(adapted, state, force, horizon)
            if not inside:
                break
            output = _output_ahead(adapted, gains, extension, state, reference, ahead,
                                   reference_ahead, horizon, error_integral)
    error_rate, flow_ratio_rate = _memory_rates(model, adapted, gains, extension, state,
                                                reference, error_integral, flow_ratio)
    return output, error_rate, flow_ratio_rate


def predictive_evaluation(model, gains, extension, state, reference, reference_ahead, horizon,
                          estimates, applied_force, lag):
    """Return (BacksteppingOutput, Estimates of the rates) of :func:`predictive_step`, plain.

    ``estimates`` carry epsilon, FL-hat and theta-hat; the other arguments are those of
    :func:`predictive_step`.  :class:`CompiledPredictiveLaw` is the same, compiled.
    """
    adapted = AdaptedModel(model, estimates.flow_ratio, estimates.load_force)
    output, error_rate, flow_ratio_rate = predictive_step(
        model, adapted, gains, extension, state, reference, reference_ahead, horizon,
        estimates.error_integral, estimates.flow_ratio, applied_force, lag)
    return output, Estimates(error_rate, 0.0, flow_ratio_rate, 0.0)


EXTENSION_RECORD = record_type(ExtensionGains)


@numba.njit(cache=True, nogil=True, error_model='numpy')
def _compiled_predictive_step(model, gains, extension, state, reference, reference_ahead,
                              horizon, error_integral, flow_ratio, load_force, applied_force,
                              lag):
    adapted = adapted_record(model, flow_ratio, load_force)
    output, error_rate, flow_ratio_rate = predictive_step(
        model.view(MODEL_RECORD)[0], adapted[0], gains.view(GAINS_RECORD)[0],
        extension.view(EXTENSION_RECORD)[0], state, reference, reference_ahead, horizon,
        error_integral, flow_ratio, applied_force, lag)
    return output[:], error_rate, flow_ratio_rate  # a plain tuple: numba boxes it faster


class CompiledPredictiveLaw:
    """:func:`predictive_evaluation` of ``model``, ``gains`` and ``extension``, compiled.

    Call it with the arguments of :func:`predictive_evaluation` after ``extension``: one numba
    call a step, predictions, passes and rates included.  Construction compares it with the
    plain function at an operating point and recompiles it once where they differ
    (:func:`~hydro_backstepping.core.backstepping.check_compiled`).
    """

    def __init__(self, model, gains, extension):
        self._values = record_values(model), record_values(gains), record_values(extension)
        state, reference = operating_point(model)
        ahead = tuple(value * 1.001 for value in reference)
        estimates = Estimates(1e-6, model.load_force + 150.0, 1.1, 0.0)
        inputs = (state, reference, ahead, 1e-3, estimates, 1.0, 2e-4)

        def flat(result):
            return (*result[0], *result[1])

        check_compiled((
            ('the predictive law differs from predictive_evaluation', _compiled_predictive_step,
             lambda: flat(self(*inputs)),
             lambda: flat(predictive_evaluation(model, gains, extension, *inputs))),), state)

    def __call__(self, state, reference, reference_ahead, horizon, estimates, applied_force,
                 lag):
        """Return (BacksteppingOutput, Estimates of the rates) of predictive_evaluation."""
        output, error_rate, flow_ratio_rate = _compiled_predictive_step(
            *self._values, tuple(state), reference, reference_ahead, horizon,
            estimates.error_integral, estimates.flow_ratio, estimates.load_force,
            applied_force, float(lag))  # an int would compile another specialisation
        return BacksteppingOutput(*output), Estimates(error_rate, 0.0, flow_ratio_rate, 0.0)
