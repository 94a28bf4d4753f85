"""Piston and spool velocity estimation from sampled positions, pressures and the command.

The paper's law needs the full state; the cylinder encoder and the LVDT give positions only
(the pressures are measured).  Both velocities follow from Newton's law with inputs that are
known at each control step:

    mL x'' = PP AP - PR AR - bL x' - kL x - FL    (8), pressures measured
    ms z'' = F_g - bs z' - ks z                    (5), F_g the solenoid force commanded

so each axis gets a model-based observer of (position q, velocity w, disturbance d),

    q' = w,  w' = (f - b w - k q) / m + d,  d' = 0,

where the disturbance d [m/s^2] absorbs what the model leaves out (friction, a load force
that differs from FL, pressure sensor bias, flow forces).  The input f is held over each
control period T: for the piston the mean of the hydraulic force PP AP - PR AR - FL at the
start and the end of the period (the trapezoid: the velocity increment is then exact for a
force linear in time), for the spool the command, limited to +-F_max, after the solenoid's
current loop: F_g' = (u - F_g) / tau with the nominal time constant tau of the driver (an
option; 0 applies u directly).  The lag is a known state, propagated but never corrected.

Discretisation is exact for the period (matrix exponential of the augmented system, Van Loan),
and the observer is the current (filter) form: predict, then correct with the new position,

    predicted = Phi x + Gamma_F F_g + Gamma_u u,   x = predicted + L (q_meas - predicted_q),

so the error obeys e+ = (I - L C) Phi e.  L places the three eigenvalues at exp(-omega T),
the image of a triple real pole at -omega [rad/s]: critically damped, no overshoot, and the
estimate reaches the true state within about 7 / omega (the error envelope
(1 + omega t + (omega t)^2 / 2) exp(-omega t) is 3 % there).

Bandwidths.  They must be fast enough not to limit a loop whose gains are about 200 1/s, and
slow enough that sensor noise does not become velocity noise.  Because the acceleration is
known, the velocity estimate is mostly an integration of the model and the correction only
removes drift: the bandwidth sets how fast model error is forgotten.  The sensors' noise
decides the choice.  On the piston the pressure transducers dominate: 10 kPa on each is
14.8 N of force noise per sample, which the model integrates into the velocity, and a faster
correction forgets it sooner, while the 1 um encoder steps favour a slower one.  On the
synthetic trajectory of ``test/test_estimation.py`` (0.05 m / 0.5 Hz sine, 1 ms period,
1 um encoder, 10 kPa pressure noise) the piston velocity error has a standard deviation of
0.81 / 0.52 / 0.48 mm/s at 400 / 800 / 1200 rad/s (0.09 / 0.23 mm/s at 400 / 800 rad/s
without pressure noise).  The spool model is exact up to the current lag, and with the
1 um LVDT the noise is least with the poles near the spool's own 630 rad/s mode: 0.30 / 0.21
/ 0.38 mm/s at 400 / 600 / 800 rad/s.  Defaults: 800 rad/s (piston) and 600 rad/s (spool).
Started at rest while the piston moves at 0.157 m/s, the piston velocity error is inside
2.5 mm/s (5 standard deviations) after 10 ms.  In closed loop (backstepping law or PID,
default true plant and sensors, 1 kHz) the errors have standard deviations of 0.49-0.50 mm/s
(piston velocity), 0.21 mm/s (spool velocity) and 0.28 um (piston position, against the
0.29 um of the encoder's rounding).

Trusting the models more (both off by default, the observers above unchanged).  The spool
model is exact but for what the disturbance d takes up, so a spool observer may trust it far
more than placing its poles allows: with ``spool_drift_density`` q > 0 its gain is instead the
steady-state Kalman gain for d a random walk of intensity q^2 [m^2/s^5] (variance q^2 T per
period, none on q and w) against LVDT noise of ``spool_position_noise``, from the discrete
Riccati equation.  The error then keeps the spool's own stable modes, and the correction only
takes up d.  With q = 0.03 m/s^2.5 and 1 um the eigenvalues of (I - L C) Phi at 1 kHz have
moduli 0.82, 0.82 (the spool's own mode) and 0.998 (d taken up at about 2.4 rad/s), and the
spool velocity error of a closed-loop run falls from 1.7 mm/s (the pole placement at 2400
rad/s) to 0.04 mm/s.  With ``pressure_correction`` l < 1 the
pressures the law sees are filtered through the model: each period the previous estimate (the
observers' positions and velocities, the filtered pressures) is carried over the period along
the model's vector field under the applied force the spool observer estimates
(:func:`~hydro_backstepping.core.model.predicted_state`), and its pressures are corrected by
l times the innovation, so an error of the model's prediction decays by 1 - l per period and white
transducer noise is divided by sqrt((2 - l) / l) (2.5 at l = 0.15).  l is per period, not a
bandwidth: the noise is per sample, and at 250 Hz l = 0.15 tracks better than the same
bandwidth as at 1 kHz (l = 0.48).  The piston observer takes its
hydraulic force from the filtered pressures.  Where the prediction leaves the span of (27) or
is not finite, the measurement is taken as it is.

When the measurement carries velocities (ideal sensors of a matched plant) they are used as
they are, and the observer is re-seeded from them, so it is ready if they disappear.

A late measurement.  On the wall clock the loop can run late, or take a sample it has used
before: ``update`` is told how many periods the measurement is past the previous one (from the
sensors' stamps).  The observers then use their design for that interval (discretised over
it, the poles placed at exp(-omega n T)), made when first needed; over none they keep the
estimate.  Predicting one period where four passed takes four periods of motion for one: a
velocity four times too fast, which the law's gains turn into a runaway.
"""

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm, solve_discrete_are

