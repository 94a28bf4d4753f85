"""The true valve, cylinder and load of the paper's Section 2: the simulated hardware.

Unlike the controller's model (:mod:`hydro_backstepping.core.model`) the plant keeps what the
smooth approximation leaves out:

- Solenoid, eqs. (1)-(3) as a current-controlled proportional solenoid does them: the force
  command u asks for the current u/K_i, an inner current loop follows it with a first-order
  lag of time constant tau, and the armature pushes K_i i, limited to +-F_max.  The lag is
  linear with the command held over a step, so it is integrated exactly.
- Spool, eqs. (4)-(6): ms z'' = F_g - bs z' - ks z + F_flow, with the flow force of eq. (7)
  optional (steady jet term and transient damping-length term; the term in d(dp)/dt is
  neglected, as Merritt does) and stops at +-z_max.
- Cylinder, eq. (8): mL x'' = PP AP - PR AR - bL x' - kL x - FL - F_fr + F_stop, with end stops at
  the stroke limits of Remark 3.  Spool and end stops are stiff springs with a damper that
  grows linearly over the first ``stop_transition_depth`` (so the force is continuous at
  contact) and that push only, never pull.  The oil column of the dead length
  stays in each chamber (V_P = AP x, V_R = AR (L - x)); the volumes are floored at half the
  dead length, which the end stops never let the piston reach, so (12)-(13) are never singular.
- Chambers, eqs. (12)-(13), with the true orifice flows (14)-(15) written as
  Q = k z sign(dp) sqrt|dp| so that flow reverses when a chamber is above supply or below
  tank.  The square root has an infinite slope at dp = 0 (a stiff mode near the end stops and
  whenever PP -> PS); below ``laminar_pressure_drop`` it blends into laminar flow as in
  Simscape's orifice, Q = k z dp / (dp^2 + dp_lam^2)^(1/4), whose slope at 0 is k z / sqrt(dp_lam).
  A chamber cannot fall below the cavitation pressure: the oil releases its air and boils there.
- What only the plant knows (:class:`PlantTruth`): its flow gains, bulk modulus, load mass,
  damping and force and its leakages may differ from the shared model by factors, and the
  piston may carry friction (:class:`PistonFriction`: viscous, Coulomb and Stribeck, smooth
  through zero velocity).  Both are off by default: the plant is then the shared model.

Integration: classic Runge-Kutta 4 at a fixed step, compiled with numba over a packed
parameter vector.  With the defaults the fastest modes are the laminar orifice at the dead
volume (|lambda| = beta_e kR z_max / (AR dead sqrt(dp_lam)) = 4.1e4 1/s), the spool stop
(1.4e4 rad/s), the piston end stop (7.1e3 rad/s), the hydraulic mode (830-1570 rad/s over the
stroke) and the spool (630 rad/s).  RK4 is stable for |lambda| h < 2.78 on the real axis and
2.83 on the imaginary one; the default step of 20 us keeps |lambda| h <= 0.83 for all of them,
so the fast modes are resolved, not just damped.  Where the vector field has a kink (contact
with a stop, z = 0 where the metering edges switch, the cavitation floor) RK4 drops to low
order for the one step that crosses it; such a step is redone in 16 sub-steps.  Its accuracy
against a Radau solution, and its cost, are in docs/nodes.md ("Simulated hardware").

A *matched* plant is exactly the controller's model instead: it integrates
:func:`hydro_backstepping.core.model.model_vector_field` (smooth flows (17)-(26), V_P = AP x,
no stops, no current lag, u applied directly) with RK4 in plain Python.
"""

from dataclasses import dataclass, fields
from enum import IntEnum
import math
from typing import NamedTuple

import numba
import numpy as np

from hydro_backstepping.core.model import ModelDomainError, model_vector_field
from hydro_backstepping.core.specs import check_ranges, spec


