"""The integrator backstepping law of Chen, Dixon, Wagner and Dawson (2002), eqs. (28)-(57).

Four design steps, one function each, turn the reference x_d ... x_d^(5) and the model state
into the solenoid force u:

1. piston:  e = x_d - x (28), r = e-dot + alpha e (29), desired valve force F_d (35);
2. force:   eta_f = F_d - F (30), desired spool function f_d (39);
3. spool:   eta_z = f_d - beta_e g z (31), desired spool velocity z-dot_d (51);
4. velocity: eta_1 = z-dot_d - z-dot (33), control force u (56).

Each step needs time derivatives of the previous one.  They are computed here along the model's
vector field, which never involves u: z-dot_d is a function of (x, x-dot, PP, PR, z, t) only, so
its derivative (73) is explicit and there is no algebraic loop.  The paper substitutes its
closed-loop identities into these derivatives ((40), (52)-(53), (73)-(75)); differentiating
directly gives the same functions of the state, and the tests check both against complex-step
derivatives and the paper's printed forms.

Weighted form.  In SI units the Lyapunov function (60) adds terms of wildly different size.
With V = 1/2 mL r^2 + 1/2 c_f eta_f^2 + 1/2 c_z eta_z^2 + 1/2 c_1 eta_1^2 every step of the
proof goes through when the cross terms become r/c_f in (39), (c_f/c_z) eta_f in (51) and
(c_z/c_1) beta_e zeta eta_z in (56); the closed loop is then

    mL r-dot     = eta_f - k1 r                                   (36)
    eta_f-dot    = eta_z - k2 eta_f - r / c_f                      (41)
    eta_z-dot    = beta_e zeta eta_1 - k3 eta_z - (c_f/c_z) eta_f  (54)
    eta_1-dot    = -(c_z/c_1) beta_e zeta eta_z - k4 eta_1         (57)

and V-dot = -k1 r^2 - k2 c_f eta_f^2 - k3 c_z eta_z^2 - k4 c_1 eta_1^2.  All weights equal to
one give the paper's law exactly.

Compiled.  The functions of the law are plain Python (they take complex numbers for the
complex-step checks) and ``register_jitable``: :class:`CompiledLaw` is the same code compiled
with numba into one function, which the controller runs.
"""

from dataclasses import astuple, dataclass, field, fields
import math
from typing import NamedTuple

import numba
from numba.extending import register_jitable
import numpy as np

from hydro_backstepping.core.capability import RigFrequencies
from hydro_backstepping.core.model import (
    ModelState,
    check_domain,
    guarded_pressure_span,
    leakage_flows,
    load_force,
    predicted_state,
    pressure_rates,
    smooth_flow,
    spool_gain,
    spool_spring_force,
    valve_force,
    within_guarded_domain,
)
from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.core.specs import check_ranges, spec

DEFAULT_ALPHA = 150.0  # [1/s], see BacksteppingGains.from_rates
DEFAULT_RATES = (150.0, 150.0, 150.0, 150.0)  # [1/s] k1/mL, k2, k3, k4
DEFAULT_COUPLING = (500.0, 500.0, 500.0)  # [rad/s] w1, w2, w3
# k1 [N*s/m] of the default tuning: the first rate times the default load mass (20 kg).
DEFAULT_K1 = DEFAULT_RATES[0] * ModelParameters.__dataclass_fields__['load_mass'].default
# The default rates as a fraction of omega_s, the couplings as fractions of (omega_h, omega_s),
# the larger product deciding (BacksteppingTuning.for_model; docs/laws.md says how they were
# chosen): the spool's fractions carry the default rig's tuned 150 1/s and 500 rad/s to any
# spool.
_DEFAULT_SPOOL_MODE = RigFrequencies.of(ModelParameters(), 1.0).spool  # [rad/s]
RATE_FRACTION = 150.0 / _DEFAULT_SPOOL_MODE
COUPLING_FRACTIONS = (0.6, 500.0 / _DEFAULT_SPOOL_MODE)
_RATE_RANGE = (1e-3, 1e5)  # [1/s]
_COUPLING_RANGE = (1.0, 1e5)  # [rad/s]


