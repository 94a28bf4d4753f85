"""The controller's model of the valve and cylinder: the smooth flow approximation.

The true metering-edge flows (14)-(15) switch between supply and tank at z = 0, which integrator
backstepping cannot differentiate.  The paper replaces the square roots by the smooth blends
(19)-(20) and writes the chambers as (17)-(18).  This module holds that model, its vector field
(the one the plant integrates in *matched* mode) and the spool-to-force gain ``g`` (32) with
the partial derivatives the control law needs (44)-(47), plus their second derivatives, which
the appendix (76)-(81) expands by hand and which appear here as a Hessian.

All functions take plain floats and use only arithmetic, ``sqrt`` and ``exp`` looked up in this
module, so the same code evaluates on complex numbers for complex-step checks of every
derivative.  Those the law needs are also ``register_jitable``: called from Python they are
these plain functions, and numba compiles them into the compiled law
(:class:`hydro_backstepping.core.backstepping.CompiledLaw`).
"""

from math import ceil, exp, isfinite, sqrt
from typing import NamedTuple

from numba.extending import register_jitable

PRESSURE_GUARD = 0.01  # fraction of PS - PT kept between a guarded pressure and PT or PS


PREDICTION_STEP = 2.5e-4  # [s] longest midpoint step of predicted_state

class ModelDomainError(ValueError):
    """A state outside the model's domain: x not in (0, L) or a pressure not in (PT, PS)."""


class ModelState(NamedTuple):
    """State of the paper's model (SI): positions, velocities and chamber pressures."""

    piston_position: float  # x [m]
    piston_velocity: float  # x-dot [m/s]
    piston_pressure: float  # PP [Pa]
    rod_pressure: float  # PR [Pa]
    spool_position: float  # z [m]
    spool_velocity: float  # z-dot [m/s]


def check_domain(model, state):
    """Raise :class:`ModelDomainError` unless the state lies where the model is defined.

    The model needs 0 < x < L (Remark 3, eq. 16) and PT < PP, PR < PS (27), and finite values.
    """
    x, velocity, piston_pressure, rod_pressure, spool, spool_velocity = state
    if not (isfinite(x) and isfinite(velocity) and isfinite(piston_pressure)
            and isfinite(rod_pressure) and isfinite(spool) and isfinite(spool_velocity)):
        raise ModelDomainError(f'non-finite state {tuple(state)}')
    if not 0.0 < x < model.cylinder_length:
        raise ModelDomainError(
            f'piston position {x:.6g} m is outside (0, {model.cylinder_length:g}) m (16)')
    for name, pressure in (('piston', piston_pressure), ('rod', rod_pressure)):
        if not model.tank_pressure < pressure < model.supply_pressure:
            raise ModelDomainError(
                f'{name} pressure {pressure:.6g} Pa is outside (PT, PS) = '
                f'({model.tank_pressure:g}, {model.supply_pressure:g}) Pa, condition (27)')


@register_jitable
def guarded_pressure_span(model):
    """Return (PT + d, PS - d) [Pa], d = PRESSURE_GUARD (PS - PT): (27) with a margin."""
    guard = PRESSURE_GUARD * (model.supply_pressure - model.tank_pressure)
    return model.tank_pressure + guard, model.supply_pressure - guard


@register_jitable
def within_guarded_domain(model, state):
    """Whether ``state`` is finite, 0 < x < L (16) and both pressures in the guarded span (27).

    The span is :func:`guarded_pressure_span`, inside (PT, PS): where this holds,
    :func:`check_domain` passes too.
    """
    x, velocity, piston_pressure, rod_pressure, spool, spool_velocity = state
    low, high = guarded_pressure_span(model)
    return (isfinite(velocity) and isfinite(spool) and isfinite(spool_velocity)
            and 0.0 < x < model.cylinder_length and low <= piston_pressure <= high
            and low <= rod_pressure <= high)


@register_jitable
def _logistic(model, spool_position):
    """Return sigma = e^{gz} / (e^{gz} + 1), evaluated without overflow."""
    argument = model.flow_smoothing * spool_position
    if argument.real >= 0.0:
        return 1.0 / (1.0 + exp(-argument))
    growth = exp(argument)
    return growth / (1.0 + growth)


class SmoothFlow(NamedTuple):
    """Smooth flow functions (19)-(20) and their partial derivatives in z and pressure."""

    piston: float  # fsP (19)
    rod: float  # fsR (20)
    piston_dz: float
    rod_dz: float
    piston_dp: float  # d fsP / d PP
    rod_dp: float  # d fsR / d PR
    piston_dzz: float
    rod_dzz: float
    piston_dzp: float
    rod_dzp: float
    piston_dpp: float
    rod_dpp: float


