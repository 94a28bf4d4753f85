"""PID position loop: the baseline the backstepping law is compared against.

The loop closes on the piston position x and commands the solenoid force u [N].  With
e = x_d - x, sampled at period T,

    u = Kp e + I + Kd D + Kv (1 -+ a) x_d' + Ka x_d'',   limited to +-u_max,
    I_k = I_(k-1) + Ki T e_k                    (held while it would deepen a saturation),
    D_k = a D_(k-1) + (1 - a) (e_k - e_(k-1)) / T,   a = exp(-T / Tf).

D is the output of the derivative filter Tf D' + D = e' when e is linear between samples, so
at the samples it equals the continuous filter's response exactly (a ramp e = c t gives
D = c (1 - exp(-t / Tf))); Tf = 0 is the plain backward difference.  The integrator is kept
as a force [N] (Ki already applied), so a retune of Ki does not make the output jump.
Anti-windup is clamping (conditional integration): while the unlimited output is beyond the
limit and the error would push it further, the integrator holds, and it is itself limited to
+-u_max.  u_max = min(output_limit, solenoid_force_limit).

Feedforward.  At steady velocity the spool spring balances the solenoid, z = u / ks, and the
metering edge passes Q = kP z sqrt(dp) = AP x', so u = ks AP x' / (kP sqrt(dp)).  The drop
dp across the piston-side edge follows from the pressures the chambers settle to in steady
motion: Q_P / Q_R = AP / AR with both edges open by z gives (PS - PP) / (PR - PT) =
(kR AP / (kP AR))^2 when extending and (PP - PT) / (PS - PR) = the same when retracting,
and the force balance PP AP - PR AR = FL closes each pair (:func:`nominal_velocity_gains`).
The two differ on a single-rod cylinder, so the velocity feedforward has a mean gain Kv and an
asymmetry a: Kv (1 - a) x_d' when x_d' > 0, Kv (1 + a) x_d' otherwise (continuous through
x_d' = 0).  Ka x_d'' makes up for the lag of the spool (bs / ks), the current loop and the
hold.  :func:`feedforward_gains` derives all three from a model.

The feedback gains are :meth:`PidGains.for_model`'s, which takes the feedforward from the
model too; how the default rig's were tuned, and
what the tuning found, is in docs/design-notes.md.  ``PidGains()`` is the PID without
feedforward; ``PidGains(model_feedforward=True)`` the PID with it, derived from the model it
runs with (any cylinder: Kv, a and Ka then follow from :func:`feedforward_gains`, and the three
typed fields are ignored); ``replace(PidGains(), **feedforward_gains(model))`` is the same, typed.
"""

from dataclasses import astuple, dataclass, fields, replace
import math

from hydro_backstepping.core.capability import (
    RigFrequencies,
    extending_speed,
    retracting_speed,
    widest_opening,
)
from hydro_backstepping.core.specs import check_ranges, spec

# PidGains.for_model: the crossover as fractions of (omega_h, omega_s, 1 / T), the smallest
# deciding (150 1/s on the default rig, its tuned crossover); Kp Kq / omega, which keeps the
# tuned default's phase at any scale; Kd Kq, the derivative's loop gain, and the corner of its
# filter below the hydraulic mode, omega_h / DERIVATIVE_CORNER (docs/laws.md).
BANDWIDTH_FRACTIONS = (0.18, 0.2372, 0.15)
PROPORTIONAL_PHASE = 0.38
DERIVATIVE_LOOP_GAIN = 0.0345
DERIVATIVE_CORNER = 10.0
ASYMMETRY_LIMIT = 0.5  # |a| of the velocity feedforward