@dataclass(frozen=True)
class BacksteppingTuning:
    """The backstepping law as a user tunes it: the rates and couplings, k1 as a damping.

    These are the controller's ``backstepping.*`` parameters.  :meth:`gains` turns them into
    the :class:`BacksteppingGains` the law runs with (the weights from the couplings, once);
    the offline simulation's default gains are ``BacksteppingTuning().gains(model)`` too, so
    "the default gains" are one set of numbers.  k1 is the paper's gain of (35) [N*s/m], not a
    rate: r decays at k1 / mL, 150 1/s for the default 20 kg, slower for a heavier load.
    """

    alpha: float = spec(DEFAULT_ALPHA, '1/s', *_RATE_RANGE, 'alpha of (29): r = e-dot + alpha e.')
    k1: float = spec(DEFAULT_K1, 'N*s/m', 1e-3, 1e9,
                     'k1 of (35): the filtered error r decays at k1 / mL.')
    k2: float = spec(DEFAULT_RATES[1], '1/s', *_RATE_RANGE,
                     'k2 of (39): rate of the force error eta_f.')
    k3: float = spec(DEFAULT_RATES[2], '1/s', *_RATE_RANGE,
                     'k3 of (51): rate of the spool-function error eta_z.')
    k4: float = spec(DEFAULT_RATES[3], '1/s', *_RATE_RANGE,
                     'k4 of (56): rate of the spool-velocity error eta_1.')
    coupling_force: float = spec(DEFAULT_COUPLING[0], 'rad/s', *_COUPLING_RANGE,
                                 'w1: weight c_f = 1 / (mL w1^2) of eta_f in V (weighted law '
                                 'only).')
    coupling_spool: float = spec(DEFAULT_COUPLING[1], 'rad/s', *_COUPLING_RANGE,
                                 'w2: weight c_z = c_f / w2^2 of eta_z in V (weighted law only).')
    coupling_velocity: float = spec(DEFAULT_COUPLING[2], 'rad/s', *_COUPLING_RANGE,
                                    'w3: weight c_1 = c_z (beta_e zeta0)^2 / w3^2 of eta_1 in V '
                                    '(weighted law only).')

    def __post_init__(self):
        """Reject values outside their ranges."""
        check_ranges(self)

    @classmethod
    def for_model(cls, model, period):
        """Return the default tuning of ``model`` controlled every ``period`` [s].

        Every rate (alpha, k1 / mL, k2, k3, k4) is ``RATE_FRACTION`` of the spool mode, which
        the law drives, and every coupling the larger of ``COUPLING_FRACTIONS`` of the
        hydraulic and the spool mode (:class:`~hydro_backstepping.core.capability
        .RigFrequencies`): the cross terms tie the errors of the modes the law inverts, and
        ties slower than either mode are what it loses loops to.  The control period does not
        enter (250 Hz to 2 kHz in the envelope benchmark).
        """
        frequencies = RigFrequencies.of(model, period)
        rate = RATE_FRACTION * frequencies.spool
        hydraulic, spool = COUPLING_FRACTIONS
        coupling = max(hydraulic * frequencies.hydraulic, spool * frequencies.spool)
        return cls(rate, rate * model.load_mass, rate, rate, rate, coupling, coupling, coupling)

    def gains(self, model, zeta=None):
        """Return the BacksteppingGains of this tuning on ``model`` (weights as from_rates)."""
        force_weight, spool_weight, velocity_weight = coupling_weights(
            model, (self.coupling_force, self.coupling_spool, self.coupling_velocity), zeta)
        return BacksteppingGains(self.alpha, self.k1, self.k2, self.k3, self.k4,
                                 force_weight, spool_weight, velocity_weight)


GAIN_PARAMETERS = tuple(f.name for f in fields(BacksteppingTuning))


def coupling_weights(model, coupling, zeta=None):
    """Lyapunov weights (c_f, c_z, c_1) from the couplings (w1, w2, w3) [rad/s].

    c_f = 1/(mL w1^2), c_z = c_f/w2^2, c_1 = c_z (beta_e zeta0)^2 / w3^2, with zeta0 the value
    of zeta (49) at the operating point (default: :func:`operating_point_zeta`).
    """
    w1, w2, w3 = coupling
    if zeta is None:
        zeta = operating_point_zeta(model)
    force_weight = 1.0 / (model.load_mass * w1 ** 2)
    spool_weight = force_weight / w2 ** 2
    return force_weight, spool_weight, spool_weight * (model.bulk_modulus * zeta) ** 2 / w3 ** 2


def _gain(unit, doc):
    return field(metadata={'unit': unit, 'doc': doc})