@dataclass(frozen=True)
class PlantOptions:
    """How the simulated hardware departs from the controller's model, and how it integrates."""

    matched: bool = spec(
        False, '', None, None,
        'Integrate the controller model exactly (smooth flows, no lag, no stops).')
    current_time_constant: float = spec(
        2.0e-4, 's', 0.0, 0.1,
        'tau of the first-order current loop of the solenoid driver; 0 means no lag.')
    integration_step: float = spec(
        2.0e-5, 's', 1.0e-7, 1.0e-4,
        'Largest RK4 step of the true plant; 20 us resolves every mode (see module notes).')
    matched_integration_step: float = spec(
        1.0e-4, 's', 1.0e-7, 1.0e-3,
        'Largest RK4 step in matched mode, whose fastest mode is the hydraulic one.')
    laminar_pressure_drop: float = spec(
        5.0e4, 'Pa', 1.0e2, 1.0e6,
        'dp_lam: below it the orifice flow turns laminar, which bounds the orifice stiffness.')
    cavitation_pressure: float = spec(
        -1.0e5, 'Pa', -1.0e5, 0.0,
        'Gauge pressure a chamber cannot fall below (vapour pressure, about absolute zero).')
    end_stop_stiffness: float = spec(
        1.0e9, 'N/m', 1.0e5, 1.0e10,
        'Piston end stops at the stroke limits: 8 um deep at full supply on the piston.')
    end_stop_damping: float = spec(
        2.0e5, 'N*s/m', 0.0, 1.0e8,
        'Full damping of the end stops: damping ratio 0.7 with the default load mass.')
    spool_stop_stiffness: float = spec(
        1.0e7, 'N/m', 1.0e3, 1.0e9,
        'Spool stops at +-z_max: 4 um deep at full solenoid force.')
    spool_stop_damping: float = spec(
        1.0e3, 'N*s/m', 0.0, 1.0e6,
        'Full damping of the spool stops: damping ratio 0.7 with the default spool mass.')
    stop_transition_depth: float = spec(
        1.0e-5, 'm', 1.0e-9, 1.0e-3,
        'Depth over which the damping of the spool and end stops grows to its full value.')
    flow_force: bool = spec(
        False, '', None, None,
        'Add the flow force of eq. (7) on the spool.')
    fluid_density: float = spec(
        870.0, 'kg/m^3', 500.0, 2000.0,
        'rho of eq. (7): mineral oil.')
    jet_angle: float = spec(
        69.0, 'deg', 0.0, 90.0,
        'phi of eq. (7): the jet angle of a sharp-edged spool port.')
    damping_length: float = spec(
        5.0e-3, 'm', -0.1, 0.1,
        'l of eq. (7): axial distance between inflow and outflow; positive damps the spool.')

    def __post_init__(self):
        """Reject values outside their ranges."""
        check_ranges(self)


@dataclass(frozen=True)
class PlantTruth:
    """How the true plant departs from the shared model: one factor per parameter.

    The controller knows only the shared model (the YAML ``/**`` section); the plant multiplies
    these of its parameters by the factors below.  All factors one (the default) is a plant
    whose valve, cylinder and load are the model's.
    """

    piston_flow_gain: float = spec(
        1.0, '', 0.1, 10.0, 'True kP over the model kP (piston-side metering edges).')
    rod_flow_gain: float = spec(
        1.0, '', 0.1, 10.0, 'True kR over the model kR (rod-side metering edges).')
    bulk_modulus: float = spec(
        1.0, '', 0.1, 10.0, 'True beta_e over the model beta_e (entrained air, hoses).')
    load_mass: float = spec(
        1.0, '', 0.1, 10.0, 'True mL over the model mL.')
    load_damping: float = spec(
        1.0, '', 0.0, 10.0, 'True bL over the model bL.')
    load_force: float = spec(
        1.0, '', -10.0, 10.0, 'True FL over the model FL (negative: the load pulls).')
    internal_leakage: float = spec(
        1.0, '', 0.0, 1.0e3, 'True Cip over the model Cip (a worn piston seal leaks more).')
    external_leakage: float = spec(
        1.0, '', 0.0, 1.0e3, 'True Cep over the model Cep.')

    def __post_init__(self):
        """Reject values outside their ranges."""
        check_ranges(self)

    def apply(self, model):
        """Return the true plant's parameters: ``model`` with each factor applied.

        Parameters
        ----------
        model : ModelParameters
            The shared model, as the controller knows it.

        Returns
        -------
        ModelParameters
            Validated, so a factor that takes a parameter out of its range is an error.
        """
        return model.with_changes(**{f.name: getattr(model, f.name) * getattr(self, f.name)
                                     for f in fields(self)})