from hydro_backstepping.core.model import (
    ModelState,
    guarded_pressure_span,
    predicted_state,
    valve_force,
)
from hydro_backstepping.core.specs import check_ranges, spec


@dataclass(frozen=True)
class EstimatorOptions:
    """Bandwidths of the two axis observers and the solenoid lag they assume.

    The defaults and the noise they leave are discussed in the module docstring.
    """

    piston_bandwidth: float = spec(
        800.0, 'rad/s', 1.0, 1.0e5,
        'omega of the piston observer (triple pole at -omega): 4x the loop rates of ~200/s.')
    spool_bandwidth: float = spec(
        600.0, 'rad/s', 1.0, 1.0e5,
        "omega of the spool observer (triple pole at -omega), near the spool's 630 rad/s.")
    current_time_constant: float = spec(
        2.0e-4, 's', 0.0, 0.1,
        'tau of the solenoid current loop the spool observer assumes (driver datasheet); '
        '0 applies the command directly.')
    spool_drift_density: float = spec(
        0.0, 'm/s^2.5', 0.0, 1.0e6,
        'q: > 0 gives the spool observer the Kalman gain for a spool disturbance drifting as '
        'a random walk of intensity q^2 (spool_bandwidth then unused); 0: pole placement.')
    spool_position_noise: float = spec(
        1.0e-6, 'm', 1.0e-9, 1.0e-3,
        'LVDT noise standard deviation the Kalman gain assumes (only with q > 0).')
    pressure_correction: float = spec(
        1.0, '', 1.0e-3, 1.0,
        'l: < 1 filters the pressures through the model, taking this fraction of the '
        'innovation each period; 1: the pressures as measured.')

    def __post_init__(self):
        """Reject values outside their ranges."""
        check_ranges(self)


def _discretise(mass, stiffness, damping, period, lag_time_constant):
    """Exact discretisation of one axis over ``period`` with the input held.

    Returns (Phi 3x3, Gamma_F 3, Gamma_u 3, lag_decay): the state (q, w, d) moves by
    Phi x + Gamma_F F + Gamma_u u, the applied force F by lag_decay F + (1 - lag_decay) u.
    Without lag (time constant 0) the input u acts directly and Gamma_F = 0.
    """
    lag = lag_time_constant > 0.0
    size = 5 if lag else 4  # (q, w, d[, F], u), u held: u' = 0
    generator = np.zeros((size, size))
    generator[0, 1] = 1.0
    generator[1, 0] = -stiffness / mass
    generator[1, 1] = -damping / mass
    generator[1, 2] = 1.0
    generator[1, 3] = 1.0 / mass  # the force on the axis: F with the lag, else u
    if lag:
        generator[3, 3] = -1.0 / lag_time_constant  # F' = (u - F) / tau
        generator[3, 4] = 1.0 / lag_time_constant
    transition = expm(generator * period)
    phi = transition[:3, :3]
    if lag:
        return phi, transition[:3, 3], transition[:3, 4], float(transition[3, 3])
    return phi, np.zeros(3), transition[:3, 3], 0.0


def _current_observer_gain(phi, pole):
    """Gain L giving (I - L C) Phi the characteristic polynomial (z - pole)^3, C = (1, 0, 0).

    Ackermann's formula for the pair (Phi, C Phi): L = alpha(Phi) O^-1 e3 with
    O = [C Phi; C Phi^2; C Phi^3].
    """
    output = np.array([1.0, 0.0, 0.0])
    rows = [output @ np.linalg.matrix_power(phi, power) for power in (1, 2, 3)]
    observability = np.array(rows)
    coefficients = np.poly([pole, pole, pole])  # z^3 + a1 z^2 + a2 z + a3
    desired = sum(c * np.linalg.matrix_power(phi, 3 - power)
                  for power, c in enumerate(coefficients))
    return desired @ np.linalg.solve(observability, np.array([0.0, 0.0, 1.0]))


