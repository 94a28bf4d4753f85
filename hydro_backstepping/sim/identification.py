"""Estimate the uncertain parameters of a rig from one recorded trial, with 95 % intervals.

Input: the sampled signals of a trial (:class:`RigRecord`): piston position (encoder), spool
position (LVDT), both chamber pressures, coil current and the force command held over each
period.  Geometry (areas, lengths, spool travel), supply and tank pressure and the force limit
are taken as known (data sheet and drawing); the rest is estimated in three decoupled fits with
``scipy.optimize.least_squares``, each on the equations of one subsystem:

- **Solenoid and spool**, simulation error.  The current loop di/dt = (u / K_i - i) / tau and
  the spool ms z'' + bs z' + ks z = K_i i (4)-(5) are linear: for trial parameters the exact
  zero-order-hold discretisation is simulated from the recorded command and compared with the
  measured current and spool position (LVDT offset estimated too).  Parameters: K_i, tau, the
  spool's natural frequency wn = sqrt(ks / ms), damping ratio bs / (2 sqrt(ks ms)) and force
  gain K_i / ms.
- **Chambers**, equation error of (12)-(13) with the true orifice flows (14)-(15):
  kP q_P(z, PP) - AP x' - Cip (PP - PR) - Cep PP - AP x PP' / beta_e = 0 and its rod-side
  twin, both chambers in one fit: kP, kR, beta_e, Cip, Cep.
- **Piston and load**, equation error of (8) with the seal friction of
  :class:`~hydro_backstepping.sim.plant.PistonFriction`:
  PP AP - PR AR - kL x = mL x'' + bL x' + FL + F_C tanh(x'/v_t) + (F_S - F_C)
  exp(-(x'/v_S)^2) tanh(x'/v_t): mL, bL, FL, F_C, F_S, v_S (v_t, the smoothing of the
  friction model, stays at its default).

The derivatives come from the measured signals: a zero-phase Butterworth low-pass at
``wide_cutoff`` smooths each signal before it is differentiated and enters a nonlinear term,
and every term of an equation is then filtered once more by the same zero-phase low-pass at
``cutoff``, so all terms of an equation carry the same filter (a linear filter commutes with
d/dt).  The load fit weighs each sample 1 or 0 before that last low-pass (0 beside a
velocity reversal or an empty chamber), so its equation holds for the filtered terms next
to a left-out sample too.  The residuals are kept every ``decimation`` samples.

Intervals: the covariance is the sandwich (J^T J)^-1 J^T S J (J^T J)^-1 of the Jacobian J at
the solution, with S the residuals' autocovariance over ``correlation_lags`` lags (Bartlett
weights, Newey-West), since filtered residuals are correlated; the 95 % interval is
+-1.96 standard deviations (each parameter fitted on a log scale where it must be positive,
so its interval is asymmetric), widened by how far variant fits move the estimate and never
narrower than ``resolution`` of the value.  An estimate whose interval reaches beyond
``largest_width`` of its value, or that ends at the bound of its search range, is not
identified: the record does not determine it, and the configured value stays.
docs/identification.md says why equation error and how well it does.
"""

from dataclasses import dataclass, field, replace
import math

import numpy as np
from scipy import linalg, optimize, signal

from hydro_backstepping.sim.plant import PistonFriction

Z_95 = 1.959963984540054  # two-sided 95 % quantile of the normal distribution


@dataclass(frozen=True)
class RigRecord:
    """Signals of one trial on a uniform time grid (SI units), one row per period.

    ``force_command[k]`` is the command u [N] held from ``time[k]`` to ``time[k + 1]``; the
    sensor columns are the readings at ``time[k]``.
    """

    time: np.ndarray
    piston_position: np.ndarray
    spool_position: np.ndarray
    piston_pressure: np.ndarray
    rod_pressure: np.ndarray
    coil_current: np.ndarray
    force_command: np.ndarray

    def __post_init__(self):
        """Reject empty, ragged, non-finite or unevenly sampled signals."""
        length = len(self.time)
        for name in ('piston_position', 'spool_position', 'piston_pressure', 'rod_pressure',
                     'coil_current', 'force_command'):
            values = np.asarray(getattr(self, name), dtype=float)
            if len(values) != length:
                raise ValueError(f'RigRecord {name} has {len(values)} samples, time has '
                                 f'{length}: every signal needs one per period')
            if not np.all(np.isfinite(values)):
                raise ValueError(f'RigRecord {name} has non-finite samples; cut the record to '
                                 f'where every sensor reported')
            object.__setattr__(self, name, values)
        if length < 2000:
            raise ValueError(f'RigRecord has {length} samples; identification needs at least '
                             f'2000 (a few seconds of excitation)')
        steps = np.diff(np.asarray(self.time, dtype=float))
        if not np.allclose(steps, steps[0], rtol=1e-3, atol=0.0):
            raise ValueError(f'RigRecord time is not uniform (steps {steps.min():g} to '
                             f'{steps.max():g} s); resample onto the control period first')

    @property
    def period(self):
        """Sample period [s]."""
        return float(self.time[1] - self.time[0])


