"""Reference trajectories x_d(t) with exact, bounded derivatives up to the fifth.

The backstepping law (56) needs x_d and x_d' ... x_d''''' (the fifth derivative), so every
reference here returns all six from ``sample(t)`` in closed form.  Kinds:

- ``Sine``: offset + amplitude * sin(2 pi f t + phase), faded in by a smooth ramp;
- ``MultiSine``: a sum of sines about one offset, with the same ramp;
- ``PointToPoint``: moves between waypoints along a degree-11 blend, with dwells;
- ``Hold``: a constant position;
- ``Excitation``: a multisine for identification whose amplitudes the rig's stroke, valve
  speed and force decide (``fit_to_rig`` builds it on a model).

A sine that starts at t = 0 at full amplitude asks for a velocity step, which the plant cannot
follow and the controller answers with a start-up transient.  The ramp multiplies the sines by
rho(t) = s(t / ramp_time), the same blend as the point-to-point moves, and the derivatives of
the product follow from Leibniz' rule, (rho g)^(n) = sum_k C(n, k) rho^(k) g^(n - k), so the
reference stays C^5 through the end of the ramp.

The blend s(tau) on [0, 1] is the polynomial with s(0) = 0, s(1) = 1 and its derivatives 1 to 5
zero at both ends: twelve conditions, so degree 11, and

    s'(tau) = 2772 tau^5 (1 - tau)^5,  2772 = 1 / B(6, 6),
    s(tau) = 462 tau^6 - 1980 tau^7 + 3465 tau^8 - 3080 tau^9 + 1386 tau^10 - 252 tau^11.

It is also the polynomial that minimises the integral of s^(6) squared under those conditions
(the Euler-Lagrange equation s^(12) = 0), the next member of the minimum-jerk/snap family.
Joined to constant holds it gives a C^5 reference; the sixth derivative jumps at the joins.

``sample(t)`` takes a few microseconds (plain ``math`` floats), once per control step.
``position_range()`` and ``max_abs_derivatives()`` give the envelope for feasibility checks
(stroke, peak velocity against what the valve can pass): ``within_stroke`` and
``within_valve_speed`` check them.
"""

from dataclasses import dataclass, field, replace
import itertools
import math

from hydro_backstepping.core.specs import check_ranges, spec

# s(tau) = sum_j BLEND_COEFFICIENTS[j] tau^(6 + j): the degree-11 C^5 blend (module docstring).
_BLEND_COEFFICIENTS = (462.0, -1980.0, 3465.0, -3080.0, 1386.0, -252.0)


def _derivative_coefficients(order):
    """Coefficients of tau^(6 - order + j), j = 0..5, in the order-th derivative of s."""
    coefficients = []
    for j, coefficient in enumerate(_BLEND_COEFFICIENTS):
        power = 6 + j
        for step in range(order):
            coefficient *= power - step
        coefficients.append(coefficient)
    return tuple(coefficients)


_BLEND_DERIVATIVES = tuple(_derivative_coefficients(order) for order in range(6))

# max over [0, 1] of |s^(k)(tau)| for k = 0..5, from the real roots of s^(k+1) (exact for
# k = 0, 1, 3, 5; the others to 15 digits, checked in the tests).
_BLEND_PEAKS = (1.0, 2.70703125, 11.2665752171925, 108.28125, 945.728567163025, 10395.0)

_BINOMIAL = tuple(tuple(math.comb(n, k) for k in range(n + 1)) for n in range(6))

_ZERO_DERIVATIVES = (0.0, 0.0, 0.0, 0.0, 0.0)