@dataclass(frozen=True)
class PidGains:
    """Gains of :class:`PositionPid`; swapped whole, so a running loop never sees half a retune.

    Defaults: the feedback tuned on the offline simulator, no feedforward (module docstring).
    """

    proportional: float = spec(
        3.0e3, 'N/m', 0.0, 1.0e8, 'Kp: force per metre of tracking error.')
    integral: float = spec(
        1.25e6, 'N/(m*s)', 0.0, 1.0e10, 'Ki: force per metre-second of integrated error.')
    derivative: float = spec(
        6.0, 'N*s/m', 0.0, 1.0e6, 'Kd: force per m/s of filtered error rate.')
    derivative_filter_time: float = spec(
        1.0e-3, 's', 0.0, 1.0, 'Tf: time constant of the derivative filter; 0 for none.')
    output_limit: float = spec(
        60.0, 'N', 0.0, 1.0e4,
        'u_max: the command is limited to +-min(u_max, solenoid_force_limit).')
    velocity_feedforward: float = spec(
        0.0, 'N*s/m', 0.0, 1.0e6,
        'Kv: force per m/s of reference velocity x_d-dot (mean of both directions); 0: off.')
    velocity_feedforward_asymmetry: float = spec(
        0.0342, '', -ASYMMETRY_LIMIT, ASYMMETRY_LIMIT,
        'a: Kv (1 - a) when extending, Kv (1 + a) when retracting; 0.0342 for the default '
        'single-rod cylinder.')
    acceleration_feedforward: float = spec(
        0.0, 'N*s^2/m', -1.0e4, 1.0e4, 'Ka: force per m/s^2 of reference acceleration.')
    model_feedforward: bool = spec(
        False, '', None, None,
        'Derive Kv, a and Ka from the model (feedforward_gains) instead of the three fields.')

    def __post_init__(self):
        """Reject values outside their ranges."""
        check_ranges(self)

    @classmethod
    def for_model(cls, model, period, model_feedforward=True):
        """Return the default PID of ``model`` controlled every ``period`` [s].

        The solenoid force u holds the spool at u / ks, which the valve turns into piston
        velocity at Kq [m/(s*N)]: the mean no-load speed of the wide-open valve
        (:mod:`~hydro_backstepping.core.capability`) over ks times that opening.  The loop
        around the integrating plant is Kq (Kp + Ki / s + Kd s) / s: Ki = omega^2 / Kq puts
        its crossover at omega, and Kp = 0.38 omega / Kq gives it the phase of the tuned
        default at any scale.  Unlike the backstepping laws the PID inverts nothing, so every
        mode of the plant bounds its crossover: omega is the smallest of
        ``BANDWIDTH_FRACTIONS`` of the hydraulic mode, the spool mode and the control rate.
        The derivative adds a flat loop gain Kq Kd up to 1 / Tf; passed on through the lightly
        damped hydraulic mode it loses loops, so Kd = 0.0345 / Kq damps the slow motion (the
        stick-slip of friction) and Tf = max(T, 10 / omega_h) rolls it off a decade below that
        mode.  u_max = F_max.  The feedforward is the model's (``model_feedforward``) unless
        told not.
        """
        frequencies = RigFrequencies.of(model, period)
        rate = min(fraction * frequency for fraction, frequency in zip(
            BANDWIDTH_FRACTIONS, astuple(frequencies), strict=True))
        velocity_gain = (0.5 * (extending_speed(model, 0.0) + retracting_speed(model, 0.0))
                         / (model.spool_stiffness * widest_opening(model)))
        return cls(proportional=PROPORTIONAL_PHASE * rate / velocity_gain,
                   integral=rate ** 2 / velocity_gain,
                   derivative=DERIVATIVE_LOOP_GAIN / velocity_gain,
                   derivative_filter_time=max(period, DERIVATIVE_CORNER / frequencies.hydraulic),
                   output_limit=model.solenoid_force_limit,
                   model_feedforward=model_feedforward)


def nominal_velocity_gains(model):
    """Feedforward gains u / x' [N*s/m] of the valve in steady motion (module docstring).

    Parameters
    ----------
    model : ModelParameters

    Returns
    -------
    tuple of 2 float
        (extending, retracting) gains ks AP / (kP sqrt(dp)) [N*s/m]; infinite for a
        direction the load leaves no pressure drop to move in.

    """
    ratio = (model.rod_flow_gain * model.piston_area
             / (model.piston_flow_gain * model.rod_side_area)) ** 2
    supply, tank = model.supply_pressure, model.tank_pressure
    area, annulus, load = model.piston_area, model.rod_side_area, model.load_force
    # Extending: PS - PP = ratio (PR - PT), PP AP - PR AR = FL.
    rod_pressure = (area * (supply + ratio * tank) - load) / (ratio * area + annulus)
    extending_drop = ratio * (rod_pressure - tank)
    # Retracting: PP - PT = ratio (PS - PR), PP AP - PR AR = FL.
    rod_pressure = (area * (tank + ratio * supply) - load) / (ratio * area + annulus)
    retracting_drop = ratio * (supply - rod_pressure)
    scale = model.spool_stiffness * area / model.piston_flow_gain
    return tuple(scale / math.sqrt(drop) if drop > 0.0 else math.inf
                 for drop in (extending_drop, retracting_drop))