@dataclass(frozen=True)
class IdentificationOptions:
    """Filters, decimation and what the fits skip."""

    cutoff: float = 40.0  # [Hz] low-pass applied to every term of an equation
    wide_cutoff: float = 300.0  # [Hz] low-pass before a signal is differentiated
    decimation: int = 4  # keep every n-th residual of the equation-error fits
    settle: float = 1.0  # [s] skipped at the start (ramp-in, initial state of the spool fit)
    correlation_lags: int = 25  # Bartlett lags of the interval's residual autocovariance
    smoothing_velocity: float = PistonFriction().smoothing_velocity  # [m/s] v_t, held fixed
    stop_fraction: float = 0.95  # of z_max and F_max: beyond it the spool fit is not linear
    stop_margin: float = 0.03  # [s] left out of the spool fit around a stop or the force limit
    reversal_speed: float = 3.0e-3  # [m/s] the load fit leaves out where |x'| falls below it
    reversal_margin: float = 0.005  # [s] ... and this long on either side (before its low-pass)
    kept_share: float = 0.05  # the load fit's rows: where its low-passed sample mask exceeds it
    empty_fraction: float = 0.02  # of PS - PT: a chamber below it is left out of the chamber fit
    empty_margin: float = 0.015  # [s] ... and this long on either side
    largest_width: float = 0.1  # of the value: a wider 95 % interval is not identified
    resolution: float = 0.01  # of the value: the narrowest 95 % half-width given


@dataclass(frozen=True)
class Estimate:
    """One parameter: value, 95 % interval, unit, and whether the trial determines it.

    ``identified`` is False where the record does not determine the parameter (``reason``
    says why): the value and interval are the fit's, but the configured value stays in use.
    """

    value: float
    low: float
    high: float
    unit: str
    identified: bool = True
    reason: str = ''

    def width(self, floor=0.0):
        """Return the interval's largest distance from the value over max(|value|, floor)."""
        spread = max(self.high - self.value, self.value - self.low)
        scale = max(abs(self.value), floor)
        return spread / scale if scale else math.inf

    def covers(self, truth):
        """Return whether ``truth`` lies inside the interval."""
        return self.low <= truth <= self.high


@dataclass
class Identification:
    """What :func:`identify` found: estimates by name, fitted signals and fit statistics.

    ``estimates`` maps a name (a ModelParameters field, ``current_time_constant``, or a
    PistonFriction field ``coulomb``, ``breakaway``, ``stribeck_velocity``) to its Estimate;
    ``fits`` maps each subsystem to (time, measured, predicted) arrays per signal.
    """

    estimates: dict
    fits: dict = field(default_factory=dict)
    residual_rms: dict = field(default_factory=dict)

    def model_changes(self):
        """Return the ModelParameters fields identified, as {name: value}.

        The leakages are fitted with either sign; a negative estimate (a leak too small for
        the record to show) becomes 0, the least a ModelParameters leakage can be.  A field
        not identified is left out: the configured value stays.
        """
        return {name: max(0.0, estimate.value) if name in LEAKAGES else estimate.value
                for name, estimate in self.estimates.items()
                if name in MODEL_ESTIMATES and estimate.identified}

    def friction(self, configured=None):
        """Return the PistonFriction: the identified values, ``configured``'s for the rest."""
        configured = configured or PistonFriction()

        def value(name):
            estimate = self.estimates[name]
            return estimate.value if estimate.identified else getattr(configured, name)

        coulomb = max(0.0, value('coulomb'))
        breakaway = value('breakaway')
        return PistonFriction(coulomb=coulomb,
                              breakaway=max(coulomb, breakaway) if breakaway else 0.0,
                              stribeck_velocity=min(1.0, max(1e-5, value('stribeck_velocity'))))


LEAKAGES = ('internal_leakage', 'external_leakage')
# The estimates judged identified or not by their interval (the LVDT offset is the sensor's).
JUDGED = ('solenoid_force_constant', 'current_time_constant', 'spool_frequency',
          'spool_damping_ratio', 'spool_force_gain', 'piston_flow_gain', 'rod_flow_gain',
          'bulk_modulus', 'internal_leakage', 'external_leakage', 'load_mass', 'load_damping',
          'load_force', 'coulomb', 'breakaway', 'stribeck_velocity')
MODEL_ESTIMATES = ('solenoid_force_constant', 'spool_mass', 'spool_stiffness', 'spool_damping',
                   'piston_flow_gain', 'rod_flow_gain', 'bulk_modulus', 'internal_leakage',
                   'external_leakage', 'load_mass', 'load_damping', 'load_force')


