"""An envelope of rigs: cylinders, loads, supplies and rates a user may configure.

:func:`draw_rigs` draws rigs from the declared envelope (``ENVELOPE``): bore, rod over bore,
stroke, load mass, supply pressure and control rate, each with a valve sized to the cylinder,
transducers ranged to the supply, a reference drawn from the rig's true capability and a way
in which the true plant departs from the model (``DEVIATIONS``).  :func:`run_rig` runs one law on
one rig offline, on the law's defaults for that rig's model: nothing is tuned per rig.
"""

from dataclasses import dataclass, replace
import math
import warnings

import numpy as np

from hydro_backstepping.core.capability import HEADROOM, RigCapability, reference_demand
from hydro_backstepping.core.laws import law_named
from hydro_backstepping.core.model import ModelDomainError
from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.core.reference import MultiSine, PointToPoint, Sine, peak_speed
from hydro_backstepping.sim.plant import PistonFriction, PlantOptions, PlantTruth
from hydro_backstepping.sim.sensors import SensorOptions
from hydro_backstepping.sim.simulation import RigWarning, Scenario

# The declared envelope: (low, high) of each drawn quantity, SI units.
ENVELOPE = {
    'bore': (0.025, 0.125),  # [m]
    'rod_ratio': (0.4, 0.7),  # rod diameter over bore
    'stroke': (0.1, 1.0),  # [m]
    'mass': (1.0, 500.0),  # [kg] of the load, beyond the piston and the rod (moving_mass)
    'supply': (5.0e6, 25.0e6),  # [Pa]
    'valve_speed': (0.2, 0.8),  # [m/s] extending speed of the wide-open valve, no load
    'reference_speed': (0.2, 0.6),  # fraction of that speed the reference reaches at its peak
}
CONTROL_RATES = (250.0, 500.0, 1000.0, 2000.0)  # [Hz]
STEEL_DENSITY = 7850.0  # [kg/m^3] of the piston and the rod, which move with the load
PISTON_LENGTH = 0.4  # piston length over the bore
ROD_OVERHANG = 0.1  # [m] of rod outside the cylinder at full retraction
TRANSDUCER_RANGES = (10.0e6, 16.0e6, 25.0e6, 40.0e6)  # [Pa] full scales a transducer comes in
REFERENCE_KINDS = ('sine', 'multisine', 'point_to_point')
RAMP_TIME = 1.0  # [s] fade-in of every drawn reference; the error counts after it
SETTLED = 1.0  # [s] the error counts from this time on
LOST_FRACTION = 0.25  # a loop is lost when |e| exceeds this fraction of the reference's half span

# How the true plant departs from the model: flow-gain, bulk-modulus and mass factors, friction
# as a fraction of the cylinder's largest force, and whole periods of command delay.
DEVIATIONS = {
    'none': {},
    'flow +20 %': {'flow': 1.2},
    'flow -20 %': {'flow': 0.8},
    'bulk modulus +30 %': {'bulk': 1.3},
    'bulk modulus -30 %': {'bulk': 0.7},
    'mass +20 %': {'mass': 1.2},
    'mass -20 %': {'mass': 0.8},
    'friction': {'friction': 0.01},
    'one period of delay': {'delay': 1},
    'flow -15 %, friction, delay': {'flow': 0.85, 'friction': 0.01, 'delay': 1},
    'flow +20 %, bulk modulus -30 %, mass +20 %': {'flow': 1.2, 'bulk': 0.7, 'mass': 1.2},
}
MATCHED = 'none'


@dataclass(frozen=True)
class Rig:
    """One rig of the envelope: the shared model, the true plant's departure and the trial."""

    name: str
    model: ModelParameters
    control_rate: float  # [Hz]
    reference: object
    deviation: str
    sensors: SensorOptions
    bore: float  # [m]
    rod: float  # [m]
    stroke: float  # [m]

    def scenario(self, law):
        """Return the offline Scenario of ``law`` on this rig, on the law's model defaults.

        ``law`` None is the rig's default law (``default_law``).
        """
        changes = DEVIATIONS[self.deviation]
        flow = changes.get('flow', 1.0)
        truth = PlantTruth(piston_flow_gain=flow, rod_flow_gain=flow,
                           bulk_modulus=changes.get('bulk', 1.0),
                           load_mass=changes.get('mass', 1.0))
        largest = self.model.supply_pressure * self.model.piston_area
        coulomb = changes.get('friction', 0.0) * largest
        friction = PistonFriction(coulomb=coulomb, breakaway=1.5 * coulomb,
                                  stribeck_velocity=0.01)
        period = 1.0 / self.control_rate
        return Scenario(
            model=self.model, law=law, control_period=period, reference=self.reference,
            plant=PlantOptions(integration_step=plant_step(self.model)), truth=truth,
            friction=friction, sensors=self.sensors, command_delay=changes.get('delay', 0))

    def within_rates(self, law):
        """Whether ``law`` is declared for this rig's control rate (``Law.sampling_problems``)."""
        return not law_named(law).sampling_problems(self.model, 1.0 / self.control_rate)

    def summary(self):
        """Return the rig's drawn quantities, as the envelope benchmark records them."""
        return {'name': self.name, 'bore': self.bore, 'rod': self.rod, 'stroke': self.stroke,
                'mass': self.model.load_mass, 'supply': self.model.supply_pressure,
                'control_rate': self.control_rate, 'deviation': self.deviation,
                'reference': type(self.reference).__name__}