@dataclass(frozen=True)
class BacksteppingGains:
    """Gains and Lyapunov weights of the backstepping law; swapped whole on a retune.

    Build it with :meth:`from_rates` (the weighted law, tuned by the rates each error should
    decay at) or :meth:`paper` (all weights one, as printed).
    """

    alpha: float = _gain('1/s', 'alpha of (29): filtered-error rate')
    k1: float = _gain('N*s/m', 'k1 of (35): r decays at k1/mL')
    k2: float = _gain('1/s', 'k2 of (39): force error rate')
    k3: float = _gain('1/s', 'k3 of (51): spool-function error rate')
    k4: float = _gain('1/s', 'k4 of (56): spool-velocity error rate')
    force_weight: float = _gain('m/N', 'c_f: weight of eta_f^2 in V')
    spool_weight: float = _gain('m*s^2/N', 'c_z: weight of eta_z^2 in V')
    velocity_weight: float = _gain('kg', 'c_1: weight of eta_1^2 in V')

    def __post_init__(self):
        """Every gain and weight must be a finite positive number."""
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value) or value <= 0.0:
                raise ValueError(f'{f.name} must be a finite number > 0 '
                                 f'{f.metadata["unit"]}, got {value!r}')

    @classmethod
    def paper(cls, alpha, k1, k2, k3, k4):
        """Return the paper's law: all Lyapunov weights equal to one (eq. 60)."""
        return cls(alpha, k1, k2, k3, k4, 1.0, 1.0, 1.0)

    def paper_form(self):
        """Return the paper's law with these alpha and k: every weight set to one."""
        return self.paper(self.alpha, self.k1, self.k2, self.k3, self.k4)

    @classmethod
    def default(cls, model, period=1.0e-3):
        """Return the default gains of ``model`` at ``period`` [s], as the node's."""
        return BacksteppingTuning.for_model(model, period).gains(model)

    @classmethod
    def from_rates(cls, model, alpha=DEFAULT_ALPHA, rates=DEFAULT_RATES,
                   coupling=DEFAULT_COUPLING, zeta=None):
        """Gains from the rates [1/s] each error should decay at, weights from couplings.

        ``rates`` are k1/mL, k2, k3, k4: k1 follows ``model.load_mass`` here, a tuning study's
        choice; the default gains are :meth:`default` (k1 fixed in N*s/m), equal to these on
        the default model.  ``coupling`` = (w1, w2, w3) [rad/s] sets the weights
        so that each cross term of the closed loop couples neighbouring errors at that rate:
        c_f = 1/(mL w1^2), c_z = c_f/w2^2, c_1 = c_z (beta_e zeta0)^2 / w3^2, with zeta0 the
        value of zeta (49) at the operating point (default: :func:`operating_point_zeta`).

        The defaults (every rate 150 1/s, couplings 500 rad/s) are the default rig's tuned
        values (docs/design-notes.md); :meth:`BacksteppingTuning.for_model` carries them to
        any rig.
        """
        force_weight, spool_weight, velocity_weight = coupling_weights(model, coupling, zeta)
        return cls(alpha, rates[0] * model.load_mass, rates[1], rates[2], rates[3],
                   force_weight, spool_weight, velocity_weight)


def operating_point_zeta(model):
    """Zeta (49) at mid stroke, spool centred, pressures that hold the load at rest."""
    x = 0.5 * model.cylinder_length
    flow = smooth_flow(model, 0.0, *holding_pressures(model))
    return spool_gain(model, x, flow).value  # (49) with z = 0: zeta = g


def holding_pressures(model, level=0.5):
    """Chamber pressures with PP AP - PR AR = FL, PP at ``level`` of the way from PT to PS.

    Where the balance puts PR outside the guarded span of (27) (``guarded_pressure_span``),
    PR stays at the nearer end of it and PP follows from the balance; a load beyond what the
    cylinder can hold (``ModelParameters.holding_force_range``) gets the guarded pair that
    pushes hardest against it.
    """
    low, high = guarded_pressure_span(model)
    piston_pressure = model.tank_pressure + level * (model.supply_pressure - model.tank_pressure)
    rod_pressure = (piston_pressure * model.piston_area - model.load_force) / model.rod_side_area
    if not low <= rod_pressure <= high:
        rod_pressure = min(max(rod_pressure, low), high)
        piston_pressure = min(max(
            (model.load_force + rod_pressure * model.rod_side_area) / model.piston_area, low),
            high)
    return piston_pressure, rod_pressure


class ModelSignals(NamedTuple):
    """Time derivatives of the model's signals along its vector field (u never enters)."""

    force: tuple  # F, F-dot, F-ddot (11), (38)
    load: tuple  # N, N-dot, N-ddot, N-dddot (10)
    piston: tuple  # x, x-dot, x-ddot, x^(3), x^(4)
    pressure_rates: tuple  # PP-dot, PR-dot (17)-(18)
    pressure_accelerations: tuple  # PP-ddot, PR-ddot (71)-(72)
    chamber: tuple  # H = beta_e (NP/x - NR/(L-x)) and its first two derivatives
    spool_gain: float  # g (32)
    zeta: tuple  # zeta, zeta-dot (49), (76)
    xi: tuple  # xi, xi-dot (50), (77)