class _Parameters:
    """Map named parameters to the solver's vector: log scale for the positive ones."""

    def __init__(self, names, initial, positive):
        self.names = tuple(names)
        self.positive = np.array([name in positive for name in names])
        self.initial = np.array([initial[name] for name in names], dtype=float)
        # The solver works on values of order one: log(value / initial) or value / scale.
        self.scale = np.where(self.positive, 1.0, np.maximum(np.abs(self.initial), 1.0))

    def to_vector(self, values):
        values = np.asarray(values, dtype=float)
        vector = values / self.scale
        positive = self.positive
        with np.errstate(divide='ignore'):  # a value driven to 0: an unbounded interval
            vector[positive] = np.log(np.abs(values[positive])
                                      / np.abs(self.initial[positive]))
        return vector

    def to_vector_one(self, index, value):
        """Return one parameter's ``value`` on the solver's scale."""
        if self.positive[index]:
            return math.log(abs(value) / abs(self.initial[index]))
        return value / self.scale[index]

    def from_vector(self, vector):
        return np.where(self.positive, np.abs(self.initial) * np.exp(vector),
                        vector * self.scale)

    def named(self, vector):
        return dict(zip(self.names, self.from_vector(vector), strict=True))


def _sandwich_covariance(jacobian, residuals, lags):
    """Newey-West covariance of least-squares parameters with correlated residuals."""
    bread = linalg.pinvh(jacobian.T @ jacobian)
    scores = jacobian * residuals[:, None]
    meat = scores.T @ scores
    for lag in range(1, lags + 1):
        weight = 1.0 - lag / (lags + 1.0)
        cross = scores[lag:].T @ scores[:-lag]
        meat += weight * (cross + cross.T)
    return bread @ meat @ bread


class _Fit:
    """One least-squares fit: its parameters, solution, statistical deviations and signals."""

    def __init__(self, parameters, residual_function, lags, bounds=None):
        self.parameters = parameters
        start = parameters.to_vector(parameters.initial)
        lower = np.full(len(start), -np.inf)
        upper = np.full(len(start), np.inf)
        for name, (low, high) in (bounds or {}).items():
            index = parameters.names.index(name)
            lower[index], upper[index] = parameters.to_vector_one(index, low), \
                parameters.to_vector_one(index, high)
        start = np.clip(start, lower + 1e-9, upper - 1e-9)
        result = optimize.least_squares(residual_function, start, method='trf',
                                        x_scale='jac', max_nfev=200, bounds=(lower, upper))
        self.vector = result.x
        self.residuals, jacobian = result.fun, result.jac
        self.at_bound = np.minimum(result.x - lower, upper - result.x) < 1e-6
        covariance = _sandwich_covariance(jacobian, self.residuals, lags)
        self.deviation = np.sqrt(np.maximum(np.diag(covariance), 0.0))
        # Each parameter's term in the residual (the Jacobian's column times the value, on
        # the fitted scale), over the residual: how much of the record it explains.
        terms = jacobian * np.where(parameters.positive, 1.0, result.x)
        self.share = np.sqrt(np.mean(terms ** 2, axis=0)) / max(
            float(np.sqrt(np.mean(self.residuals ** 2))), 1e-300)

    @property
    def values(self):
        """The fitted values by name."""
        return self.parameters.named(self.vector)

    def estimates(self, units, variants=(), largest_width=math.inf, resolution=0.0):
        """Return {name: Estimate}, widened by how far the ``variants`` (_Fit) moved.

        The half-width on the fitted scale is 1.96 sqrt(s^2 + d^2): s the sandwich deviation,
        d the largest shift of a variant fit (another filter, one half of the record), and
        at least ``resolution`` of the value: below it the small biases of equation error
        that no variant shows (filtered products of signals) decide the coverage.  An
        estimate whose interval reaches beyond ``largest_width`` of its value is not
        identified; its reason gives the share of the fit's residual its term explains.
        """
        names = self.parameters.names
        shifts = [np.abs(self.parameters.to_vector([variant.values[name] for name in names])
                         - self.vector) for variant in variants]
        systematic = np.max(shifts, axis=0) if shifts else 0.0
        half_width = np.maximum(Z_95 * np.sqrt(self.deviation ** 2 + systematic ** 2),
                                np.where(self.parameters.positive, math.log1p(resolution),
                                         resolution * np.abs(self.vector)))
        values = self.parameters.from_vector(self.vector)
        lows = self.parameters.from_vector(self.vector - half_width)
        highs = self.parameters.from_vector(self.vector + half_width)
        # A signed parameter's interval is weighed against its scale too: near 0 its value
        # is small, not unknown.
        floors = np.where(self.parameters.positive, 0.0, self.parameters.scale)
        estimates = {}
        for index, name in enumerate(self.parameters.names):
            low, high = sorted((float(lows[index]), float(highs[index])))
            estimate = _judged(Estimate(float(values[index]), low, high, units[name]),
                               largest_width if name in JUDGED else math.inf,
                               f'; its term is {self.share[index]:.2g} times the residual of '
                               f'its fit', floors[index])
            if self.at_bound[index] and estimate.identified:
                estimate = replace(estimate, identified=False, reason=(
                    'the trial does not determine it: the fit ends at the bound of its '
                    'search range'))
            estimates[name] = estimate
        return estimates


