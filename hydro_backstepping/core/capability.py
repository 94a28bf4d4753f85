"""What a valve and cylinder can do: speed against force, and how fast it can be steered.

In steady motion the valve open by z passes oil in through one metering edge and out through the
other, and the piston moves both flows at once (12)-(15): extending,

    AP v = kP z sqrt(PS - PP),   AR v = kR z sqrt(PR - PT),   PP AP - PR AR = F,

with F the force the cylinder gives (load, damping and inertia together).  With a = kP z / AP
and b = kR z / AR the three close to

    PP = (a^2 PS + b^2 (PT + F / AR)) / (a^2 + b^2 AP / AR),   v = a sqrt(PS - PP),

and retracting, with the edges' roles swapped (PR fed from PS, PP drained to PT),

    PR = (b^2 PS + a^2 (PT - F / AP)) / (b^2 + a^2 AR / AP),   v = b sqrt(PS - PR).

The widest opening is the smaller of the spool's travel and the deflection the solenoid's
largest force gives against the centring spring, z = min(z_max, F_max / ks).  A reference is
within the rig's capability when at every instant its speed is below the speed the valve gives
at the force that instant asks for, mL x_d-ddot + bL x_d-dot + kL x_d + FL (8)-(10).

How fast: the hydraulic natural frequency, the oil columns of both chambers as springs on the
load, omega_h^2 = beta_e / mL (AP / x + AR / (L - x)) from (8), (12)-(13) linearised, at its
lowest over the stroke, x = L sqrt(AP) / (sqrt(AP) + sqrt(AR)); the spool's natural frequency
omega_s = sqrt(ks / ms) (5); and the control rate 1 / T (:class:`RigFrequencies`), from which
the laws' default rates follow (docs/laws.md).
"""

from dataclasses import dataclass
import math

from hydro_backstepping.core.reference import ReferenceCheck

CAPABILITY_SAMPLES = 4001  # samples of a reference over the window of reference_demand
DEMAND_WINDOW = 20.0  # [s] longest stretch of a reference checked against the capability
HEADROOM = 0.9  # fraction of the capability a reference may use; the rest is the loop's


@dataclass(frozen=True)
class RigFrequencies:
    """The rig's hydraulic and spool natural frequencies and the control rate [rad/s, 1/s]."""

    hydraulic: float  # omega_h, lowest over the stroke [rad/s]
    spool: float  # omega_s [rad/s]
    sampling: float  # 1 / T [1/s]

    @classmethod
    def of(cls, model, period):
        """Return the frequencies of ``model`` controlled every ``period`` [s]."""
        piston_root = math.sqrt(model.piston_area)
        position = (model.cylinder_length * piston_root
                    / (piston_root + math.sqrt(model.rod_side_area)))
        stiffness = (model.piston_area / position
                     + model.rod_side_area / (model.cylinder_length - position))
        return cls(math.sqrt(model.bulk_modulus * stiffness / model.load_mass),
                   math.sqrt(model.spool_stiffness / model.spool_mass), 1.0 / period)


def widest_opening(model):
    """Return the largest spool opening z [m] the solenoid can hold: min(z_max, F_max / ks)."""
    return min(model.spool_travel_limit, model.solenoid_force_limit / model.spool_stiffness)


def _edge_coefficients(model):
    opening = widest_opening(model)
    return (model.piston_flow_gain * opening / model.piston_area,
            model.rod_flow_gain * opening / model.rod_side_area)


def extending_speed(model, force):
    """Largest steady extending speed [m/s] while the cylinder gives ``force`` [N].

    Zero where the supply cannot give that force at all.
    """
    a, b = _edge_coefficients(model)
    ratio = model.piston_area / model.rod_side_area
    piston_pressure = ((a * a * model.supply_pressure
                        + b * b * (model.tank_pressure + force / model.rod_side_area))
                       / (a * a + b * b * ratio))
    return a * math.sqrt(max(model.supply_pressure - piston_pressure, 0.0))


def retracting_speed(model, force):
    """Largest steady retracting speed [m/s] while the cylinder gives ``force`` [N]."""
    a, b = _edge_coefficients(model)
    ratio = model.rod_side_area / model.piston_area
    rod_pressure = ((b * b * model.supply_pressure
                     + a * a * (model.tank_pressure - force / model.piston_area))
                    / (b * b + a * a * ratio))
    return b * math.sqrt(max(model.supply_pressure - rod_pressure, 0.0))