@dataclass(frozen=True)
class PistonFriction:
    """Friction of the piston and rod seals beyond the model's viscous bL, off by default.

    F_fr(v) = b_v v + (F_C + (F_S - F_C) exp(-(v / v_S)^2)) tanh(v / v_t): viscous, Coulomb
    F_C and the Stribeck peak towards the breakaway force F_S at low speed, smooth through
    v = 0 over the smoothing velocity v_t (a stick-slip model would need a switching state).
    Sliding fast (|v| >> v_S, v_t) it is F_C sign(v) + b_v v; at v = 0 it is 0, and a net
    force F below F_C moves the piston at the creep speed v_t artanh(F / F_C) (v_t << v_S).
    """

    viscous: float = spec(
        0.0, 'N*s/m', 0.0, 1.0e6, 'b_v: viscous friction beyond the model bL.')
    coulomb: float = spec(
        0.0, 'N', 0.0, 1.0e5, 'F_C: sliding (Coulomb) friction of the seals; 0: none.')
    breakaway: float = spec(
        0.0, 'N', 0.0, 1.0e5,
        'F_S: peak friction near rest (Stribeck); 0 or at least coulomb; 0: no peak.')
    stribeck_velocity: float = spec(
        1.0e-2, 'm/s', 1.0e-5, 1.0, 'v_S: speed over which friction falls from F_S to F_C.')
    smoothing_velocity: float = spec(
        1.0e-3, 'm/s', 1.0e-4, 0.1,
        'v_t: friction builds up over this speed through zero; the RK4 step needs '
        'F_S / (v_t mL) < 1e5 1/s.')

    def __post_init__(self):
        """Reject values outside their ranges and a breakaway force below the Coulomb one."""
        check_ranges(self)
        if self.breakaway != 0.0 and self.breakaway < self.coulomb:
            raise ValueError(f'breakaway ({self.breakaway:g} N) must be 0 (no Stribeck peak) '
                             f'or at least coulomb ({self.coulomb:g} N)')

    @property
    def stribeck_excess(self):
        """F_S - F_C [N], the height of the Stribeck peak (0 without one)."""
        return max(0.0, self.breakaway - self.coulomb) if self.breakaway else 0.0

    def force(self, velocity):
        """Return F_fr [N] at piston velocity ``velocity`` [m/s], opposing the motion."""
        return _friction(velocity, self.viscous, self.coulomb, self.stribeck_excess,
                         self.stribeck_velocity, self.smoothing_velocity)


class PlantState(NamedTuple):
    """State of the true plant (SI units)."""

    piston_position: float  # x [m]
    piston_velocity: float  # x-dot [m/s]
    piston_pressure: float  # PP [Pa]
    rod_pressure: float  # PR [Pa]
    spool_position: float  # z [m]
    spool_velocity: float  # z-dot [m/s]
    coil_current: float  # i [A]

    @classmethod
    def at_rest(cls, model, piston_position=None):
        """Return the piston at rest, valve centred, with chamber pressures that hold the load.

        The pressure level of a single-rod cylinder is not fixed by the force balance alone.
        These are the pressures the chambers settle to while the piston creeps out with the
        valve opened a crack: Q_P = AP x' and Q_R = AR x' through (14)-(15) give
        (PS - PP) / (PR - PT) = (kR AP / (kP AR))^2, and (8) at rest gives
        PP AP - PR AR = FL + kL x.  With the defaults PP = 2.699 MPa, PR = 3.054 MPa.  A load
        beyond ``model.holding_force_range`` cannot be at rest: the chambers then start at the
        pressures that push hardest against it (PS and PT) and the load drives the piston to an
        end stop (see ``ModelParameters.unholdable_load``).

        Parameters
        ----------
        model : ModelParameters
        piston_position : float, optional
            x [m]; mid stroke if not given.

        Returns
        -------
        PlantState

        Raises
        ------
        ValueError
            If the position is outside the stroke.
        """
        low, high = model.stroke_limits
        x = 0.5 * (low + high) if piston_position is None else piston_position
        if not low <= x <= high:
            raise ValueError(f'initial piston position {x!r} m is outside the stroke '
                             f'[{low:g}, {high:g}] m')
        ratio = (model.rod_flow_gain * model.piston_area
                 / (model.piston_flow_gain * model.rod_side_area)) ** 2
        held = model.load_force + model.load_stiffness * x  # (8) at rest
        rod_pressure = ((model.supply_pressure - held / model.piston_area
                         + ratio * model.tank_pressure)
                        / (ratio + model.rod_side_area / model.piston_area))
        piston_pressure = (held + rod_pressure * model.rod_side_area) / model.piston_area
        low, high = model.holding_force_range
        if held > high:
            piston_pressure, rod_pressure = model.supply_pressure, model.tank_pressure
        elif held < low:
            piston_pressure, rod_pressure = model.tank_pressure, model.supply_pressure
        return cls(x, 0.0, piston_pressure, rod_pressure, 0.0, 0.0, 0.0)