def plant_step(model):
    """Return an RK4 step [s] that resolves the rig's fastest modes as the default step does.

    The laminar orifice at the dead volume and the piston end stop scale with the rig; the
    step keeps |lambda| h of each at most what the default step gives on the default model.
    """
    def fastest(parameters):
        options = PlantOptions()
        orifice = (parameters.bulk_modulus * max(parameters.piston_flow_gain,
                                                 parameters.rod_flow_gain)
                   * parameters.spool_travel_limit
                   / (min(parameters.piston_area, parameters.rod_side_area)
                      * parameters.dead_length * math.sqrt(options.laminar_pressure_drop)))
        end_stop = math.sqrt(options.end_stop_stiffness / parameters.load_mass)
        return max(orifice, end_stop)

    default = PlantOptions().integration_step
    return min(default, default * fastest(ModelParameters()) / fastest(model))


def _log_uniform(generator, low, high):
    return math.exp(generator.uniform(math.log(low), math.log(high)))


def _cylinder(bore, rod):
    piston_area = 0.25 * math.pi * bore ** 2
    return piston_area, piston_area - 0.25 * math.pi * rod ** 2


def moving_mass(bore, rod, stroke):
    """Return the mass [kg] of a steel piston and rod: mL is the load's and theirs (8).

    The rod spans the stroke and ``ROD_OVERHANG`` beyond it; the piston is a disc
    ``PISTON_LENGTH`` bores long.
    """
    piston = 0.25 * math.pi * bore ** 2 * PISTON_LENGTH * bore
    rod_volume = 0.25 * math.pi * rod ** 2 * (stroke + ROD_OVERHANG)
    return STEEL_DENSITY * (piston + rod_volume)


def sized_model(bore, rod, stroke, mass, supply, valve_speed, load_damping_factor=1.0,
                load_force_fraction=0.0):
    """Return the shared model of a cylinder: the default spool, flow gains sized to it.

    Parameters
    ----------
    bore, rod, stroke : float
        Piston and rod diameters and stroke [m]; the dead lengths are a tenth of the stroke
        within 10-50 mm.
    mass : float
        The load [kg], beyond the piston and the rod (:func:`moving_mass`).
    supply : float
        Supply pressure [Pa].
    valve_speed : float
        Extending speed [m/s] of the wide-open valve without load: it sets both flow gains.
    load_damping_factor : float
        The load's viscous damping over the default's scaled by the piston area.
    load_force_fraction : float
        The load force over PS AR.
    """
    piston_area, rod_side_area = _cylinder(bore, rod)
    default = ModelParameters()
    dead_length = min(max(0.1 * stroke, 0.01), 0.05)
    scale = piston_area / default.piston_area
    model = default.with_changes(
        piston_area=piston_area, rod_side_area=rod_side_area,
        cylinder_length=stroke + 2.0 * dead_length, dead_length=dead_length,
        load_mass=mass + moving_mass(bore, rod, stroke),
        supply_pressure=supply, load_damping=default.load_damping * scale
        * load_damping_factor, load_force=load_force_fraction * supply * rod_side_area,
        internal_leakage=default.internal_leakage * scale,
        external_leakage=default.external_leakage * scale)
    flow = valve_speed / RigCapability.of(model).extending_speed
    return model.with_changes(piston_flow_gain=model.piston_flow_gain * flow,
                              rod_flow_gain=model.rod_flow_gain * flow)


def _model(generator, bore, rod, stroke, mass, supply):
    """Return a drawn rig's shared model: damping, load force and valve speed drawn."""
    damping = _log_uniform(generator, 0.5, 2.0)
    force = generator.uniform(0.0, 0.1)
    wanted = _log_uniform(generator, *ENVELOPE['valve_speed'])
    return sized_model(bore, rod, stroke, mass, supply, wanted, damping, force)