def kalman_gain(phi, drift_variance, noise_variance):
    """Steady-state Kalman gain (current form) of an axis with a random-walk disturbance.

    Parameters
    ----------
    phi : ndarray (3, 3)
        Transition of (q, w, d) over one period.
    drift_variance : float
        Variance of the disturbance's increment per period [(m/s^2)^2].
    noise_variance : float
        Variance of the position measurement [m^2].

    Returns
    -------
    ndarray (3,)
        L such that the update is x = predicted + L (q_meas - predicted_q).
    """
    output = np.array([[1.0, 0.0, 0.0]])
    process = np.diag([0.0, 0.0, drift_variance])
    prior = solve_discrete_are(phi.T, output.T, process, np.array([[noise_variance]]))
    return (prior @ output.T / (output @ prior @ output.T + noise_variance)).ravel()


class AxisObserver:
    """Observer of (position, velocity, disturbance) of one mass-spring-damper axis.

    ``transition`` (Phi) and ``gain`` (L) are the numpy arrays of the design for one period;
    ``update`` runs on plain floats.  An update ``periods`` periods after the last one uses the
    design for that interval (exact over it, poles and noise per interval as for one period),
    made the first time it is needed.
    """

    def __init__(self, mass, stiffness, damping, period, bandwidth, lag_time_constant=0.0,
                 kalman=None):
        self._axis = (mass, stiffness, damping)
        self._period, self._bandwidth = period, bandwidth
        self._lag_time_constant, self._kalman = lag_time_constant, kalman
        self._designs = {}
        phi, _, _, _, gain = self._design(1)
        self.transition = np.array(phi)
        self.gain = np.array(gain)
        self.reset(0.0, 0.0, 0.0)

    def _design(self, periods):
        """Return (Phi, Gamma_F, Gamma_u, lag decay, L) over ``periods`` periods, as floats."""
        design = self._designs.get(periods)
        if design is not None:
            return design
        interval = periods * self._period
        phi, gamma_force, gamma_input, lag_decay = _discretise(
            *self._axis, interval, self._lag_time_constant)
        if self._kalman is None:
            gain = _current_observer_gain(phi, np.exp(-self._bandwidth * interval))
        else:  # (drift density [m/s^2.5], position noise [m]): the Kalman gain instead
            density, noise = self._kalman
            gain = kalman_gain(phi, density ** 2 * interval, noise ** 2)
        design = self._designs[periods] = (
            tuple(tuple(float(v) for v in row) for row in phi),
            tuple(float(v) for v in gamma_force), tuple(float(v) for v in gamma_input),
            lag_decay, tuple(float(v) for v in gain))
        return design

    def reset(self, position, velocity, applied_force):
        """Start from a known position and velocity, no disturbance, a known applied force."""
        self.position, self.velocity, self.disturbance = position, velocity, 0.0
        self.applied_force = applied_force

    def update(self, measured_position, force, periods=1):
        """Predict over ``periods`` periods with ``force`` held, correct with the new position."""
        ((p00, p01, p02), (p10, p11, p12), (p20, p21, p22)), (f0, f1, f2), (u0, u1, u2), \
            decay, (l0, l1, l2) = self._design(periods)
        q, w, d, applied = self.position, self.velocity, self.disturbance, self.applied_force
        predicted_q = p00 * q + p01 * w + p02 * d + f0 * applied + u0 * force
        predicted_w = p10 * q + p11 * w + p12 * d + f1 * applied + u1 * force
        predicted_d = p20 * q + p21 * w + p22 * d + f2 * applied + u2 * force
        self.applied_force = decay * applied + (1.0 - decay) * force
        innovation = measured_position - predicted_q
        self.position = predicted_q + l0 * innovation
        self.velocity = predicted_w + l1 * innovation
        self.disturbance = predicted_d + l2 * innovation