class _Packed(IntEnum):
    """Positions in the packed parameter vector read by the compiled right-hand side."""

    SPOOL_MASS = 0
    SPOOL_STIFFNESS = 1
    SPOOL_DAMPING = 2
    SPOOL_TRAVEL_LIMIT = 3
    FORCE_LIMIT = 4
    FORCE_CONSTANT = 5
    PISTON_FLOW_GAIN = 6
    ROD_FLOW_GAIN = 7
    PISTON_AREA = 8
    ROD_SIDE_AREA = 9
    CYLINDER_LENGTH = 10
    STROKE_LOW = 11
    STROKE_HIGH = 12
    LOAD_MASS = 13
    LOAD_DAMPING = 14
    LOAD_STIFFNESS = 15
    LOAD_FORCE = 16
    BULK_MODULUS = 17
    INTERNAL_LEAKAGE = 18
    EXTERNAL_LEAKAGE = 19
    SUPPLY_PRESSURE = 20
    TANK_PRESSURE = 21
    CURRENT_TIME_CONSTANT = 22
    LAMINAR_PRESSURE_DROP = 23
    CAVITATION_PRESSURE = 24
    END_STOP_STIFFNESS = 25
    END_STOP_DAMPING = 26
    SPOOL_STOP_STIFFNESS = 27
    SPOOL_STOP_DAMPING = 28
    JET_FORCE_GAIN = 29
    FLOW_DAMPING_GAIN = 30
    MINIMUM_CHAMBER_LENGTH = 31
    STOP_TRANSITION = 32
    FRICTION_VISCOUS = 33
    FRICTION_COULOMB = 34
    FRICTION_STRIBECK_EXCESS = 35
    FRICTION_STRIBECK_VELOCITY = 36
    FRICTION_SMOOTHING_VELOCITY = 37


def pack_parameters(model, options, friction=None):
    """Return the float64 vector the compiled right-hand side reads, from model and options.

    Parameters
    ----------
    model : ModelParameters
        The true plant's parameters (``PlantTruth.apply`` of the shared model).
    options : PlantOptions
    friction : PistonFriction, optional
        None: no friction beyond bL.

    Returns
    -------
    numpy.ndarray
        Indexed by ``_Packed``.
    """
    friction = PistonFriction() if friction is None else friction
    values = {**_model_values(model), **_option_values(options),
              **_friction_values(friction)}
    packed = np.empty(len(_Packed))
    for index, value in values.items():
        packed[index] = value
    return packed


def _model_values(model):
    """Return ``{_Packed index: value}`` of the model's parameters (ModelParameters)."""
    low, high = model.stroke_limits
    return {
        _Packed.SPOOL_MASS: model.spool_mass,
        _Packed.SPOOL_STIFFNESS: model.spool_stiffness,
        _Packed.SPOOL_DAMPING: model.spool_damping,
        _Packed.SPOOL_TRAVEL_LIMIT: model.spool_travel_limit,
        _Packed.FORCE_LIMIT: model.solenoid_force_limit,
        _Packed.FORCE_CONSTANT: model.solenoid_force_constant,
        _Packed.PISTON_FLOW_GAIN: model.piston_flow_gain,
        _Packed.ROD_FLOW_GAIN: model.rod_flow_gain,
        _Packed.PISTON_AREA: model.piston_area,
        _Packed.ROD_SIDE_AREA: model.rod_side_area,
        _Packed.CYLINDER_LENGTH: model.cylinder_length,
        _Packed.STROKE_LOW: low,
        _Packed.STROKE_HIGH: high,
        _Packed.LOAD_MASS: model.load_mass,
        _Packed.LOAD_DAMPING: model.load_damping,
        _Packed.LOAD_STIFFNESS: model.load_stiffness,
        _Packed.LOAD_FORCE: model.load_force,
        _Packed.BULK_MODULUS: model.bulk_modulus,
        _Packed.INTERNAL_LEAKAGE: model.internal_leakage,
        _Packed.EXTERNAL_LEAKAGE: model.external_leakage,
        _Packed.SUPPLY_PRESSURE: model.supply_pressure,
        _Packed.TANK_PRESSURE: model.tank_pressure,
        _Packed.MINIMUM_CHAMBER_LENGTH: 0.5 * model.dead_length,
    }