@register_jitable
def model_signals(model, state):
    """Evaluate the model's signals and the time derivatives the law needs.

    Parameters
    ----------
    model : ModelParameters
    state : ModelState or sequence of 6 floats
        x [m], x-dot [m/s], PP [Pa], PR [Pa], z [m], z-dot [m/s].
    """
    x, v, piston_pressure, rod_pressure, z, w = state
    mass = model.load_mass
    piston_area, rod_area = model.piston_area, model.rod_side_area
    damping, stiffness = model.load_damping, model.load_stiffness
    flow = smooth_flow(model, z, piston_pressure, rod_pressure)
    gain = spool_gain(model, x, flow)
    leakage = leakage_flows(model, v, piston_pressure, rod_pressure)
    pp_rate, pr_rate = pressure_rates(model, state, flow, leakage)

    force = valve_force(model, piston_pressure, rod_pressure)  # (11)
    force_rate = piston_area * pp_rate - rod_area * pr_rate  # (38)
    load = load_force(model, x, v)  # (10)
    acceleration = (force - load) / mass  # (9)
    load_rate = damping * acceleration + stiffness * v
    jerk = (force_rate - load_rate) / mass

    # (21)-(22) differentiated: displacement and leakage flow rates
    leakage_rates = _leakage_flow_change(model, acceleration, pp_rate, pr_rate)
    pp_accel, pr_accel = _pressure_accelerations(model, state, flow, (pp_rate, pr_rate),
                                                 leakage_rates)
    force_accel = piston_area * pp_accel - rod_area * pr_accel
    load_accel = damping * jerk + stiffness * acceleration
    snap = (force_accel - load_accel) / mass
    load_jerk = damping * snap + stiffness * jerk

    # H: the part of F-dot not driven by the spool, F-dot = H + beta_e g z (38)
    leakage_accels = _leakage_flow_change(model, jerk, pp_accel, pr_accel)
    chamber = _chamber_terms(model, x, v, acceleration, leakage, leakage_rates, leakage_accels)
    zeta, xi = _gain_terms(gain, state, (pp_rate, pr_rate), acceleration, (pp_accel, pr_accel))
    return ModelSignals(
        (force, force_rate, force_accel), (load, load_rate, load_accel, load_jerk),
        (x, v, acceleration, jerk, snap), (pp_rate, pr_rate), (pp_accel, pr_accel),
        chamber, gain.value, zeta, xi)


@register_jitable
def _leakage_flow_change(model, piston_change, piston_pressure_change, rod_pressure_change):
    """Return a time derivative of the chambers' displacement and leakage flows (21)-(22).

    ``piston_change`` is the same derivative of the piston velocity and the two pressure
    changes of the chamber pressures: acceleration and pressure rates give the flows' rates,
    jerk and pressure accelerations their accelerations [m^3/s^2, m^3/s^3].
    """
    internal = model.internal_leakage * (piston_pressure_change - rod_pressure_change)
    external = model.external_leakage
    return (-model.piston_area * piston_change - internal - external * piston_pressure_change,
            model.rod_side_area * piston_change + internal - external * rod_pressure_change)


@register_jitable
def _pressure_accelerations(model, state, flow, pressure_rates, leakage_rates):
    """Return the chamber pressure accelerations (PP-ddot, PR-ddot) [Pa/s^2], (71)-(72)."""
    x, v, _, _, z, w = state
    pp_rate, pr_rate = pressure_rates
    np_rate, nr_rate = leakage_rates
    beta, rod_length = model.bulk_modulus, model.cylinder_length - x
    piston_flow_rate = flow.piston_dz * w + flow.piston_dp * pp_rate
    rod_flow_rate = flow.rod_dz * w + flow.rod_dp * pr_rate
    pp_accel = (beta / (model.piston_area * x)
                * (model.piston_flow_gain * (piston_flow_rate * z + flow.piston * w) + np_rate)
                - pp_rate * v / x)  # (71)
    pr_accel = (beta / (model.rod_side_area * rod_length)
                * (-model.rod_flow_gain * (rod_flow_rate * z + flow.rod * w) + nr_rate)
                + pr_rate * v / rod_length)  # (72)
    return pp_accel, pr_accel