def blend(tau):
    """Evaluate the C^5 blend s and its first five derivatives with respect to tau.

    Parameters
    ----------
    tau : float
        Normalised time [-], clamped to [0, 1] (s = 0 before, s = 1 after).

    Returns
    -------
    tuple of 6 float
        s(tau), s'(tau), ..., s'''''(tau) [-].

    """
    if tau <= 0.0:
        return (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    if tau >= 1.0:
        return (1.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    powers = (1.0, tau, tau ** 2, tau ** 3, tau ** 4, tau ** 5, tau ** 6)
    return tuple([powers[6 - order]
                  * (c0 + tau * (c1 + tau * (c2 + tau * (c3 + tau * (c4 + tau * c5)))))
                  for order, (c0, c1, c2, c3, c4, c5) in enumerate(_BLEND_DERIVATIVES)])


def _check_number(owner, name, value, unit, low=-math.inf, high=math.inf, low_open=False):
    """Raise ValueError unless value is a finite real number in [low, high] (or (low, high])."""
    left = '(' if low_open else '['
    allowed = f'{left}{low:g}, {high:g}]'
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f'{owner} {name} must be a number in {unit} within {allowed}, '
                         f'got {value!r}')
    inside = (low < value if low_open else low <= value) and value <= high
    if not (math.isfinite(value) and inside):
        raise ValueError(f'{owner} {name} = {value!r} {unit} is outside its allowed range '
                         f'{allowed}')
    return float(value)


# The ranges of the reference fields (a field shared by two kinds means the same in both).
# An open infinite limit asks for a finite value.
_INF = math.inf


def _any(default, unit, doc):
    return spec(default, unit, -_INF, _INF, doc, open_low=True, open_high=True)


def _at_least_zero(default, unit, doc):
    return spec(default, unit, 0.0, _INF, doc, open_high=True)


def _positive(default, unit, doc):
    return spec(default, unit, 0.0, _INF, doc, open_low=True, open_high=True)


def _offset():
    return _any(0.15, 'm', 'sine, multisine: centre of the motion.')


def _ramp_time():
    return _at_least_zero(1.0, 's', 'sine, multisine: duration of the C^5 amplitude ramp-in.')


def _sine_components(amplitudes, frequencies, phases):
    """Precompute (A, A w, A w^2, ..., A w^5, w, phase) for each sine component."""
    components = []
    for amplitude, frequency, phase in zip(amplitudes, frequencies, phases, strict=True):
        omega = 2.0 * math.pi * frequency
        components.append((tuple(amplitude * omega ** order for order in range(6)),
                           omega, phase))
    return tuple(components)


def _sum_of_sines(t, components):
    """Return g(t) = sum A sin(w t + phase) and its first five derivatives."""
    g0 = g1 = g2 = g3 = g4 = g5 = 0.0
    for (a0, a1, a2, a3, a4, a5), omega, phase in components:
        angle = omega * t + phase
        sine = math.sin(angle)
        cosine = math.cos(angle)
        g0 += a0 * sine
        g1 += a1 * cosine
        g2 -= a2 * sine
        g3 -= a3 * cosine
        g4 += a4 * sine
        g5 += a5 * cosine
    return g0, g1, g2, g3, g4, g5


def _ramped_sines(t, offset, ramp_time, components):
    """Sample offset + rho(t) g(t) with its derivatives, by Leibniz' rule during the ramp."""
    if ramp_time > 0.0 and t < ramp_time:
        if t <= 0.0:
            return (offset, 0.0, 0.0, 0.0, 0.0, 0.0)
        g0, g1, g2, g3, g4, g5 = _sum_of_sines(t, components)
        s0, s1, s2, s3, s4, s5 = blend(t / ramp_time)
        rate = 1.0 / ramp_time
        r1, r2, r3 = s1 * rate, s2 * rate ** 2, s3 * rate ** 3
        r4, r5 = s4 * rate ** 4, s5 * rate ** 5
        # Leibniz: (rho g)^(n) = sum_k C(n, k) rho^(k) g^(n - k).
        return (offset + s0 * g0,
                s0 * g1 + r1 * g0,
                s0 * g2 + 2.0 * r1 * g1 + r2 * g0,
                s0 * g3 + 3.0 * (r1 * g2 + r2 * g1) + r3 * g0,
                s0 * g4 + 4.0 * (r1 * g3 + r3 * g1) + 6.0 * r2 * g2 + r4 * g0,
                s0 * g5 + 5.0 * (r1 * g4 + r4 * g1) + 10.0 * (r2 * g3 + r3 * g2) + r5 * g0)
    g0, g1, g2, g3, g4, g5 = _sum_of_sines(t, components)
    return (offset + g0, g1, g2, g3, g4, g5)


def _ramped_sines_bounds(offset, ramp_time, components):
    """Upper bounds of |x_d^(n)|, n = 0..5, for offset + rho(t) g(t)."""
    sine_peaks = [sum(scaled[order] for scaled, _, _ in components) for order in range(6)]
    if ramp_time > 0.0:
        ramp_peaks = [_BLEND_PEAKS[order] / ramp_time ** order for order in range(6)]
    else:
        ramp_peaks = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    bounds = [sum(_BINOMIAL[n][k] * ramp_peaks[k] * sine_peaks[n - k] for k in range(n + 1))
              for n in range(6)]
    bounds[0] += abs(offset)
    return tuple(bounds)


@dataclass(frozen=True)
class Sine:
    """x_d(t) = offset + rho(t) amplitude sin(2 pi frequency t + phase).

    rho is the C^5 ramp from 0 at t <= 0 to 1 at t >= ramp_time (``ramp_time = 0`` disables it:
    then rho = 1 for every t).

    Parameters
    ----------
    amplitude : float
        Half the peak-to-peak motion [m], >= 0.
    frequency : float
        [Hz], > 0.
    offset : float
        Centre of the motion [m].
    phase : float
        Phase at t = 0 [rad].
    ramp_time : float
        Duration of the amplitude ramp-in [s], >= 0.

    """

    amplitude: float = _at_least_zero(0.05, 'm', 'sine: half the peak-to-peak motion.')
    frequency: float = _positive(0.5, 'Hz', 'sine: frequency.')
    offset: float = _offset()
    phase: float = _any(0.0, 'rad', 'sine: phase at t = 0.')
    ramp_time: float = _ramp_time()
    _components: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        """Validate the parameters and precompute the sine scalings."""
        check_ranges(self, 'Sine')
        object.__setattr__(self, '_components', _sine_components(
            (self.amplitude,), (self.frequency,), (self.phase,)))

    def sample(self, t):
        """Return (x_d, x_d', ..., x_d''''') at time t [s], in m, m/s, ..., m/s^5."""
        return _ramped_sines(t, self.offset, self.ramp_time, self._components)

    def position_range(self):
        """Return the lowest and highest x_d [m] (exact: |rho| <= 1)."""
        return self.offset - self.amplitude, self.offset + self.amplitude

    def max_abs_derivatives(self):
        """Upper bounds of |x_d^(n)|, n = 0..5 [m/s^n]: exact without ramp, else Leibniz."""
        return _ramped_sines_bounds(self.offset, self.ramp_time, self._components)


@dataclass(frozen=True)
class MultiSine:
    """x_d(t) = offset + rho(t) sum_i amplitudes[i] sin(2 pi frequencies[i] t + phases[i]).

    Parameters
    ----------
    amplitudes : sequence of float
        [m], each >= 0.
    frequencies : sequence of float
        [Hz], each > 0, as many as amplitudes.
    phases : sequence of float
        [rad], as many as amplitudes; empty means all zero.
    offset : float
        Centre of the motion [m].
    ramp_time : float
        Duration of the amplitude ramp-in [s], >= 0 (see ``Sine``).

    """

    amplitudes: tuple = _at_least_zero((0.03, 0.01), 'm',
                                       'multisine: amplitude of each component.')
    frequencies: tuple = _positive((0.5, 2.0), 'Hz',
                                   'multisine: frequency of each component, as many as '
                                   'amplitudes.')
    phases: tuple = spec((), 'rad', -_INF, _INF,
                         'multisine: phase of each component, as many as amplitudes or none '
                         '(all zero).', open_low=True, open_high=True, min_length=0)
    offset: float = _offset()
    ramp_time: float = _ramp_time()
    _components: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        """Validate the parameters and precompute the sine scalings."""
        check_ranges(self, 'MultiSine')
        amplitudes = tuple(float(value) for value in self.amplitudes)
        frequencies = tuple(float(value) for value in self.frequencies)
        phases = (tuple(float(value) for value in self.phases)
                  if len(self.phases) else (0.0,) * len(amplitudes))
        if not len(amplitudes) == len(frequencies) == len(phases):
            raise ValueError(f'MultiSine needs as many frequencies ({len(frequencies)}) and '
                             f'phases ({len(phases)}, or none) as amplitudes ({len(amplitudes)})')
        object.__setattr__(self, 'amplitudes', amplitudes)
        object.__setattr__(self, 'frequencies', frequencies)
        object.__setattr__(self, 'phases', phases)
        object.__setattr__(self, '_components',
                           _sine_components(amplitudes, frequencies, phases))

    def sample(self, t):
        """Return (x_d, x_d', ..., x_d''''') at time t [s], in m, m/s, ..., m/s^5."""
        return _ramped_sines(t, self.offset, self.ramp_time, self._components)

    def position_range(self):
        """Return bounds [m] on x_d: offset -+ the sum of the amplitudes."""
        reach = sum(self.amplitudes)
        return self.offset - reach, self.offset + reach

    def max_abs_derivatives(self):
        """Upper bounds of |x_d^(n)|, n = 0..5 [m/s^n], by the triangle inequality."""
        return _ramped_sines_bounds(self.offset, self.ramp_time, self._components)


@dataclass(frozen=True)
class PointToPoint:
    """Moves through waypoints along the C^5 blend, dwelling at each one.

    Timeline: hold waypoints[0] for dwell_time, move to waypoints[1] in move_time, hold it for
    dwell_time, and so on; after the last move the reference holds the last waypoint for ever
    (``end_time``).  Before t = 0 it holds waypoints[0].  Within a move from a to b,
    x_d = a + (b - a) s(tau), tau = (t - t_start) / move_time.

    Parameters
    ----------
    waypoints : sequence of float
        Positions [m], at least two.
    move_time : float
        Duration of each move [s], > 0.
    dwell_time : float
        Hold at each waypoint before the next move [s], >= 0.

    """

    waypoints: tuple = spec((0.10, 0.20, 0.15), 'm', -_INF, _INF,
                            'point_to_point: positions passed through (a single one: use '
                            'hold).', open_low=True, open_high=True, min_length=2)
    move_time: float = _positive(1.0, 's', 'point_to_point: duration of each move.')
    dwell_time: float = _at_least_zero(
        0.5, 's', 'point_to_point: hold at each waypoint before the next move.')

    def __post_init__(self):
        """Validate the parameters."""
        check_ranges(self, 'PointToPoint')
        object.__setattr__(self, 'waypoints', tuple(float(value) for value in self.waypoints))

    @property
    def end_time(self):
        """Time [s] at which the last move ends; x_d holds the last waypoint from then on."""
        return (len(self.waypoints) - 1) * (self.move_time + self.dwell_time)

    def sample(self, t):
        """Return (x_d, x_d', ..., x_d''''') at time t [s], in m, m/s, ..., m/s^5."""
        waypoints = self.waypoints
        cycle = self.move_time + self.dwell_time
        since_first_move = t - self.dwell_time
        if since_first_move <= 0.0:
            return (waypoints[0],) + _ZERO_DERIVATIVES
        index = int(since_first_move // cycle)
        if index >= len(waypoints) - 1:
            return (waypoints[-1],) + _ZERO_DERIVATIVES
        in_move = since_first_move - index * cycle
        if in_move >= self.move_time:
            return (waypoints[index + 1],) + _ZERO_DERIVATIVES
        start = waypoints[index]
        step = waypoints[index + 1] - start
        s0, s1, s2, s3, s4, s5 = blend(in_move / self.move_time)
        rate = 1.0 / self.move_time
        return (start + step * s0, step * s1 * rate, step * s2 * rate ** 2,
                step * s3 * rate ** 3, step * s4 * rate ** 4, step * s5 * rate ** 5)

    def position_range(self):
        """Return the lowest and highest x_d [m] (exact: the blend is monotonic)."""
        return min(self.waypoints), max(self.waypoints)

    def max_abs_derivatives(self):
        """Return max |x_d^(n)|, n = 0..5 [m/s^n] (exact, from the blend's peaks)."""
        largest_step = max(abs(b - a) for a, b in itertools.pairwise(self.waypoints))
        return ((max(abs(w) for w in self.waypoints),)
                + tuple(largest_step * _BLEND_PEAKS[order] / self.move_time ** order
                        for order in range(1, 6)))


@dataclass(frozen=True)
class Hold:
    """x_d(t) = position for every t.

    Parameters
    ----------
    position : float
        [m].

    """

    position: float = _any(0.15, 'm', 'hold: the constant position.')

    def __post_init__(self):
        """Validate the parameters."""
        check_ranges(self, 'Hold')

    def sample(self, t):
        """Return (position, 0, 0, 0, 0, 0) for any time t [s]."""
        return (self.position,) + _ZERO_DERIVATIVES

    def position_range(self):
        """Return (position, position) [m]."""
        return self.position, self.position

    def max_abs_derivatives(self):
        """Return (|position|, 0, 0, 0, 0, 0) [m/s^n]."""
        return (abs(self.position),) + _ZERO_DERIVATIVES


@dataclass(frozen=True)
class Excitation:
    """A multisine for identification, sized to the rig: :meth:`fitted_to` builds it.

    Components at whole multiples of ``lowest_frequency`` spread logarithmically up to
    ``highest_frequency``, each with a velocity amplitude growing as its frequency to
    ``velocity_slope`` (0: a flat velocity spectrum; slow components move far, fast ones
    accelerate hard: at the same speed a component of frequency f asks 2 pi f times its
    velocity of the load, the inertial force m x'' the identification sees against the
    pressure transducers' noise).  The lowest component then carries ``base_share`` of the
    velocity: its amplitude is base_share / (1 - base_share) times the peak velocity of all
    the others, so the fast ones shake the piston while it slides one way, and it reverses
    only when the slow one does (the friction's sign stays put under the fast accelerations).
    Schroeder's phases
    phi_k = -pi k (k - 1) / n, which keep the crest factor of the sum low.  The amplitudes are
    the largest that keep, over one period, the position within ``stroke_fraction``
    of the half stroke about mid stroke, the speed within ``speed_fraction`` of the slower
    no-load speed of the valve (both metering edges in series) and the acceleration within
    ``acceleration_fraction`` of what the force left over by the load gives the load mass
    (:class:`~hydro_backstepping.core.capability.RigCapability`), over the ramp-in too.
    Faded in over ``ramp_periods`` periods of the lowest component.  Its speed stays far
    below the capability's ``HEADROOM`` with the default fractions, so the start-up check of
    the capability passes on any rig that can move its load.

    Parameters
    ----------
    components : int
        Number of sines, >= 2.
    lowest_frequency, highest_frequency : float
        Band [Hz].
    stroke_fraction, speed_fraction, acceleration_fraction : float
        Shares of the rig's stroke, speed and acceleration the reference may use, in [0.01, 1].
    velocity_slope : float
        Exponent of the components' velocity amplitudes over their frequency, in [0, 2].
    base_share : float
        Share of the velocity the lowest component carries, in [0, 0.95]; 0 leaves it to
        velocity_slope.
    ramp_periods : float
        Duration of the amplitude ramp-in, in periods of the lowest component (the blend's
        rates times the slow component's amplitude add to its speed; where that asks more
        than the budgets, the amplitude is scaled down).

    """

    components: int = spec(16, '', 2, 200, 'excitation: number of sines.')
    lowest_frequency: float = _positive(
        0.25, 'Hz', 'excitation: lowest component, the base of the harmonic grid.')
    highest_frequency: float = _positive(
        25.0, 'Hz', 'excitation: highest component, above lowest_frequency.')
    stroke_fraction: float = spec(
        0.7, '', 0.01, 1.0, 'excitation: share of the half stroke about mid stroke it may use.')
    speed_fraction: float = spec(
        0.4, '', 0.01, 1.0,
        'excitation: share of the no-load speed of the valve (both edges in series) it may use.')
    acceleration_fraction: float = spec(
        0.3, '', 0.01, 1.0,
        'excitation: share of the acceleration the force range gives the load it may use.')
    velocity_slope: float = spec(
        0.5, '', 0.0, 2.0,
        'excitation: velocity amplitude of a component grows as its frequency to this power.')
    base_share: float = spec(
        0.0, '', 0.0, 0.95,
        'excitation: share of the velocity the lowest component carries, its amplitude over '
        'itself plus the peak velocity of the others (0: as velocity_slope gives).')
    ramp_periods: float = spec(
        0.25, '', 0.0, 10.0,
        'excitation: ramp-in over this many periods of the lowest component.')

    def __post_init__(self):
        """Validate the parameters."""
        check_ranges(self, 'Excitation')
        if self.highest_frequency <= self.lowest_frequency:
            raise ValueError(f'Excitation highest_frequency ({self.highest_frequency:g} Hz) must '
                             f'be above lowest_frequency ({self.lowest_frequency:g} Hz)')

    def harmonics(self):
        """Return the distinct whole multiples of lowest_frequency in the band, log-spaced."""
        top = self.highest_frequency / self.lowest_frequency
        spread = [round(top ** (k / (self.components - 1))) for k in range(self.components)]
        return tuple(sorted(set(spread)))

    def fitted_to(self, model):
        """Return the MultiSine this excitation makes on ``model``'s rig.

        Raises
        ------
        ValueError
            When the rig cannot move its load (no speed or no acceleration left).
        """
        from hydro_backstepping.core.capability import RigCapability  # it imports this module
        harmonics = self.harmonics()
        count = len(harmonics)
        omegas = [2.0 * math.pi * self.lowest_frequency * h for h in harmonics]
        low, high = model.stroke_limits
        capability = RigCapability.of(model)
        speed = self.speed_fraction * min(capability.extending_speed,
                                          capability.retracting_speed)
        acceleration = self.acceleration_fraction * capability.acceleration
        if speed <= 0.0 or acceleration <= 0.0:
            force_low, force_high = model.holding_force_range
            raise ValueError(f'the rig cannot move its load: load_force {model.load_force:g} N '
                             f'against the force range [{force_low:g}, {force_high:g}] N from PT '
                             f'and PS; lower load_force or raise supply_pressure')
        phases = tuple(-math.pi * k * (k - 1) / count for k in range(1, count + 1))
        frequencies = tuple(self.lowest_frequency * h for h in harmonics)
        # Unit velocity amplitudes, then scaled to the first of the three budgets reached.
        weights = [(w / omegas[0]) ** self.velocity_slope / w for w in omegas]
        if self.base_share > 0.0:
            fast = MultiSine((0.0, *weights[1:]), frequencies, phases, 0.0, 0.0)
            fast_speed = _periodic_peaks(fast, harmonics[-1])[1]
            weights[0] = self.base_share / (1.0 - self.base_share) * fast_speed / omegas[0]
        unit = MultiSine(tuple(weights), frequencies, phases, 0.0, 0.0)
        budgets = (self.stroke_fraction * 0.5 * (high - low), speed, acceleration)
        scale = min(budget / peak for budget, peak in
                    zip(budgets, _periodic_peaks(unit, harmonics[-1]), strict=True))
        # The ramp-in adds the blend's rates times the amplitudes: scaled down where it asks
        # more than the steady motion.
        ramped = MultiSine(tuple(scale * weight for weight in weights), frequencies, phases,
                           0.0, self.ramp_periods / self.lowest_frequency)
        excess = max(peak / budget for budget, peak in
                     zip(budgets, _ramp_peaks(ramped, harmonics[-1]), strict=True))
        scale /= max(excess, 1.0)
        return MultiSine(tuple(scale * weight for weight in weights), frequencies, phases,
                         0.5 * (low + high), self.ramp_periods / self.lowest_frequency)


EXCITATION_SAMPLES = 64  # samples per period of the fastest component (_periodic_peaks)


def _periodic_peaks(reference, highest_harmonic):
    """Return max |x_d - offset|, |x_d'| and |x_d''| of a ramp-free harmonic multisine.

    Sampled over one period of the base frequency, ``EXCITATION_SAMPLES`` points per period
    of the fastest component: a sampled peak is below the true one by at most
    1 - cos(pi / EXCITATION_SAMPLES), 0.12 %.
    """
    base = min(reference.frequencies)
    count = EXCITATION_SAMPLES * highest_harmonic
    peaks = [0.0, 0.0, 0.0]
    for k in range(count):
        sample = reference.sample(k / (count * base))
        peaks = [max(peak, abs(value)) for peak, value in
                 zip(peaks, (sample[0] - reference.offset, sample[1], sample[2]), strict=True)]
    return peaks


def _ramp_peaks(reference, highest_harmonic):
    """Return max |x_d - offset|, |x_d'| and |x_d''| of a harmonic multisine over its ramp-in.

    Sampled as :func:`_periodic_peaks` samples, from 0 to ``ramp_time``.
    """
    base = min(reference.frequencies)
    count = max(1, math.ceil(EXCITATION_SAMPLES * highest_harmonic * base
                             * reference.ramp_time))
    peaks = [0.0, 0.0, 0.0]
    for k in range(count + 1):
        sample = reference.sample(k * reference.ramp_time / count)
        peaks = [max(peak, abs(value)) for peak, value in
                 zip(peaks, (sample[0] - reference.offset, sample[1], sample[2]), strict=True)]
    return peaks


REFERENCE_KINDS = {
    'sine': Sine,
    'multisine': MultiSine,
    'point_to_point': PointToPoint,
    'hold': Hold,
    'excitation': Excitation,
}


def fit_to_rig(reference, model):
    """Return ``reference`` as it runs on ``model``'s rig (an Excitation sizes itself there)."""
    fitted = getattr(reference, 'fitted_to', None)
    return reference if fitted is None else fitted(model)


def make_reference(kind, **parameters):
    """Build a reference by name, e.g. ``make_reference('sine', amplitude=0.05)``.

    Parameters
    ----------
    kind : str
        One of ``REFERENCE_KINDS``: 'sine', 'multisine', 'point_to_point', 'hold',
        'excitation' (which :func:`fit_to_rig` turns into a multisine on a rig).
    **parameters
        The fields of the chosen class (units as documented there); missing ones take defaults.

    Returns
    -------
    Sine, MultiSine, PointToPoint, Hold or Excitation

    Raises
    ------
    ValueError
        For an unknown kind, an unknown parameter name or a value out of range.

    """
    try:
        cls = REFERENCE_KINDS[kind]
    except (KeyError, TypeError):
        raise ValueError(f'unknown reference kind {kind!r}; valid kinds are: '
                         f'{", ".join(REFERENCE_KINDS)}') from None
    valid = [name for name in cls.__dataclass_fields__ if not name.startswith('_')]
    unknown = sorted(set(parameters) - set(valid))
    if unknown:
        raise ValueError(f'unknown parameter(s) {", ".join(unknown)} for reference kind '
                         f'{kind!r}; valid parameters are: {", ".join(valid)}')
    return cls(**parameters)


@dataclass(frozen=True)
class ReferenceCheck:
    """Outcome of a feasibility check: true when the reference fits, else ``reason`` says why."""

    ok: bool
    reason: str

    def __bool__(self):
        return self.ok


def within_stroke(reference, model, margin=0.005):
    """Check that a reference stays inside the stroke with a margin at both ends.

    Parameters
    ----------
    reference : Sine, MultiSine, PointToPoint or Hold
        Anything with ``position_range()`` [m].
    model : ModelParameters
        Supplies ``stroke_limits`` [m].
    margin : float
        Distance [m] the reference must keep from each end of the stroke, >= 0.

    Returns
    -------
    ReferenceCheck
        Truthy when ``stroke_low + margin <= x_d <= stroke_high - margin`` for all t; else its
        ``reason`` names the violated value and the allowed interval.

    """
    _check_number('within_stroke', 'margin', margin, 'm', 0.0)
    stroke_low, stroke_high = model.stroke_limits
    allowed_low, allowed_high = stroke_low + margin, stroke_high - margin
    lowest, highest = reference.position_range()
    allowed = (f'[{allowed_low:g}, {allowed_high:g}] m (stroke [{stroke_low:g}, '
               f'{stroke_high:g}] m less a margin of {margin:g} m)')
    if lowest < allowed_low:
        return ReferenceCheck(False, f'the reference reaches x_d = {lowest:g} m, below {allowed}')
    if highest > allowed_high:
        return ReferenceCheck(False, f'the reference reaches x_d = {highest:g} m, above {allowed}')
    return ReferenceCheck(True, f'x_d stays in [{lowest:g}, {highest:g}] m, inside {allowed}')


RAMP_SPEED_SAMPLES = 2001  # samples of x_d-dot over a fade-in ramp (peak_speed)


def peak_speed(reference):
    """Return the largest |x_d-dot| [m/s] the reference reaches, not a bound on it.

    ``max_abs_derivatives`` bounds a ramped sine's speed by Leibniz's rule, which adds the
    ramp's own rate to the sine's peak: a fade-in that never speeds the reference up beyond its
    steady peak would still count.  Here the steady part is the reference without its ramp
    (exact for a sine; for a multi-sine the sum of its components' peaks, which incommensurate
    frequencies approach) and the ramp itself is sampled.
    """
    ramp_time = getattr(reference, 'ramp_time', 0.0)
    if ramp_time <= 0.0:
        return reference.max_abs_derivatives()[1]
    steady = replace(reference, ramp_time=0.0).max_abs_derivatives()[1]
    during = max(abs(reference.sample(ramp_time * k / (RAMP_SPEED_SAMPLES - 1))[1])
                 for k in range(RAMP_SPEED_SAMPLES))
    return max(steady, during)