def _option_values(options):
    """Return ``{_Packed index: value}`` of the plant's options (PlantOptions)."""
    # kP = Cd w sqrt(2 / rho), so Cd w = kP sqrt(rho / 2) per metering edge, eq. (7).
    orifice_width = math.sqrt(0.5 * options.fluid_density) if options.flow_force else 0.0
    return {
        _Packed.CURRENT_TIME_CONSTANT: options.current_time_constant,
        _Packed.LAMINAR_PRESSURE_DROP: options.laminar_pressure_drop,
        _Packed.CAVITATION_PRESSURE: options.cavitation_pressure,
        _Packed.END_STOP_STIFFNESS: options.end_stop_stiffness,
        _Packed.END_STOP_DAMPING: options.end_stop_damping,
        _Packed.SPOOL_STOP_STIFFNESS: options.spool_stop_stiffness,
        _Packed.SPOOL_STOP_DAMPING: options.spool_stop_damping,
        # (7) steady term 2 Cd w z dp cos(phi) and transient term Cd w l sqrt(2 rho dp) z-dot
        _Packed.JET_FORCE_GAIN: 2.0 * orifice_width * math.cos(math.radians(options.jet_angle)),
        _Packed.FLOW_DAMPING_GAIN: (orifice_width * options.damping_length
                                    * math.sqrt(2.0 * options.fluid_density)),
        _Packed.STOP_TRANSITION: options.stop_transition_depth,
    }


def _friction_values(friction):
    """Return ``{_Packed index: value}`` of the piston friction (PistonFriction)."""
    return {
        _Packed.FRICTION_VISCOUS: friction.viscous,
        _Packed.FRICTION_COULOMB: friction.coulomb,
        _Packed.FRICTION_STRIBECK_EXCESS: friction.stribeck_excess,
        _Packed.FRICTION_STRIBECK_VELOCITY: friction.stribeck_velocity,
        _Packed.FRICTION_SMOOTHING_VELOCITY: friction.smoothing_velocity,
    }


_jit = numba.njit(cache=True, nogil=True)


@_jit
def _friction(velocity, viscous, coulomb, stribeck_excess, stribeck_velocity, smoothing):
    """Return the seal friction F_fr [N] of :class:`PistonFriction` at piston velocity [m/s]."""
    if coulomb == 0.0 and stribeck_excess == 0.0:
        return viscous * velocity  # no exp and tanh in every stage of the default plant
    stribeck = stribeck_excess * math.exp(-(velocity / stribeck_velocity) ** 2)
    return viscous * velocity + (coulomb + stribeck) * math.tanh(velocity / smoothing)


@_jit
def _signed_root(pressure_drop, laminar_drop):
    """Return sign(dp) sqrt|dp| [Pa^0.5], blended into dp / sqrt(dp_lam) below dp_lam."""
    return pressure_drop / math.sqrt(math.sqrt(pressure_drop * pressure_drop
                                               + laminar_drop * laminar_drop))


@_jit
def _metering_edges(spool_position, piston_pressure, rod_pressure, p):
    """Return (flow into the piston chamber, flow out of the rod chamber) [m^3/s], (14)-(15).

    Also returns the pressure drops across the two open edges [Pa], for the flow force.
    """
    if spool_position >= 0.0:
        piston_drop = p[_Packed.SUPPLY_PRESSURE] - piston_pressure  # (14) z > 0
        rod_drop = rod_pressure - p[_Packed.TANK_PRESSURE]  # (15) z > 0
    else:
        piston_drop = piston_pressure - p[_Packed.TANK_PRESSURE]  # (14) z < 0
        rod_drop = p[_Packed.SUPPLY_PRESSURE] - rod_pressure  # (15) z < 0
    laminar = p[_Packed.LAMINAR_PRESSURE_DROP]
    piston_flow = p[_Packed.PISTON_FLOW_GAIN] * spool_position * _signed_root(piston_drop,
                                                                              laminar)
    rod_flow = p[_Packed.ROD_FLOW_GAIN] * spool_position * _signed_root(rod_drop, laminar)
    return piston_flow, rod_flow, piston_drop, rod_drop


@_jit
def _stop_force(position, velocity, low, high, stiffness, damping, transition):
    """Return the force [N] of push-only spring-damper stops at ``low`` and ``high``.

    The damping grows linearly with the depth over the first ``transition`` metres, so the
    force is continuous at contact (a damper that engages at full strength would make the
    force jump by c v on impact, which no fixed-step integrator resolves).
    """
    if position < low:
        depth = low - position
        engaged = min(1.0, depth / transition)
        return max(0.0, stiffness * depth - engaged * damping * velocity)
    if position > high:
        depth = position - high
        engaged = min(1.0, depth / transition)
        return min(0.0, -stiffness * depth - engaged * damping * velocity)
    return 0.0


@_jit
def _flow_force(spool_velocity, spool_position, piston_drop, rod_drop, p):
    """Return the flow force on the spool [N], eq. (7), both open edges, centring."""
    kp, kr = p[_Packed.PISTON_FLOW_GAIN], p[_Packed.ROD_FLOW_GAIN]
    jet = p[_Packed.JET_FORCE_GAIN] * spool_position * (kp * abs(piston_drop)
                                                        + kr * abs(rod_drop))
    damping = p[_Packed.FLOW_DAMPING_GAIN] * spool_velocity * (
        kp * math.sqrt(abs(piston_drop)) + kr * math.sqrt(abs(rod_drop)))
    return -jet - damping