def feedforward_gains(model):
    """Return the feedforward fields of ``PidGains`` for a model's valve and spool.

    Kv and a reproduce :func:`nominal_velocity_gains` in both directions; Ka = Kv bs / ks
    makes up for the spool's viscous lag.  Use as ``replace(gains, **feedforward_gains(m))``.
    A load that the cylinder barely moves one way (or not at all) would need |a| beyond
    ``ASYMMETRY_LIMIT``: a is held at the limit and Kv reproduces the other direction.

    Returns
    -------
    dict
        ``velocity_feedforward`` [N*s/m], ``velocity_feedforward_asymmetry`` [-] and
        ``acceleration_feedforward`` [N*s^2/m].

    """
    extending, retracting = nominal_velocity_gains(model)
    low, high = sorted((extending, retracting))
    ratio = low / high
    asymmetry = min((1.0 - ratio) / (1.0 + ratio), ASYMMETRY_LIMIT)  # (high - low) / 2 mean
    mean = low / (1.0 - asymmetry)  # Kv (1 - |a|) = the smaller gain
    return {'velocity_feedforward': mean,
            'velocity_feedforward_asymmetry': math.copysign(asymmetry, retracting - extending),
            'acceleration_feedforward': mean * model.spool_damping / model.spool_stiffness}


class PositionPid:
    """Discrete PID on the piston position with derivative filter, anti-windup and feedforward.

    Parameters
    ----------
    model : ModelParameters
        Supplies the solenoid force limit.
    gains : PidGains
    period : float
        Sampling period T [s], > 0.

    Notes
    -----
    ``update(state, reference)`` takes the estimated ``ModelState`` (only the piston position
    is used) and the reference tuple (x_d, x_d', x_d'', ...) and returns u [N].
    """

    def __init__(self, model, gains, period):
        if not (isinstance(period, (int, float)) and 0.0 < period <= 1.0):
            raise ValueError(f'period = {period!r} s must be in (0, 1] s')
        self.period = float(period)
        self._force_limit = model.solenoid_force_limit
        self._model = model
        self.swap_gains(gains)
        self.reset()

    def reset(self):
        """Forget the integrator, the derivative filter and the previous error."""
        self.integral_term = 0.0  # I [N]
        self.filtered_rate = 0.0  # D [m/s]
        self._previous_error = None

    @property
    def gains(self):
        """The gains in use."""
        return self._tuned[0]

    @property
    def output_limit(self):
        """The limit u_max [N] actually applied: min(output_limit, solenoid_force_limit)."""
        return self._tuned[2]

    def swap_gains(self, gains):
        """Replace every gain at once; the integrator keeps its force, so the output is smooth."""
        if not isinstance(gains, PidGains):
            raise ValueError(f'gains must be a PidGains, got {type(gains).__name__}; fields: '
                             f'{", ".join(f.name for f in fields(PidGains))}')
        tf = gains.derivative_filter_time
        decay = math.exp(-self.period / tf) if tf > 0.0 else 0.0
        applied = (replace(gains, **feedforward_gains(self._model)) if gains.model_feedforward
                   else gains)
        self._tuned = (gains, decay, min(gains.output_limit, self._force_limit), applied)

    @property
    def applied_gains(self):
        """The gains the loop runs with: the model's feedforward in place if asked for."""
        return self._tuned[3]

    def update(self, state, reference):
        """Return the force command u [N] for the current state and reference sample."""
        _, decay, limit, gains = self._tuned
        error = reference[0] - state.piston_position
        previous = error if self._previous_error is None else self._previous_error
        self._previous_error = error
        self.filtered_rate = (decay * self.filtered_rate
                              + (1.0 - decay) * (error - previous) / self.period)
        asymmetry = gains.velocity_feedforward_asymmetry
        velocity_gain = gains.velocity_feedforward * (
            1.0 - asymmetry if reference[1] > 0.0 else 1.0 + asymmetry)
        without_integral = (gains.proportional * error + gains.derivative * self.filtered_rate
                            + velocity_gain * reference[1]
                            + gains.acceleration_feedforward * reference[2])
        candidate = self.integral_term + gains.integral * self.period * error
        candidate = min(max(candidate, -limit), limit)
        unlimited = without_integral + candidate
        deepens = (unlimited > limit and error > 0.0) or (unlimited < -limit and error < 0.0)
        if not deepens:
            self.integral_term = candidate
        output = without_integral + self.integral_term
        return min(max(output, -limit), limit)