@register_jitable
def _chamber_terms(model, x, v, acceleration, leakage, leakage_rates, leakage_accels):
    """Return H's chamber term and its first two time derivatives, (38)."""
    beta, rod_length = model.bulk_modulus, model.cylinder_length - x
    np_flow, nr_flow = leakage
    np_rate, nr_rate = leakage_rates
    np_accel, nr_accel = leakage_accels
    chamber = beta * (np_flow / x - nr_flow / rod_length)
    chamber_rate = beta * (np_rate / x - np_flow * v / x ** 2
                           - nr_rate / rod_length - nr_flow * v / rod_length ** 2)
    chamber_accel = beta * (
        np_accel / x - 2.0 * np_rate * v / x ** 2 - np_flow * acceleration / x ** 2
        + 2.0 * np_flow * v ** 2 / x ** 3
        - nr_accel / rod_length - 2.0 * nr_rate * v / rod_length ** 2
        - nr_flow * acceleration / rod_length ** 2 - 2.0 * nr_flow * v ** 2 / rod_length ** 3)
    return chamber, chamber_rate, chamber_accel


@register_jitable
def _gain_terms(gain, state, pressure_rates, acceleration, pressure_accels):
    """Return (zeta, zeta-dot) and (xi, xi-dot) of the spool gain g, (49)-(50), (76)-(77)."""
    _, v, _, _, z, w = state
    pp_rate, pr_rate = pressure_rates
    pp_accel, pr_accel = pressure_accels
    # (43), (49)-(50), (76)-(77): g-dot, zeta, xi and their rates; q = (x, z, PP, PR)
    gx, gz, gp, gr = gain.gradient
    # H q-dot = d(grad g)/dt: (78)-(81)
    (hxx, hxz, hxp, hxr), (hzx, hzz, hzp, hzr), (hpx, hpz, hpp, hpr), (hrx, hrz, hrp, hrr) = \
        gain.hessian
    hx = hxx * v + hxz * w + hxp * pp_rate + hxr * pr_rate
    hz = hzx * v + hzz * w + hzp * pp_rate + hzr * pr_rate
    hp = hpx * v + hpz * w + hpp * pp_rate + hpr * pr_rate
    hr = hrx * v + hrz * w + hrp * pp_rate + hrr * pr_rate
    gain_rate = gx * v + gz * w + gp * pp_rate + gr * pr_rate  # (43)
    zeta = gz * z + gain.value  # (49)
    zeta_rate = hz * z + gz * w + gain_rate  # (76)
    xi = gx * v + gp * pp_rate + gr * pr_rate  # (50)
    xi_rate = (hx * v + gx * acceleration + hp * pp_rate + gp * pp_accel
               + hr * pr_rate + gr * pr_accel)  # (77)
    return (zeta, zeta_rate), (xi, xi_rate)


class PistonStep(NamedTuple):
    """Step 1: tracking errors and the desired valve force with its derivatives."""

    error: tuple  # e, e-dot, ..., e^(4) (28)
    filtered_error: tuple  # r, r-dot, r-ddot, r^(3) (29)
    desired_force: tuple  # F_d, F_d-dot, F_d-ddot, F_d^(3) (35), (40), (53), (75)


@register_jitable
def piston_step(model, gains, signals, reference, integral=(0.0, 0.0),
                compensation=(0.0, 0.0, 0.0, 0.0)):
    """Desired valve force (35) and its first three time derivatives (40), (53), (75).

    ``integral`` = (kappa [1/s^2], epsilon [m*s]) augments the first step with integral
    action, r = e-dot + alpha e + kappa epsilon, epsilon-dot = e (the default (0, 0) is the
    paper's r): F_d then carries mL kappa e and its derivatives, and (36) is unchanged.
    ``compensation`` is a known force [N] the load is believed to add beyond N (10), with its
    first three time derivatives; F_d carries it, and (36) gains the error of that belief.
    """
    alpha, mass, k1 = gains.alpha, model.load_mass, gains.k1
    kappa, error_integral = integral
    x_d, x_d_rate, x_d_accel, x_d_jerk, x_d_snap, x_d_crackle = reference  # x_d ... x_d^(5)
    x, v, acceleration, jerk, snap = signals.piston
    load, load_rate, load_accel, load_jerk = signals.load
    e = x_d - x  # (28)
    e_rate = x_d_rate - v
    e_accel = x_d_accel - acceleration
    e_jerk = x_d_jerk - jerk
    e_snap = x_d_snap - snap
    r = e_rate + alpha * e + kappa * error_integral  # (29), with integral action
    r_rate = e_accel + alpha * e_rate + kappa * e
    r_accel = e_jerk + alpha * e_accel + kappa * e_rate
    r_jerk = e_snap + alpha * e_jerk + kappa * e_accel
    extra, extra_rate, extra_accel, extra_jerk = compensation
    force_d = (mass * (x_d_accel + alpha * e_rate + kappa * e) + load + extra
               + k1 * r)  # (35)
    force_d_rate = (mass * (x_d_jerk + alpha * e_accel + kappa * e_rate) + load_rate
                    + extra_rate + k1 * r_rate)  # (40)
    force_d_accel = (mass * (x_d_snap + alpha * e_jerk + kappa * e_accel) + load_accel
                     + extra_accel + k1 * r_accel)  # (53)
    force_d_jerk = (mass * (x_d_crackle + alpha * e_snap + kappa * e_jerk) + load_jerk
                    + extra_jerk + k1 * r_jerk)  # (75)
    return PistonStep((e, e_rate, e_accel, e_jerk, e_snap), (r, r_rate, r_accel, r_jerk),
                      (force_d, force_d_rate, force_d_accel, force_d_jerk))