@register_jitable
def smooth_flow(model, spool_position, piston_pressure, rod_pressure):
    """Evaluate fsP, fsR of eqs. (19)-(26) and their first and second partial derivatives.

    With sigma = e^{gz}/(e^{gz}+1), (19) reads fsP = b0 + b1 sigma - (1 - sigma): a blend of
    sqrt(PP - PT) (z -> -inf) and sqrt(PS - PP) (z -> +inf); (20) blends sqrt(PR - PT)
    (z -> +inf) and sqrt(PS - PR) (z -> -inf).  The caller guarantees condition (27).
    """
    supply, tank, gamma = model.supply_pressure, model.tank_pressure, model.flow_smoothing
    piston_to_tank = sqrt(piston_pressure - tank)
    supply_to_piston = sqrt(supply - piston_pressure)
    rod_to_tank = sqrt(rod_pressure - tank)
    supply_to_rod = sqrt(supply - rod_pressure)
    beta0 = 1.0 + piston_to_tank  # (23)
    beta1 = supply_to_piston - piston_to_tank - 1.0  # (24)
    beta2 = 1.0 + rod_to_tank  # (25)
    beta3 = supply_to_rod - rod_to_tank - 1.0  # (26)
    sigma = _logistic(model, spool_position)
    sigma_rod = 1.0 - sigma  # e^{-gz} / (e^{-gz} + 1)
    piston = beta0 + beta1 * sigma - (1.0 - sigma)  # (19)
    rod = beta2 + beta3 * sigma_rod - (1.0 - sigma_rod)  # (20)

    slope = gamma * sigma * sigma_rod  # d sigma / dz
    curvature = gamma * slope * (1.0 - 2.0 * sigma)  # d2 sigma / dz2
    # d/dp of sqrt(p - PT) and sqrt(PS - p), and their second derivatives
    d_piston_to_tank, d_supply_to_piston = 0.5 / piston_to_tank, -0.5 / supply_to_piston
    d_rod_to_tank, d_supply_to_rod = 0.5 / rod_to_tank, -0.5 / supply_to_rod
    dd_piston_to_tank = -0.25 / piston_to_tank ** 3
    dd_supply_to_piston = -0.25 / supply_to_piston ** 3
    dd_rod_to_tank = -0.25 / rod_to_tank ** 3
    dd_supply_to_rod = -0.25 / supply_to_rod ** 3
    return SmoothFlow(
        piston, rod,  # (19), (20)
        (beta1 + 1.0) * slope, -(beta3 + 1.0) * slope,  # d/dz
        d_piston_to_tank * (1.0 - sigma) + d_supply_to_piston * sigma,  # d fsP / d PP
        d_rod_to_tank * sigma + d_supply_to_rod * sigma_rod,  # d fsR / d PR
        (beta1 + 1.0) * curvature, -(beta3 + 1.0) * curvature,  # d2/dz2
        (d_supply_to_piston - d_piston_to_tank) * slope,  # d2 fsP / dz dPP
        -(d_supply_to_rod - d_rod_to_tank) * slope,  # d2 fsR / dz dPR
        dd_piston_to_tank * (1.0 - sigma) + dd_supply_to_piston * sigma,  # d2 fsP / d PP2
        dd_rod_to_tank * sigma + dd_supply_to_rod * sigma_rod)  # d2 fsR / d PR2


@register_jitable
def leakage_flows(model, piston_velocity, piston_pressure, rod_pressure):
    """Return NP, NR of eqs. (21)-(22) [m^3/s]: displacement and leakage flows."""
    internal = model.internal_leakage * (piston_pressure - rod_pressure)
    piston_side = (-model.piston_area * piston_velocity - internal
                   - model.external_leakage * piston_pressure)  # (21)
    rod_side = (model.rod_side_area * piston_velocity + internal
                - model.external_leakage * rod_pressure)  # (22)
    return piston_side, rod_side


@register_jitable
def pressure_rates(model, state, flow=None, leakage=None):
    """Return dPP/dt, dPR/dt of the smooth model, eqs. (17)-(18) [Pa/s].

    ``flow`` (SmoothFlow) and ``leakage`` (NP, NR) are computed from ``state`` unless given.
    """
    x, v, piston_pressure, rod_pressure, z, _ = state
    if flow is None:
        flow = smooth_flow(model, z, piston_pressure, rod_pressure)
    np_flow, nr_flow = leakage or leakage_flows(model, v, piston_pressure, rod_pressure)
    piston_rate = (model.bulk_modulus / (model.piston_area * x)
                   * (model.piston_flow_gain * flow.piston * z + np_flow))  # (17)
    rod_rate = (model.bulk_modulus / (model.rod_side_area * (model.cylinder_length - x))
                * (-model.rod_flow_gain * flow.rod * z + nr_flow))  # (18)
    return piston_rate, rod_rate