def _judged(estimate, largest_width, why='', floor=0.0):
    """Return ``estimate``, not identified if its interval is wider than ``largest_width``.

    The width is the interval's largest distance from the value over max(|value|, floor).
    """
    width = estimate.width(floor)
    if width <= largest_width:
        return estimate
    return replace(estimate, identified=False, reason=(
        f'the trial does not determine it: its 95 % interval reaches {100.0 * width:.3g} % '
        f'from the value, beyond the {100.0 * largest_width:g} % of an identified one{why}'))


def _lowpass(values, cutoff, period):
    """Zero-phase 4th-order Butterworth low-pass at ``cutoff`` [Hz]."""
    nyquist = 0.5 / period
    sos = signal.butter(4, min(cutoff / nyquist, 0.99), output='sos')
    return signal.sosfiltfilt(sos, values)


def _derivative(values, period):
    return np.gradient(values, period)


def _signed_root(pressure_drop):
    return np.sign(pressure_drop) * np.sqrt(np.abs(pressure_drop))


def orifice_roots(spool_position, piston_pressure, rod_pressure, model):
    """Return z sign(dp) sqrt|dp| of the piston-side and rod-side edges, (14)-(15).

    Multiplied by kP and kR these are the flow into the piston chamber and out of the rod
    chamber [m^3/s].
    """
    opening = spool_position >= 0.0
    piston_drop = np.where(opening, model.supply_pressure - piston_pressure,
                           piston_pressure - model.tank_pressure)
    rod_drop = np.where(opening, rod_pressure - model.tank_pressure,
                        model.supply_pressure - rod_pressure)
    return (spool_position * _signed_root(piston_drop),
            spool_position * _signed_root(rod_drop))


SPOOL_UNITS = {'solenoid_force_constant': 'N/A', 'current_time_constant': 's',
               'spool_frequency': 'rad/s', 'spool_damping_ratio': '',
               'spool_force_gain': 'm/(s^2*A)', 'lvdt_offset': 'm'}
CHAMBER_UNITS = {'piston_flow_gain': 'm^2/(s*Pa^0.5)', 'rod_flow_gain': 'm^2/(s*Pa^0.5)',
                 'bulk_modulus': 'Pa', 'internal_leakage': 'm^3/(s*Pa)',
                 'external_leakage': 'm^3/(s*Pa)'}
LOAD_UNITS = {'load_mass': 'kg', 'load_damping': 'N*s/m', 'load_force': 'N', 'coulomb': 'N',
              'breakaway': 'N', 'stribeck_velocity': 'm/s'}


def _spool_model(record, initial):
    """Return (parameters, simulate) of the current loop and spool driven by the command."""
    period = record.period
    command = record.force_command
    stiffness, mass = initial.spool_stiffness, initial.spool_mass
    guess = {'solenoid_force_constant': initial.solenoid_force_constant,
             'current_time_constant': initial.current_time_constant,
             'spool_frequency': math.sqrt(stiffness / mass),
             'spool_damping_ratio': initial.spool_damping / (2.0 * math.sqrt(stiffness * mass)),
             'spool_force_gain': initial.solenoid_force_constant / mass,
             'lvdt_offset': 0.0}
    parameters = _Parameters(SPOOL_UNITS, guess, set(SPOOL_UNITS) - {'lvdt_offset'})
    parameters.scale[-1] = initial.spool_travel_limit * 1e-2

    def simulate(values):
        force_constant, tau, omega, damping, gain, offset = values
        a = np.array([[-1.0 / tau, 0.0, 0.0],
                      [0.0, 0.0, 1.0],
                      [gain, -omega ** 2, -2.0 * damping * omega]])
        b = np.array([[1.0 / (force_constant * tau)], [0.0], [0.0]])
        augmented = np.zeros((4, 4))
        augmented[:3, :3], augmented[:3, 3:] = a * period, b * period
        discrete = linalg.expm(augmented)  # exact zero-order hold over one period
        ad, bd = discrete[:3, :3], discrete[:3, 3:]
        outputs = []
        for row in (np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]])):
            numerator, denominator = signal.ss2tf(ad, bd, row, np.zeros((1, 1)))
            outputs.append(signal.lfilter(numerator[0], denominator, command))
        return outputs[0], outputs[1] + offset

    return parameters, simulate


def _spool_fit(record, initial, window, lags, weights=None):
    """Simulation-error fit of the current loop and the spool over the samples ``window``."""
    parameters, simulate = _spool_model(record, initial)
    measured_current = record.coil_current[window]
    measured_spool = record.spool_position[window]
    if weights is None:
        weights = (1.0 / max(np.std(measured_current), 1e-9),
                   1.0 / max(np.std(measured_spool), 1e-12))

    def residuals(vector):
        current, spool = simulate(parameters.from_vector(vector))
        return np.concatenate([(current[window] - measured_current) * weights[0],
                               (spool[window] - measured_spool) * weights[1]])

    fit = _Fit(parameters, residuals, lags)
    fit.simulate = simulate
    return fit