class ForceStep(NamedTuple):
    """Step 2: force error and the desired spool function with its derivatives."""

    force_error: tuple  # eta_f, eta_f-dot, eta_f-ddot (30)
    desired_spool_function: tuple  # f_d, f_d-dot, f_d-ddot (39), (52), (74)


@register_jitable
def force_step(gains, signals, piston):
    """Desired spool function f_d (39) and its derivatives (52), (74)."""
    k2, force_weight = gains.k2, gains.force_weight
    force_d, force_d_rate, force_d_accel, force_d_jerk = piston.desired_force
    force, force_rate, force_accel = signals.force
    chamber, chamber_rate, chamber_accel = signals.chamber
    r, r_rate, r_accel, _ = piston.filtered_error
    eta_f = force_d - force  # (30)
    eta_f_rate = force_d_rate - force_rate
    eta_f_accel = force_d_accel - force_accel
    f_d = force_d_rate - chamber + k2 * eta_f + r / force_weight  # (39)
    f_d_rate = force_d_accel - chamber_rate + k2 * eta_f_rate + r_rate / force_weight  # (52)
    f_d_accel = force_d_jerk - chamber_accel + k2 * eta_f_accel + r_accel / force_weight  # (74)
    return ForceStep((eta_f, eta_f_rate, eta_f_accel), (f_d, f_d_rate, f_d_accel))


class SpoolStep(NamedTuple):
    """Step 3: spool-function error and the desired spool velocity with its derivative."""

    spool_function_error: tuple  # eta_z, eta_z-dot (31), (42)
    desired_spool_velocity: tuple  # z-dot_d, z-ddot_d (51), (73)


@register_jitable
def spool_step(model, gains, signals, state, force):
    """Desired spool velocity (51) and its time derivative (73)."""
    z, w = state[4], state[5]
    beta = model.bulk_modulus
    (zeta, zeta_rate), (xi, xi_rate) = signals.zeta, signals.xi
    f_d, f_d_rate, f_d_accel = force.desired_spool_function
    eta_f, eta_f_rate, _ = force.force_error
    coupling = gains.force_weight / gains.spool_weight
    eta_z = f_d - beta * signals.spool_gain * z  # (31)
    eta_z_rate = f_d_rate - beta * (xi * z + zeta * w)  # (42), (48)
    numerator = f_d_rate - beta * z * xi + gains.k3 * eta_z + coupling * eta_f
    velocity = numerator / (beta * zeta)  # (51)
    numerator_rate = (f_d_accel - beta * (w * xi + z * xi_rate) + gains.k3 * eta_z_rate
                      + coupling * eta_f_rate)
    acceleration = (numerator_rate - beta * zeta_rate * velocity) / (beta * zeta)  # (73)
    return SpoolStep((eta_z, eta_z_rate), (velocity, acceleration))


class BacksteppingOutput(NamedTuple):
    """The control force and every error signal of the design, for monitoring."""

    force: float  # u [N] (56)
    tracking_error: float  # e [m]
    filtered_error: float  # r [m/s]
    force_error: float  # eta_f [N]
    spool_function_error: float  # eta_z [N/s]
    spool_velocity_error: float  # eta_1 [m/s]
    zeta: float  # (49), must stay positive
    lyapunov: float  # weighted V (60) [J]