@_jit
def _chamber_rate(pressure, volume, net_flow, p):
    """Return dP/dt [Pa/s] of a chamber, (12)-(13), held at the cavitation pressure."""
    rate = p[_Packed.BULK_MODULUS] / volume * net_flow
    if pressure <= p[_Packed.CAVITATION_PRESSURE] and rate < 0.0:
        return 0.0
    return rate


@_jit
def _derivatives(y, force_command, p, out):
    """Write the time derivative of the true state ``y`` under command u [N] into ``out``."""
    x, v, piston_pressure, rod_pressure, z, w, current = y[0], y[1], y[2], y[3], y[4], y[5], y[6]

    # Solenoid: current loop lag, then the armature force K_i i, limited to +-F_max.
    force_constant = p[_Packed.FORCE_CONSTANT]
    tau = p[_Packed.CURRENT_TIME_CONSTANT]
    current_rate = (force_command / force_constant - current) / tau if tau > 0.0 else 0.0
    limit = p[_Packed.FORCE_LIMIT]
    solenoid_force = min(limit, max(-limit, force_constant * current))

    # Metering edges (14)-(15) and chambers (12)-(13) with leakage.
    piston_flow, rod_flow, piston_drop, rod_drop = _metering_edges(z, piston_pressure,
                                                                   rod_pressure, p)
    internal = p[_Packed.INTERNAL_LEAKAGE] * (piston_pressure - rod_pressure)
    external = p[_Packed.EXTERNAL_LEAKAGE]
    shortest = p[_Packed.MINIMUM_CHAMBER_LENGTH]
    length = p[_Packed.CYLINDER_LENGTH]
    piston_volume = p[_Packed.PISTON_AREA] * max(x, shortest)
    rod_volume = p[_Packed.ROD_SIDE_AREA] * max(length - x, shortest)
    piston_net = (piston_flow - p[_Packed.PISTON_AREA] * v - internal
                  - external * piston_pressure)  # (12)
    rod_net = (-rod_flow + p[_Packed.ROD_SIDE_AREA] * v + internal
               - external * rod_pressure)  # (13)

    # Spool (4) with its stops and the optional flow force (7).
    travel = p[_Packed.SPOOL_TRAVEL_LIMIT]
    spool_force = (solenoid_force - p[_Packed.SPOOL_DAMPING] * w - p[_Packed.SPOOL_STIFFNESS] * z
                   + _flow_force(w, z, piston_drop, rod_drop, p)
                   + _stop_force(z, w, -travel, travel, p[_Packed.SPOOL_STOP_STIFFNESS],
                                 p[_Packed.SPOOL_STOP_DAMPING], p[_Packed.STOP_TRANSITION]))

    # Piston and load (8) with the end stops of Remark 3.
    piston_force = (piston_pressure * p[_Packed.PISTON_AREA]
                    - rod_pressure * p[_Packed.ROD_SIDE_AREA]
                    - p[_Packed.LOAD_DAMPING] * v - p[_Packed.LOAD_STIFFNESS] * x
                    - p[_Packed.LOAD_FORCE]
                    - _friction(v, p[_Packed.FRICTION_VISCOUS], p[_Packed.FRICTION_COULOMB],
                                p[_Packed.FRICTION_STRIBECK_EXCESS],
                                p[_Packed.FRICTION_STRIBECK_VELOCITY],
                                p[_Packed.FRICTION_SMOOTHING_VELOCITY])
                    + _stop_force(x, v, p[_Packed.STROKE_LOW], p[_Packed.STROKE_HIGH],
                                  p[_Packed.END_STOP_STIFFNESS], p[_Packed.END_STOP_DAMPING],
                                  p[_Packed.STOP_TRANSITION]))

    out[0] = v
    out[1] = piston_force / p[_Packed.LOAD_MASS]  # (8)
    out[2] = _chamber_rate(piston_pressure, piston_volume, piston_net, p)  # (12)
    out[3] = _chamber_rate(rod_pressure, rod_volume, rod_net, p)  # (13)
    out[4] = w
    out[5] = spool_force / p[_Packed.SPOOL_MASS]  # (4)
    out[6] = current_rate