@dataclass(frozen=True)
class RigCapability:
    """The rig's limits against its own load FL, in SI units.

    ``extending_speed`` and ``retracting_speed`` [m/s] are the no-acceleration speeds with the
    valve wide open, both edges in series; ``push_force`` and ``pull_force`` [N] the largest
    force the cylinder gives beyond FL at rest in each direction (a stalled piston, PS on one
    side and PT on the other); ``acceleration`` [m/s^2] the smaller of the two over mL.
    """

    extending_speed: float
    retracting_speed: float
    push_force: float
    pull_force: float
    acceleration: float

    @classmethod
    def of(cls, model):
        """Return the capability of ``model`` against its load force FL."""
        push = (model.supply_pressure * model.piston_area
                - model.tank_pressure * model.rod_side_area - model.load_force)
        pull = (model.supply_pressure * model.rod_side_area
                - model.tank_pressure * model.piston_area + model.load_force)
        return cls(extending_speed(model, model.load_force),
                   retracting_speed(model, model.load_force), push, pull,
                   max(min(push, pull), 0.0) / model.load_mass)


def needed_force(model, sample):
    """Return the force [N] the cylinder gives to follow one reference sample, (8)-(10)."""
    position, velocity, acceleration = sample[0], sample[1], sample[2]
    return (model.load_mass * acceleration + model.load_damping * velocity
            + model.load_stiffness * position + model.load_force)


def demand(model, sample):
    """Return the fraction of the rig's capability one reference sample asks for.

    ``sample`` is x_d ... x_d^(5) [m, m/s, m/s^2, ...]; the fraction is the speed over the speed
    the valve gives at the force the sample needs (inf where it gives none), 0 at rest.
    """
    velocity, force = sample[1], needed_force(model, sample)
    if velocity == 0.0:
        return 0.0  # at rest: ModelParameters.unholdable_load says whether it holds
    available = extending_speed(model, force) if velocity > 0.0 else retracting_speed(
        model, force)
    return abs(velocity) / available if available > 0.0 else math.inf


@dataclass(frozen=True)
class ReferenceDemand:
    """The largest fraction of the capability a reference asks for, and when."""

    fraction: float
    time: float  # [s]
    velocity: float  # x_d-dot there [m/s]
    force: float  # the force it needs there [N]

    def describe(self, model):
        """One line naming the limit, where it is reached and the settings to change."""
        direction = 'extending' if self.velocity > 0.0 else 'retracting'
        capability = RigCapability.of(model)
        return (f'the reference asks for {100.0 * self.fraction:.0f} % of what the valve can '
                f'give at t = {self.time:.3g} s ({direction} at {abs(self.velocity):.3g} m/s '
                f'against {self.force:.4g} N; {100.0 * HEADROOM:.0f} % leaves the loop its '
                f'headroom): lower reference.amplitude or reference.frequency, or raise '
                f'supply_pressure or the flow gains if the rig has them'
                f' (capability: {capability.extending_speed:.3g} m/s out, '
                f'{capability.retracting_speed:.3g} m/s in at no acceleration)')


def reference_demand(model, reference, window=DEMAND_WINDOW):
    """Return the :class:`ReferenceDemand` of ``reference`` over its first ``window`` [s].

    The window is sampled evenly (``CAPABILITY_SAMPLES``); a point-to-point reference is
    checked over its moves.
    """
    window = min(window, getattr(reference, 'end_time', window) or window)
    worst = ReferenceDemand(0.0, 0.0, 0.0, 0.0)
    for k in range(CAPABILITY_SAMPLES):
        time = window * k / (CAPABILITY_SAMPLES - 1)
        sample = reference.sample(time)
        fraction = demand(model, sample)
        if fraction > worst.fraction:
            worst = ReferenceDemand(fraction, time, sample[1], needed_force(model, sample))
    return worst


def within_capability(model, reference):
    """Check that ``reference`` asks at most HEADROOM of the rig's capability.

    Returns
    -------
    ReferenceCheck
        Falsy with a one-line reason that names the limit and the settings to change.
    """
    worst = reference_demand(model, reference)
    if worst.fraction > HEADROOM:
        return ReferenceCheck(False, worst.describe(model))
    return ReferenceCheck(True, f'the reference asks at most {100.0 * worst.fraction:.0f} % of '
                                f'what the valve can give')


def transducer_range_problem(model, low, high):
    """Say why transducers reading [``low``, ``high``] [Pa] miss part of PT..PS, or return ''."""
    if high <= model.supply_pressure or low > model.tank_pressure:
        return (f'the pressure transducers read [{low:g}, {high:g}] Pa, not the whole span '
                f'[PT, PS] = [{model.tank_pressure:g}, {model.supply_pressure:g}] Pa: readings '
                f'saturate, and the law runs on the saturated values (pressure_range_low, '
                f'pressure_range_high)')
    return ''


def rig_problems(model, reference):
    """Return one line for each reason the rig cannot do what it is asked, none if it can.

    A load the cylinder cannot hold anywhere on the reference, else a reference beyond
    :func:`within_capability`.
    """
    load = next(filter(None, map(model.unholdable_load, reference.position_range())), '')
    if load:
        return [load]
    capability = within_capability(model, reference)
    return [] if capability else [capability.reason]