def backstepping_law(model, gains, state, reference):
    """Evaluate the backstepping law at a model state and reference sample.

    Parameters
    ----------
    model : ModelParameters
    gains : BacksteppingGains
    state : ModelState
        Must satisfy 0 < x < L and condition (27); otherwise ModelDomainError is raised.
    reference : sequence of 6 floats
        x_d [m] and its first five time derivatives [m/s^k].

    Returns
    -------
    BacksteppingOutput
        ``force`` is the solenoid force u [N] of (56) before any actuator limit.
    """
    check_domain(model, state)
    return evaluate_law(model, gains, state, reference)


@register_jitable
def evaluate_law(model, gains, state, reference, integral=(0.0, 0.0),
                 compensation=(0.0, 0.0, 0.0, 0.0)):
    """:func:`backstepping_law` without the domain check (also takes complex numbers).

    ``integral`` = (kappa, epsilon) adds integral action to the first step and
    ``compensation`` a known load force (:func:`piston_step`); the defaults are the paper's law.
    """
    return law_with_signals(model, gains, state, reference, integral, compensation)[0]


@register_jitable
def law_with_signals(model, gains, state, reference, integral=(0.0, 0.0),
                     compensation=(0.0, 0.0, 0.0, 0.0)):
    """:func:`evaluate_law` and the :class:`ModelSignals` it was computed from."""
    signals = model_signals(model, state)
    piston = piston_step(model, gains, signals, reference, integral, compensation)
    force = force_step(gains, signals, piston)
    spool = spool_step(model, gains, signals, state, force)
    z, w = state[4], state[5]
    velocity_d, acceleration_d = spool.desired_spool_velocity
    eta_1 = velocity_d - w  # (33)
    eta_z = spool.spool_function_error[0]
    zeta = signals.zeta[0]
    u = (model.spool_mass * (acceleration_d
                             + gains.spool_weight / gains.velocity_weight
                             * model.bulk_modulus * zeta * eta_z
                             + gains.k4 * eta_1)
         + spool_spring_force(model, z, w))  # (56)
    r, eta_f = piston.filtered_error[0], force.force_error[0]
    lyapunov = 0.5 * (model.load_mass * r ** 2 + gains.force_weight * eta_f ** 2
                      + gains.spool_weight * eta_z ** 2
                      + gains.velocity_weight * eta_1 ** 2)  # (60), weighted
    return (BacksteppingOutput(u, piston.error[0], r, eta_f, eta_z, eta_1, zeta, lyapunov),
            signals)


def record_type(parameters):
    """Return the numpy record type of a dataclass of numbers: one float a field, by name."""
    return np.dtype([(f.name, np.float64) for f in fields(parameters)])


def record_values(parameters):
    """Return the fields of a dataclass of numbers as floats: a record of record_type's values.

    The compiled functions take these (numba types a float array far faster than a record)
    and read them as the record by name.
    """
    return np.array(astuple(parameters), dtype=np.float64)


MODEL_RECORD = record_type(ModelParameters)
GAINS_RECORD = record_type(BacksteppingGains)


@numba.njit(cache=True, nogil=True)
def _compiled_law(model, gains, state, reference):
    return evaluate_law(model.view(MODEL_RECORD)[0], gains.view(GAINS_RECORD)[0], state,
                        reference)[:]  # a plain tuple: numba boxes it faster


@numba.njit(cache=True, nogil=True)
def _compiled_prediction(model, state, force, horizon):
    return predicted_state(model.view(MODEL_RECORD)[0], state, force, horizon)[:]


@numba.njit(cache=True, nogil=True)
def adapted_record(model, flow_ratio, load_force):
    """Return the model record of ``model``'s values, flow gains times theta-hat, FL-hat."""
    adapted = model.view(MODEL_RECORD).copy()
    adapted[0].piston_flow_gain = adapted[0].piston_flow_gain * flow_ratio
    adapted[0].rod_flow_gain = adapted[0].rod_flow_gain * flow_ratio
    adapted[0].load_force = load_force
    return adapted


@numba.njit(cache=True, nogil=True)
def _compiled_adapted_law(model, gains, state, reference, integral, compensation, flow_ratio,
                          load_force):
    output, signals = law_with_signals(adapted_record(model, flow_ratio, load_force)[0],
                                       gains.view(GAINS_RECORD)[0], state, reference, integral,
                                       compensation)
    return output[:], signals.spool_gain


@numba.njit(cache=True, nogil=True)
def _compiled_within_guarded_domain(model, state):
    return within_guarded_domain(model.view(MODEL_RECORD)[0], state)