def ranged_sensors(model, seed):
    """Return the default sensors with pressure transducers ranged to the rig's supply.

    The full scale is the smallest of ``TRANSDUCER_RANGES`` at or above 1.2 PS; the noise is
    the default fraction of it (``SensorOptions.pressure_noise_fraction``).
    """
    full_scale = next((value for value in TRANSDUCER_RANGES
                       if value >= 1.2 * model.supply_pressure), TRANSDUCER_RANGES[-1])
    return SensorOptions(pressure_range_high=full_scale, seed=seed)


def _reference(generator, model, kind):
    """Return a ``kind`` reference about mid stroke that asks a drawn fraction of capability."""
    low, high = model.stroke_limits
    middle, half = 0.5 * (low + high), 0.5 * (high - low)
    amplitude = generator.uniform(0.1, 0.3) * 2.0 * half
    capability = RigCapability.of(model)
    speed = (generator.uniform(*ENVELOPE['reference_speed'])
             * min(capability.extending_speed, capability.retracting_speed))
    if kind == 'point_to_point':
        shape = PointToPoint(waypoints=(middle - amplitude, middle + amplitude, middle),
                             move_time=1.0, dwell_time=0.25)
        move_time = min(max(peak_speed(shape) / speed, 0.3), 2.0)
        reference = replace(shape, move_time=move_time)
    else:
        frequency = min(max(speed / (2.0 * math.pi * amplitude), 0.5), 2.0)
        amplitude = min(speed / (2.0 * math.pi * frequency), amplitude)
        if kind == 'sine':
            reference = Sine(amplitude=amplitude, frequency=frequency, offset=middle,
                             ramp_time=RAMP_TIME)
        else:
            reference = MultiSine(amplitudes=(0.7 * amplitude, 0.3 * amplitude),
                                  frequencies=(frequency, 2.7 * frequency), offset=middle,
                                  ramp_time=RAMP_TIME)
    # Inertia and load can ask more of the valve than speed alone: shrink until it fits.
    while reference_demand(model, reference).fraction > HEADROOM * ENVELOPE['reference_speed'][1]:
        reference = (replace(reference, move_time=1.25 * reference.move_time)
                     if kind == 'point_to_point' else _scaled(reference, 0.8))
    return reference


def _scaled(reference, factor):
    if isinstance(reference, Sine):
        return replace(reference, amplitude=factor * reference.amplitude)
    return replace(reference, amplitudes=tuple(factor * a for a in reference.amplitudes))


def draw_rigs(count, seed=0):
    """Return ``count`` rigs drawn from the envelope; the same seed gives the same rigs.

    Bore, stroke, mass and supply are drawn log-uniform (supply uniform), the control rate and
    the reference kind in turn, and the deviations cycle so that every one is drawn as often.
    """
    generator = np.random.default_rng(seed)
    rigs = []
    deviations = list(DEVIATIONS)
    for index in range(count):
        bore = _log_uniform(generator, *ENVELOPE['bore'])
        rod = generator.uniform(*ENVELOPE['rod_ratio']) * bore
        stroke = _log_uniform(generator, *ENVELOPE['stroke'])
        mass = _log_uniform(generator, *ENVELOPE['mass'])
        supply = generator.uniform(*ENVELOPE['supply'])
        model = _model(generator, bore, rod, stroke, mass, supply)
        kind = REFERENCE_KINDS[int(generator.integers(len(REFERENCE_KINDS)))]
        rigs.append(Rig(
            f'rig {index}: bore {1e3 * bore:.0f} mm, rod {1e3 * rod:.0f} mm, stroke '
            f'{1e3 * stroke:.0f} mm, load {mass:.3g} kg, {1e-6 * supply:.1f} MPa',
            model, CONTROL_RATES[int(generator.integers(len(CONTROL_RATES)))],
            _reference(generator, model, kind), deviations[index % len(deviations)],
            ranged_sensors(model, seed=index + 1), bore, rod, stroke))
    return rigs


def run_rig(rig, law, duration=4.0):
    """Run ``law`` on ``rig`` for ``duration`` [s]: RMS and largest |e| after SETTLED, in um.

    ``diverged`` is true when the law left the model's domain, or when |e| after SETTLED
    exceeded LOST_FRACTION of the reference's half span.
    """
    low, high = rig.reference.position_range()
    lost_at = LOST_FRACTION * 0.5 * (high - low)
    try:
        with warnings.catch_warnings():  # the benchmark reports what the warnings say
            warnings.simplefilter('ignore', RigWarning)
            trajectory = rig.scenario(law).run(duration)
    except ModelDomainError:
        return {'rms_um': math.inf, 'max_um': math.inf, 'diverged': True}
    error = trajectory.tracking_error[trajectory.time >= SETTLED]
    largest = float(np.max(np.abs(error)))
    rms = float(np.sqrt(np.mean(error ** 2)))
    diverged = not math.isfinite(largest) or largest > lost_at
    return {'rms_um': 1e6 * rms, 'max_um': 1e6 * largest, 'diverged': diverged}