@_jit
def true_vector_field(y, force_command, p):
    """Return dy/dt of the true plant, state order as :class:`PlantState`.

    Parameters
    ----------
    y : numpy.ndarray
        The 7 states in SI units (m, m/s, Pa, Pa, m, m/s, A).
    force_command : float
        u [N], the force asked of the solenoid.
    p : numpy.ndarray
        Parameters from :func:`pack_parameters`.

    Returns
    -------
    numpy.ndarray
        The 7 time derivatives.
    """
    out = np.empty(7)
    _derivatives(y, force_command, p, out)
    return out


@_jit
def _stop_regime(position, velocity, low, high, stiffness, damping, transition):
    """Return 0 off the stops, 1 or 2 in the damping ramp or past it, +2 while clipped."""
    depth = max(low - position, position - high)
    if depth <= 0.0:
        return 0
    regime = 1 if depth < transition else 2
    if _stop_force(position, velocity, low, high, stiffness, damping, transition) == 0.0:
        regime += 2
    return regime


@_jit
def _regime(y, p):
    """Return a code that changes whenever the state crosses a kink of the vector field.

    Kinks: contact, damping ramp and rebound clipping of the spool and end stops, the switch
    of the metering edges at z = 0 (14)-(15), and the cavitation floor of each chamber.
    """
    travel = p[_Packed.SPOOL_TRAVEL_LIMIT]
    transition = p[_Packed.STOP_TRANSITION]
    spool = _stop_regime(y[4], y[5], -travel, travel, p[_Packed.SPOOL_STOP_STIFFNESS],
                         p[_Packed.SPOOL_STOP_DAMPING], transition)
    piston = _stop_regime(y[0], y[1], p[_Packed.STROKE_LOW], p[_Packed.STROKE_HIGH],
                          p[_Packed.END_STOP_STIFFNESS], p[_Packed.END_STOP_DAMPING], transition)
    cavitation = p[_Packed.CAVITATION_PRESSURE]
    return (spool + 5 * piston + 25 * (y[4] >= 0.0) + 50 * (y[2] <= cavitation)
            + 100 * (y[3] <= cavitation))


_REFINEMENT = 16  # sub-steps of a step that crosses a kink of the vector field


@_jit
def _integrate(y, force_command, steps, step, p):
    """Advance ``y`` in place by ``steps`` RK4 steps of ``step`` [s] at constant command u.

    A step whose end lies in another regime than its start (see :func:`_regime`) crossed a
    kink, where RK4 loses its order: it is redone as ``_REFINEMENT`` shorter steps, which
    cuts the error of that step by about ``_REFINEMENT**3``.

    The current loop is linear under a held command: its exact solution at the stage times
    (``decay`` = exp(-h / (2 tau)) per half step) replaces the RK4 stages of the current, so
    any tau >= 0 is stable.
    """
    k1, k2, k3, k4, stage, trial = (np.empty(7), np.empty(7), np.empty(7), np.empty(7),
                                    np.empty(7), np.empty(7))
    tau = p[_Packed.CURRENT_TIME_CONSTANT]
    commanded_current = force_command / p[_Packed.FORCE_CONSTANT]
    cavitation = p[_Packed.CAVITATION_PRESSURE]
    coarse_decay = math.exp(-0.5 * step / tau) if tau > 0.0 else 0.0
    fine_decay = math.exp(-0.5 * step / _REFINEMENT / tau) if tau > 0.0 else 0.0
    regime = _regime(y, p)
    for _ in range(steps):
        sub_steps, h, decay = 1, step, coarse_decay
        done = 0
        while done < sub_steps:
            start_offset = y[6] - commanded_current
            _derivatives(y, force_command, p, k1)
            for j in range(6):
                stage[j] = y[j] + 0.5 * h * k1[j]
            stage[6] = commanded_current + start_offset * decay
            _derivatives(stage, force_command, p, k2)
            for j in range(6):
                stage[j] = y[j] + 0.5 * h * k2[j]
            _derivatives(stage, force_command, p, k3)
            for j in range(6):
                stage[j] = y[j] + h * k3[j]
            stage[6] = commanded_current + start_offset * decay * decay
            _derivatives(stage, force_command, p, k4)
            for j in range(6):
                trial[j] = y[j] + h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
            trial[6] = stage[6]
            trial[2] = max(trial[2], cavitation)
            trial[3] = max(trial[3], cavitation)
            reached = _regime(trial, p)
            if sub_steps == 1 and reached != regime:
                sub_steps, h, decay = _REFINEMENT, step / _REFINEMENT, fine_decay
                continue  # redo this step from y in fine steps
            y[:] = trial
            regime = reached
            done += 1