def check_compiled(checks, where):
    """Compare compiled functions with their plain forms; recompile each once where they differ.

    numba caches the machine code on disk and keys it on the file of the compiled function
    only: a cache built before an edit of a module it calls would go on running the old code.
    ``checks`` are (what, the numba function, the compiled call, the plain call), each call
    returning a sequence of floats; a RuntimeError names what still differs after recompiling,
    at ``where`` (the inputs, for the message).
    """
    for what, function, compiled, plain in checks:
        expected = plain()
        if not _agrees(compiled(), expected):
            function.recompile()
            again = compiled()
            if not _agrees(again, expected):
                raise RuntimeError(
                    f'compiled by numba, {what} even after recompiling it: {again} against '
                    f'{expected} at {where}')


def _agrees(compiled, expected):
    return all(math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
               for a, b in zip(compiled, expected, strict=True))


class CompiledLaw:
    """:func:`evaluate_law` of ``model`` and ``gains``, compiled: call it with (state, reference).

    The same arithmetic as the plain functions, a few times faster per call (``python -m
    benchmarks speed``); :meth:`predicted_state` the model's prediction, :meth:`adapted` the
    same on the model an extended law adapts (flow gains times theta-hat, FL-hat) and
    :meth:`within_guarded_domain`, compiled too.  Construction compares each with its plain
    function at an operating point (:func:`check_compiled`).
    """

    def __init__(self, model, gains):
        self._model, self._gains = record_values(model), record_values(gains)
        state, reference = operating_point(model)
        # An extended law's memory: integral action, a known force, theta-hat and FL-hat.
        integral, compensation = (1e4, 1e-6), (1.0, 2.0, 3.0, 4.0)
        flow_ratio, load_force = 1.1, 150.0
        adapted = model.with_changes(piston_flow_gain=model.piston_flow_gain * flow_ratio,
                                     rod_flow_gain=model.rod_flow_gain * flow_ratio,
                                     load_force=load_force)
        check_compiled((  # (what, its numba function, the compiled call, the plain call)
            ('the backstepping law differs from evaluate_law', _compiled_law,
             lambda: self(state, reference), lambda: evaluate_law(model, gains, state, reference)),
            ('the prediction differs from predicted_state', _compiled_prediction,
             lambda: self.predicted_state(state, 1.0, 1e-5),
             lambda: predicted_state(model, state, 1.0, 1e-5)),
            ('the adapted law differs from law_with_signals', _compiled_adapted_law,
             lambda: self.adapted(state, reference, integral, compensation, flow_ratio,
                                  load_force)[0],
             lambda: law_with_signals(adapted, gains, state, reference, integral,
                                      compensation)[0]),
            ('the domain test differs from within_guarded_domain',
             _compiled_within_guarded_domain,
             lambda: (float(self.within_guarded_domain(state)),
                      float(self.within_guarded_domain(state._replace(rod_pressure=0.0)))),
             lambda: (float(within_guarded_domain(model, state)),
                      float(within_guarded_domain(model, state._replace(rod_pressure=0.0)))))),
            state)

    def predicted_state(self, state, force, horizon):
        """Return :func:`~hydro_backstepping.core.model.predicted_state` on the model."""
        return ModelState(*_compiled_prediction(self._model, tuple(state), force, horizon))

    def __call__(self, state, reference):
        """Return the BacksteppingOutput at ``state`` and ``reference`` (no domain check)."""
        return BacksteppingOutput(*_compiled_law(self._model, self._gains, tuple(state),
                                                 reference))

    def adapted(self, state, reference, integral, compensation, flow_ratio, load_force):
        """Return (BacksteppingOutput, g) of :func:`law_with_signals` on the adapted model.

        The model's flow gains times ``flow_ratio`` (theta-hat) and its load force
        ``load_force`` (FL-hat) [N]; ``integral`` and ``compensation`` as for
        :func:`piston_step`.
        """
        output, gain = _compiled_adapted_law(self._model, self._gains, tuple(state), reference,
                                             integral, compensation, flow_ratio, load_force)
        return BacksteppingOutput(*output), gain

    def within_guarded_domain(self, state):
        """Return :func:`~hydro_backstepping.core.model.within_guarded_domain` on the model."""
        return _compiled_within_guarded_domain(self._model, tuple(state))


def operating_point(model):
    """Return a state and a reference sample at mid stroke where every compiled form is checked.

    Moving, holding pressures, the spool slightly open, the reference a millimetre ahead.
    """
    x = 0.5 * model.cylinder_length
    state = ModelState(x, 0.01, *holding_pressures(model), 1e-5, 1e-3)
    return state, (x + 1e-3, 0.02, 0.1, 1.0, 10.0, 100.0)