def _spool_linear(record, model, options):
    """Mark the samples where solenoid and spool are linear: off the stops and force limit.

    A contact is padded by ``stop_margin`` on both sides, the time the spool takes to forget
    it.
    """
    travel = options.stop_fraction * model.spool_travel_limit
    nonlinear = ((np.abs(record.spool_position) > travel)
                 | (np.abs(record.force_command) >= options.stop_fraction
                    * model.solenoid_force_limit))
    pad = int(round(options.stop_margin / record.period))
    if pad and nonlinear.any():
        nonlinear = np.convolve(nonlinear, np.ones(2 * pad + 1), mode='same') > 0.0
    return ~nonlinear


def _spool_weights(record, initial, window):
    """Weights that give each signal of the spool fit residuals of unit spread."""
    first = _spool_fit(record, initial, window, 0)
    current, spool = np.split(first.residuals, 2)
    start = (1.0 / max(np.std(record.coil_current[window]), 1e-9),
             1.0 / max(np.std(record.spool_position[window]), 1e-12))
    return (start[0] / max(np.std(current), 1e-12), start[1] / max(np.std(spool), 1e-12))


def _spool_physical(estimates, largest_width):
    """Turn the spool's frequency, damping ratio and force gain into ms, ks, bs estimates.

    The relative half-widths of the factors add in quadrature (their correlation ignored).
    """
    def relative(estimate):
        return 0.5 * (estimate.high - estimate.low) / abs(estimate.value)

    def derived(value, unit, *factors):
        width = math.sqrt(sum(relative(f) ** 2 for f in factors))
        return _judged(Estimate(value, value * math.exp(-width), value * math.exp(width), unit),
                       largest_width)

    force_constant = estimates['solenoid_force_constant']
    omega = estimates['spool_frequency']
    ratio = estimates['spool_damping_ratio']
    gain = estimates['spool_force_gain']
    mass = force_constant.value / gain.value
    return {'spool_mass': derived(mass, 'kg', force_constant, gain),
            'spool_stiffness': derived(mass * omega.value ** 2, 'N/m', force_constant, gain,
                                       omega, omega),
            'spool_damping': derived(2.0 * ratio.value * omega.value * mass, 'N*s/m',
                                     force_constant, gain, omega, ratio)}


def _chamber_columns(record, model, cutoff, smooth, keep):
    """Return the filtered terms of (12)-(13) at the samples ``keep``."""
    period = record.period
    x, pp, pr, z = (smooth[name] for name in ('x', 'pp', 'pr', 'z'))
    velocity = _derivative(x, period)
    piston_root, rod_root = orifice_roots(z, pp, pr, model)
    area_p, area_r = model.piston_area, model.rod_side_area

    def term(values):
        return _lowpass(values, cutoff, period)[keep]

    return {
        'piston_root': term(piston_root), 'rod_root': term(rod_root),
        'piston_displacement': term(area_p * velocity),
        'rod_displacement': term(area_r * velocity),
        'leak_difference': term(pp - pr), 'piston_pressure': term(pp), 'rod_pressure': term(pr),
        'piston_compression': term(area_p * x * _derivative(pp, period)),
        'rod_compression': term(area_r * (model.cylinder_length - x) * _derivative(pr, period)),
    }


def _chamber_flows(columns, values):
    """Residual flows [m^3/s] of (12) and (13) for values (kP, kR, beta_e, Cip, Cep)."""
    kp, kr, beta, internal, external = values
    piston = (kp * columns['piston_root'] - columns['piston_displacement']
              - internal * columns['leak_difference']
              - external * columns['piston_pressure'] - columns['piston_compression'] / beta)
    rod = (-kr * columns['rod_root'] + columns['rod_displacement']
           + internal * columns['leak_difference']
           - external * columns['rod_pressure'] - columns['rod_compression'] / beta)
    return piston, rod


def _chamber_fit(record, model, initial, smooth, keep, cutoff, lags):
    """Equation-error fit of both chambers (12)-(13): kP, kR, beta_e, Cip, Cep."""
    columns = _chamber_columns(record, model, cutoff, smooth, keep)
    guess = {name: getattr(initial, name) for name in CHAMBER_UNITS}
    parameters = _Parameters(CHAMBER_UNITS, guess,
                             {'piston_flow_gain', 'rod_flow_gain', 'bulk_modulus'})
    parameters.scale[3:] = 1e-13  # leakages [m^3/(s*Pa)], of either sign while fitting
    flow_scale = max(np.std(columns['piston_displacement']), 1e-12)

    def residuals(vector):
        return np.concatenate(_chamber_flows(columns, parameters.from_vector(vector))) \
            / flow_scale

    fit = _Fit(parameters, residuals, lags)
    fit.columns = columns
    return fit