class HydraulicPlant:
    """The simulated valve, cylinder and load, advanced under a held force command.

    Parameters
    ----------
    model : ModelParameters
        Physical parameters, shared with the controller.
    options : PlantOptions, optional
        Departures from the model and integration settings.
    state : PlantState, optional
        Initial state; :meth:`PlantState.at_rest` of the true plant at mid stroke if not given.
    truth : PlantTruth, optional
        Factors by which the true plant departs from ``model``; none if not given.
    friction : PistonFriction, optional
        Seal friction of the piston; none if not given.

    A matched plant is the controller's model: it takes neither truth nor friction.
    """

    def __init__(self, model, options=None, state=None, truth=None, friction=None):
        self._model = model
        self._options = PlantOptions() if options is None else options
        self._truth = PlantTruth() if truth is None else truth
        self._friction = PistonFriction() if friction is None else friction
        if self._options.matched and (self._truth != PlantTruth()
                                      or self._friction != PistonFriction()):
            raise ValueError('a matched plant is the controller model: it takes no truth '
                             'factors and no friction')
        self._true_model = self._truth.apply(model)
        initial = (PlantState.at_rest(self._true_model) if state is None
                   else PlantState(*state))
        if not all(math.isfinite(value) for value in initial):
            raise ValueError(f'initial state must be finite, got {initial}')
        if self._options.cavitation_pressure > model.tank_pressure:
            raise ValueError(
                f'cavitation_pressure ({self._options.cavitation_pressure:g} Pa) must not be '
                f'above tank_pressure ({model.tank_pressure:g} Pa)')
        self._state = np.array(initial, dtype=float)
        self._packed = pack_parameters(self._true_model, self._options, self._friction)
        self._time = 0.0
        if self._options.matched:
            self._step = self._options.matched_integration_step
        else:
            self._step = self._options.integration_step
            _integrate(self._state.copy(), 0.0, 1, self._step, self._packed)  # compile now

    @property
    def model(self):
        """Physical parameters (ModelParameters)."""
        return self._model

    @property
    def true_model(self):
        """Parameters of the true plant: ``model`` with the truth factors (ModelParameters)."""
        return self._true_model

    @property
    def friction(self):
        """Seal friction of the piston (PistonFriction)."""
        return self._friction

    @property
    def options(self):
        """Plant options (PlantOptions)."""
        return self._options

    @property
    def state(self):
        """Current state (PlantState)."""
        return PlantState(*self._state.tolist())

    @property
    def time(self):
        """Simulated time since the start [s]."""
        return self._time

    def advance(self, force_command, duration):
        """Advance the plant by ``duration`` with the force command held constant.

        Parameters
        ----------
        force_command : float
            u [N]; the solenoid limits its force to +-F_max.
        duration : float
            Hold time [s], split into equal steps no longer than the integration step.

        Raises
        ------
        ValueError
            If the command is not finite or the duration is negative or not finite.
        ModelDomainError
            In matched mode, if the state leaves the model's domain (27); the state is kept.
        """
        if not math.isfinite(force_command):
            raise ValueError(f'force command must be finite, got {force_command!r} N')
        if not (math.isfinite(duration) and duration >= 0.0):
            raise ValueError(f'duration must be a finite time >= 0 s, got {duration!r}')
        if duration == 0.0:
            return
        steps = max(1, math.ceil(duration / self._step * (1.0 - 1e-12)))
        if self._options.matched:
            self._integrate_model(force_command, steps, duration / steps)
        else:
            _integrate(self._state, force_command, steps, duration / steps, self._packed)
        self._time += duration

    def _integrate_model(self, force, steps, step):
        """Integrate the controller's model (17)-(26) with RK4; the coil current is u / K_i."""
        model = self._model
        y = tuple(self._state[:6].tolist())

        def shifted(fraction, slope):
            return [a + fraction * step * b for a, b in zip(y, slope, strict=True)]

        try:
            for _ in range(steps):
                k1 = model_vector_field(model, y, force)
                k2 = model_vector_field(model, shifted(0.5, k1), force)
                k3 = model_vector_field(model, shifted(0.5, k2), force)
                k4 = model_vector_field(model, shifted(1.0, k3), force)
                y = tuple(a + step / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
                          for a, b1, b2, b3, b4 in zip(y, k1, k2, k3, k4, strict=True))
        except (ValueError, ZeroDivisionError) as error:
            raise ModelDomainError(
                f'the matched plant left the domain of the model (0 < x < L, PT < P < PS) '
                f'near t = {self._time:.6f} s from state {self.state}: {error}') from None
        self._state[:6] = y
        self._state[6] = force / model.solenoid_force_constant