@register_jitable
def valve_force(model, piston_pressure, rod_pressure):
    """Return F = PP AP - PR AR, eq. (11) [N]."""
    return piston_pressure * model.piston_area - rod_pressure * model.rod_side_area


@register_jitable
def load_force(model, piston_position, piston_velocity):
    """Return N = bL x-dot + kL x + FL, eq. (10) [N]."""
    return (model.load_damping * piston_velocity + model.load_stiffness * piston_position
            + model.load_force)


@register_jitable
def spool_spring_force(model, spool_position, spool_velocity):
    """Return Ns = bs z-dot + ks z, eq. (6) [N]."""
    return model.spool_damping * spool_velocity + model.spool_stiffness * spool_position


@register_jitable
def model_vector_field(model, state, force):
    """Time derivative of the model state under solenoid force ``force`` [N].

    Eqs. (9) piston, (17)-(18) chambers with the smooth flows, (5) spool.
    """
    x, v, piston_pressure, rod_pressure, z, w = state
    piston_rate, rod_rate = pressure_rates(model, state)
    acceleration = (valve_force(model, piston_pressure, rod_pressure)
                    - load_force(model, x, v)) / model.load_mass  # (9)
    spool_acceleration = (force - spool_spring_force(model, z, w)) / model.spool_mass  # (5)
    return (v, acceleration, piston_rate, rod_rate, w, spool_acceleration)


@register_jitable
def predicted_state(model, state, spool_force, horizon):
    """Carry a model state over ``horizon`` [s] along the model's vector field.

    Midpoint steps of at most ``PREDICTION_STEP``, the solenoid force ``spool_force`` [N]
    held; ``model`` may be any view of the model (an adapted one).  Returns a ModelState.
    """
    steps = max(1, ceil(horizon / PREDICTION_STEP - 1e-9))
    step = horizon / steps
    half = 0.5 * step
    x, v, piston_pressure, rod_pressure, z, w = state
    for _ in range(steps):
        rate = model_vector_field(model, (x, v, piston_pressure, rod_pressure, z, w),
                                  spool_force)
        rate = model_vector_field(
            model, (x + half * rate[0], v + half * rate[1], piston_pressure + half * rate[2],
                    rod_pressure + half * rate[3], z + half * rate[4], w + half * rate[5]),
            spool_force)
        x, v = x + step * rate[0], v + step * rate[1]
        piston_pressure = piston_pressure + step * rate[2]
        rod_pressure = rod_pressure + step * rate[3]
        z, w = z + step * rate[4], w + step * rate[5]
    return ModelState(x, v, piston_pressure, rod_pressure, z, w)


class SpoolGain(NamedTuple):
    """g of eq. (32), its gradient (44)-(47) and Hessian over q = (x, z, PP, PR)."""

    value: float
    gradient: tuple
    hessian: tuple  # 4 x 4, rows and columns in the order (x, z, PP, PR)


@register_jitable
def spool_gain(model, piston_position, flow):
    """Evaluate g = kP fsP / x + kR fsR / (L - x), eq. (32), with its derivatives.

    The gradient is (44)-(47); the Hessian carries what the appendix writes out as the time
    derivatives (78)-(81) of the gradient: d(grad g)/dt = H q-dot.
    """
    kp, kr = model.piston_flow_gain, model.rod_flow_gain
    x = piston_position
    rod_length = model.cylinder_length - x
    (piston, rod, piston_dz, rod_dz, piston_dp, rod_dp, piston_dzz, rod_dzz, piston_dzp, rod_dzp,
     piston_dpp, rod_dpp) = flow
    value = kp * piston / x + kr * rod / rod_length  # (32)
    g_x = -kp * piston / x ** 2 + kr * rod / rod_length ** 2  # (44)
    g_z = kp * piston_dz / x + kr * rod_dz / rod_length  # (45)
    g_pp = kp * piston_dp / x  # (46)
    g_pr = kr * rod_dp / rod_length  # (47)
    g_xx = 2.0 * kp * piston / x ** 3 + 2.0 * kr * rod / rod_length ** 3
    g_xz = -kp * piston_dz / x ** 2 + kr * rod_dz / rod_length ** 2
    g_xp = -kp * piston_dp / x ** 2
    g_xr = kr * rod_dp / rod_length ** 2
    g_zz = kp * piston_dzz / x + kr * rod_dzz / rod_length
    g_zp = kp * piston_dzp / x
    g_zr = kr * rod_dzp / rod_length
    g_pp2 = kp * piston_dpp / x
    g_rr2 = kr * rod_dpp / rod_length
    hessian = ((g_xx, g_xz, g_xp, g_xr),
               (g_xz, g_zz, g_zp, g_zr),
               (g_xp, g_zp, g_pp2, 0.0),
               (g_xr, g_zr, 0.0, g_rr2))
    return SpoolGain(value, (g_x, g_z, g_pp, g_pr), hessian)