class StateEstimator:
    """Full model state from one measurement per control period.

    Parameters
    ----------
    model : ModelParameters
        Masses, springs, dampers, areas, load force and force limit of the axes.
    period : float
        Control period T [s] between updates, > 0.
    options : EstimatorOptions, optional
    predict : callable, optional
        ``predict(state, force, horizon)``: the model's
        :func:`~hydro_backstepping.core.model.predicted_state` (default), or its compiled form.

    Notes
    -----
    ``update(measurement, applied_force)`` returns a ``ModelState``: positions and velocities
    from the observers (or the measured velocities when present), pressures as measured.
    ``applied_force`` is the command [N] that was held over the period ending with this
    measurement.  The first update after construction seeds the observers from the
    measurement (velocities zero unless measured), as ``reset`` does.
    """

    def __init__(self, model, period=1.0e-3, options=None, predict=None):
        if not (isinstance(period, (int, float)) and 0.0 < period <= 0.1):
            raise ValueError(f'period = {period!r} s must be in (0, 0.1] s')
        self.model = model
        self._predict = predict or (lambda *arguments: predicted_state(model, *arguments))
        self.period = float(period)
        self.options = EstimatorOptions() if options is None else options
        self.piston = AxisObserver(
            model.load_mass, model.load_stiffness, model.load_damping, self.period,
            self.options.piston_bandwidth)
        options = self.options
        self.spool = AxisObserver(
            model.spool_mass, model.spool_stiffness, model.spool_damping, self.period,
            options.spool_bandwidth, options.current_time_constant,
            (options.spool_drift_density, options.spool_position_noise)
            if options.spool_drift_density > 0.0 else None)
        self._force_limit = model.solenoid_force_limit
        self._previous_hydraulic_force = None
        self._pressure_correction = options.pressure_correction  # 1: off
        self._pressure_span = guarded_pressure_span(model)
        self._previous_state = None  # what the pressures' prediction starts from
        self._last_state = None  # what the last update returned

    def _hydraulic_force(self, piston_pressure, rod_pressure):
        """Return PP AP - PR AR - FL [N], the known part of the piston force (8)."""
        return valve_force(self.model, piston_pressure, rod_pressure) - self.model.load_force

    def reset(self, measurement):
        """Seed both observers from a measurement, as if the system were at rest there.

        The spool's applied force starts at the spring force ks z that holds it in place.
        """
        model = self.model
        self.piston.reset(measurement.piston_position, measurement.piston_velocity or 0.0,
                           0.0)
        self.spool.reset(measurement.spool_position, measurement.spool_velocity or 0.0,
                          model.spool_stiffness * measurement.spool_position)
        pressures = measurement.piston_pressure, measurement.rod_pressure
        self._previous_hydraulic_force = self._hydraulic_force(*pressures)
        self._previous_state = None
        self._last_state = self._state(*pressures)
        return self._last_state

    def _filtered_pressures(self, measurement, periods):
        """Return the measured (PP, PR) [Pa], filtered through the model if asked."""
        previous = self._previous_state
        measured = measurement.piston_pressure, measurement.rod_pressure
        if self._pressure_correction >= 1.0 or previous is None:
            return measured
        try:  # the whole model, so that the piston answers the pressures it builds
            _, _, piston_pressure, rod_pressure, _, _ = self._predict(
                previous, self.spool.applied_force, periods * self.period)
        except (ValueError, ZeroDivisionError, OverflowError):
            return measured
        low, high = self._pressure_span
        if not (low <= piston_pressure <= high and low <= rod_pressure <= high):
            return measured  # also catches a non-finite prediction
        correction = self._pressure_correction
        return (piston_pressure + correction * (measured[0] - piston_pressure),
                rod_pressure + correction * (measured[1] - rod_pressure))

    def update(self, measurement, applied_force, periods=1):
        """Advance the estimate to a new measurement, ``periods`` periods after the last one.

        Parameters
        ----------
        measurement : Measurement
            Positions [m], pressures [Pa] (velocities [m/s] or None) sampled now.
        applied_force : float
            Solenoid force command [N] held since the previous measurement.
        periods : int
            Control periods from the previous measurement to this one: 1 on time, more when
            the loop ran late, 0 for the same measurement again (the estimate stays).

        Returns
        -------
        ModelState

        """
        if self._previous_hydraulic_force is None:
            return self.reset(measurement)
        if periods == 0:
            return self._last_state
        pressures = self._filtered_pressures(measurement, periods)
        hydraulic_force = self._hydraulic_force(*pressures)
        mean_force = 0.5 * (self._previous_hydraulic_force + hydraulic_force)
        self._previous_hydraulic_force = hydraulic_force
        command = min(max(applied_force, -self._force_limit), self._force_limit)
        self.piston.update(measurement.piston_position, mean_force, periods)
        self.spool.update(measurement.spool_position, command, periods)
        if measurement.piston_velocity is not None:
            self.piston.reset(measurement.piston_position, measurement.piston_velocity, 0.0)
        if measurement.spool_velocity is not None:
            self.spool.reset(measurement.spool_position, measurement.spool_velocity,
                              self.spool.applied_force)
        state = self._last_state = self._state(*pressures)
        if self._pressure_correction < 1.0:
            self._previous_state = state
        return state

    def _state(self, piston_pressure, rod_pressure):
        return ModelState(self.piston.position, self.piston.velocity, piston_pressure,
                          rod_pressure, self.spool.position, self.spool.velocity)

    @property
    def disturbances(self):
        """Estimated unmodelled accelerations (piston, spool) [m/s^2]."""
        return self.piston.disturbance, self.spool.disturbance