def _load_columns(record, model, options, cutoff, smooth, keep, weight):
    """Return the filtered terms of (8) at the samples ``keep``, and the friction's velocity.

    Each term is multiplied by ``weight`` (1 where the load fit trusts the sample, 0 where
    not) before its last low-pass, so the equation holds for the filtered terms however
    near a left-out sample a kept one lies.
    """
    period = record.period
    x, pp, pr = smooth['x'], smooth['pp'], smooth['pr']
    velocity = _derivative(x, period)

    def term(values):
        return _lowpass(weight * values, cutoff, period)[keep]

    sliding = np.tanh(velocity / options.smoothing_velocity)
    return {'force': term(pp * model.piston_area - pr * model.rod_side_area
                          - model.load_stiffness * x),
            'acceleration': term(_derivative(velocity, period)),
            'speed': term(velocity), 'sliding': term(sliding),
            'constant': term(np.ones_like(velocity)),
            'velocity': velocity, 'sliding_raw': sliding, 'term': term}


def _load_force(columns, values):
    """Return the right-hand side of (8) with friction [N] for (mL, bL, FL, F_C, F_S, v_S)."""
    mass, damping, load, coulomb, breakaway, stribeck = values
    excess = breakaway - coulomb
    peak = columns['term'](np.exp(-(columns['velocity'] / stribeck) ** 2)
                           * columns['sliding_raw'])
    return (mass * columns['acceleration'] + damping * columns['speed']
            + load * columns['constant'] + coulomb * columns['sliding'] + excess * peak)


STRIBECK_GRID = np.geomspace(5e-4, 0.2, 27)  # [m/s] starting values of v_S tried


def _load_start(columns, initial):
    """Return starting values of the load fit: the best v_S of a grid, the rest linear.

    With v_S fixed, (8) is linear in mL, bL, FL, F_C and F_S; a local search from one v_S
    alone can end in a friction curve that only mimics the true one over the speeds seen.
    """
    best = None
    for stribeck in STRIBECK_GRID:
        peak = columns['term'](np.exp(-(columns['velocity'] / stribeck) ** 2)
                               * columns['sliding_raw'])
        design = np.column_stack([columns['acceleration'], columns['speed'],
                                  columns['constant'], columns['sliding'] - peak, peak])
        solution, *_ = np.linalg.lstsq(design, columns['force'], rcond=None)
        cost = float(np.sum((design @ solution - columns['force']) ** 2))
        if best is None or cost < best[0]:
            best = (cost, solution, stribeck)
    _, (mass, damping, load, coulomb, breakaway), stribeck = best
    return {'load_mass': mass if mass > 0.0 else initial.load_mass, 'load_damping': damping,
            'load_force': load, 'coulomb': coulomb, 'breakaway': breakaway,
            'stribeck_velocity': stribeck}


def _load_fit(record, model, options, initial, smooth, keep, cutoff, lags, weight):
    """Equation-error fit of the piston and load (8): mL, bL, FL and the seal friction."""
    columns = _load_columns(record, model, options, cutoff, smooth, keep, weight)
    force_scale = max(np.std(columns['force']), 1.0)
    parameters = _Parameters(LOAD_UNITS, _load_start(columns, initial),
                             {'load_mass', 'stribeck_velocity'})
    parameters.scale[1] = max(abs(initial.load_damping),
                              force_scale / max(np.std(columns['speed']), 1e-9))
    parameters.scale[2:5] = force_scale

    def residuals(vector):
        return (_load_force(columns, parameters.from_vector(vector)) - columns['force']) \
            / force_scale

    fit = _Fit(parameters, residuals, lags,
               {'stribeck_velocity': (STRIBECK_GRID[0], STRIBECK_GRID[-1])})
    fit.columns = columns
    return fit


def _smoothed(record, options, lvdt_offset):
    """Signals smoothed at the wide cutoff, before they are differentiated (z less the offset)."""
    period = record.period
    return {name: _lowpass(values, options.wide_cutoff, period) for name, values in
            (('x', record.piston_position), ('pp', record.piston_pressure),
             ('pr', record.rod_pressure), ('z', record.spool_position - lvdt_offset))}


def _with_more_noise(record, options):
    """Return ``record`` with as much noise again added to both pressures (seeded).

    The pressures enter the nonlinear terms of (12)-(13) (orifice roots, pressure
    derivatives), where their noise biases equation error; the shift of the estimates when
    the noise variance doubles shows that bias (simulation-extrapolation).  The transducer
    noise is taken as white: its part above ``wide_cutoff``, scaled to the whole band.
    """
    generator = np.random.default_rng(0)
    share = 1.0 - min(options.wide_cutoff * 2.0 * record.period, 0.99)

    def noisier(pressure):
        noise = np.std(pressure - _lowpass(pressure, options.wide_cutoff, record.period))
        return pressure + noise / math.sqrt(share) * generator.standard_normal(len(pressure))

    return replace(record, piston_pressure=noisier(record.piston_pressure),
                   rod_pressure=noisier(record.rod_pressure))


def _moving(position, period, speed, margin):
    """Mark the samples farther than ``margin`` [s] from any speed below ``speed`` [m/s]."""
    slow = np.abs(_derivative(position, period)) < speed
    pad = int(round(margin / period))
    if pad and slow.any():
        slow = np.convolve(slow, np.ones(2 * pad + 1), mode='same') > 0.0
    return ~slow


def _filled(record, model, empty_fraction, margin):
    """Mark the samples where both chambers are filled: above ``empty_fraction`` of PS - PT.

    A chamber at tank pressure cavitates (its pressure can fall no further, (12)-(13) do not
    hold) and the transducers clip there, so the piston force read from them is wrong too;
    padded by ``margin`` [s].
    """
    floor = model.tank_pressure + empty_fraction * (model.supply_pressure
                                                    - model.tank_pressure)
    empty = (record.piston_pressure < floor) | (record.rod_pressure < floor)
    pad = int(round(margin / record.period))
    if pad and empty.any():
        empty = np.convolve(empty, np.ones(2 * pad + 1), mode='same') > 0.0
    return ~empty


def _halves(samples):
    """Return the first and the second half of an index array."""
    middle = len(samples) // 2
    return samples[:middle], samples[middle:]


def identify(record, model, current_time_constant=2.0e-4, options=None):
    """Estimate the rig's parameters from one trial.

    Each fit is repeated on the two halves of the record, each equation-error fit with its
    last low-pass at 0.6 and 1.5 times ``cutoff``, and the load fit with three times the
    ``reversal_speed``; how far these moved the estimate widens its interval
    (:meth:`_Fit.estimates`).

    Parameters
    ----------
    record : RigRecord
        The trial's signals.
    model : ModelParameters
        Known geometry, supply and limits, and the starting values of the estimates.
    current_time_constant : float
        Starting value of the current loop's lag [s].
    options : IdentificationOptions, optional

    Returns
    -------
    Identification

    Raises
    ------
    ValueError
        When the record is too short for the settling time and the filters.
    """
    options = options or IdentificationOptions()
    duration = record.time[-1] - record.time[0]
    if duration < 4.0 * options.settle:
        raise ValueError(f'the record lasts {duration:g} s; with settle = {options.settle:g} s '
                         f'it needs at least {4.0 * options.settle:g} s')
    initial = _Initial(model, current_time_constant)
    start = int(round(options.settle / record.period))
    spool, samples, spool_estimates = _identify_spool(record, model, initial, options, start)
    offset = spool_estimates['lvdt_offset'].value
    smooth = [_smoothed(record, options, offset),
              _smoothed(record, replace(options, wide_cutoff=0.5 * options.wide_cutoff), offset),
              _smoothed(_with_more_noise(record, options), options, offset)]
    keep = np.arange(start, len(record.time) - start // 4, options.decimation)  # filter ends
    (chambers, chamber_keep, chamber_estimates), (load, load_keep, load_estimates) = \
        _identify_hydraulics(record, model, initial, options, smooth, keep)
    estimates = {**spool_estimates, **_spool_physical(spool_estimates, options.largest_width),
                 **chamber_estimates, **_breakaway_judged(load_estimates)}
    fits = _fitted_signals(record, (spool, samples), (chambers, chamber_keep),
                           (load, load_keep))
    rms = {name: float(np.sqrt(np.mean((measured - predicted) ** 2)))
           for name, (_, measured, predicted) in fits.items()}
    return Identification(estimates, fits, rms)


def _identify_hydraulics(record, model, initial, options, smooth, keep):
    """Fit the chambers and the load with their variants on the samples ``keep``.

    Returns (fit, samples, estimates) of the chambers and of the load.
    """
    lags = options.correlation_lags
    chamber_keep = keep[_filled(record, model, options.empty_fraction,
                                options.empty_margin)[keep]]
    # The chambers' floor at three times empty_fraction: how much the samples near
    # cavitation move the estimates.
    fuller = keep[_filled(record, model, 3.0 * options.empty_fraction,
                          options.empty_margin)[keep]]
    chambers, chamber_estimates = _with_variants(
        chamber_keep, options, smooth,
        lambda rows, cutoff, smooth, wide=False: _chamber_fit(
            record, model, initial, smooth, fuller if wide else rows, cutoff, lags),
        CHAMBER_UNITS)
    # The load fit weighs each sample 1 or 0 before its last low-pass (_load_columns): off
    # where a chamber is empty or the piston reverses, padded by the wide smoothing's reach.
    position = smooth[0]['x']
    filled = _filled(record, model, options.empty_fraction, options.reversal_margin)

    def trusted(factor):
        return (filled & _moving(position, record.period, factor * options.reversal_speed,
                                 factor * options.reversal_margin)).astype(float)

    weight = trusted(1.0)
    # The reversals left out up to three times the speed, three times as long: how much the
    # friction's transition through zero speed moves the estimates.
    wider = trusted(3.0)
    load_keep = keep[_lowpass(weight, options.cutoff, record.period)[keep]
                     > options.kept_share]
    load, load_estimates = _with_variants(
        load_keep, options, smooth,
        lambda rows, cutoff, smooth, wide=False: _load_fit(
            record, model, options, initial, smooth, rows, cutoff, lags,
            wider if wide else weight),
        LOAD_UNITS)
    return (chambers, chamber_keep, chamber_estimates), (load, load_keep, load_estimates)


def _breakaway_judged(estimates):
    """Return the load estimates with the breakaway force not identified without v_S.

    F_S is the friction at rest, where the fit has no samples: it extrapolates the Stribeck
    curve down from the speeds seen, which only an identified v_S makes a measurement.
    """
    stribeck = estimates['stribeck_velocity']
    if stribeck.identified or not estimates['breakaway'].identified:
        return estimates
    return {**estimates, 'breakaway': replace(
        estimates['breakaway'], identified=False,
        reason='the trial does not determine it: it is the friction at rest, extrapolated '
               'from the speeds seen along a Stribeck curve whose stribeck_velocity is not '
               'identified')}


def _identify_spool(record, model, initial, options, start):
    """Fit the current loop and spool on its linear samples; return (fit, samples, estimates).

    The fit is repeated on each half of the samples, which widens the intervals.
    """
    lags = options.correlation_lags
    linear = _spool_linear(record, model, options)
    samples = np.flatnonzero(linear[start:]) + start
    if len(samples) < len(record.time) // 4:
        raise ValueError(f'the spool sits at its stops or the solenoid at its force limit for '
                         f'{100.0 * (1.0 - np.mean(linear)):.0f} % of the record: too little '
                         f'is left for the spool fit; excite with a lower speed_fraction')
    weights = _spool_weights(record, initial, samples)
    spool = _spool_fit(record, initial, samples, lags, weights)
    spool_estimates = spool.estimates(
        SPOOL_UNITS, [_spool_fit(record, initial, half, lags, weights)
                      for half in _halves(samples)], options.largest_width, options.resolution)
    return spool, samples, spool_estimates


def _with_variants(rows, options, smooth, fit_function, units):
    """Fit on ``rows`` and on its variants; return (fit, estimates widened by the variants).

    ``smooth``: the signals smoothed at ``wide_cutoff``, at half of it, and with the
    pressures' noise doubled (:func:`_with_more_noise`).  The variants: the last low-pass at
    0.6 and 1.5 times ``options.cutoff``, each half of ``rows``, the signals smoothed at half
    the wide cutoff (the nonlinear terms of (8) and (12)-(13) see the smoothing), the
    noisier pressures, and the fit's own wider exclusion.  ``fit_function(rows, cutoff,
    smooth, wide=False)`` returns a _Fit; ``wide=True`` leaves out more of the samples
    where the equation is least sure (the chambers' floor, the piston's reversals).
    """
    cutoff = options.cutoff
    main = fit_function(rows, cutoff, smooth[0])
    variants = [fit_function(rows, factor * cutoff, smooth[0]) for factor in (0.6, 1.5)]
    variants += [fit_function(half, cutoff, smooth[0]) for half in _halves(rows)]
    variants += [fit_function(rows, cutoff, signals) for signals in smooth[1:]]
    variants.append(fit_function(rows, cutoff, smooth[0], wide=True))
    return main, main.estimates(units, variants, options.largest_width, options.resolution)


def _fitted_signals(record, spool_fit, chamber_fit, load_fit):
    """Return {signal: (time, measured, predicted)} of each fit at its samples.

    Each argument is (fit, the record's samples it was fitted on).
    """
    (spool, samples), (chambers, chamber_keep), (load, load_keep) = (
        spool_fit, chamber_fit, load_fit)
    current, spool_position = spool.simulate(spool.parameters.from_vector(spool.vector))
    piston_flow, rod_flow = _chamber_flows(chambers.columns,
                                           chambers.parameters.from_vector(chambers.vector))
    time = record.time
    columns = chambers.columns
    return {
        'coil_current': (time[samples], record.coil_current[samples], current[samples]),
        'spool_position': (time[samples], record.spool_position[samples],
                           spool_position[samples]),
        'piston_flow': (time[chamber_keep], columns['piston_displacement'] + piston_flow,
                        columns['piston_displacement']),
        'rod_flow': (time[chamber_keep], columns['rod_displacement'] - rod_flow,
                     columns['rod_displacement']),
        'piston_force': (time[load_keep], load.columns['force'],
                         _load_force(load.columns, load.parameters.from_vector(load.vector))),
    }


class _Initial:
    """Starting values: the model's fields and the current loop's lag."""

    def __init__(self, model, current_time_constant):
        self._model = model
        self.current_time_constant = current_time_constant

    def __getattr__(self, name):
        return getattr(self._model, name)
