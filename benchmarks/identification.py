"""Identification benchmark: seeded simulated rigs nobody tuned for, identified from one trial.

Offline (no ROS).  Each rig is drawn from its own seed (:func:`draw_rig`) out of the envelope
of the package: bore 25-125 mm, rod/bore 0.4-0.7, stroke 0.1-1 m, load mass 1-500 kg and
supply 5-25 MPa (log-uniform where the range spans a decade), with a valve whose flow gain
gives the piston 0.15-0.5 m/s at full opening with half the supply across an edge.  Its true
plant departs from the nominal model the controller holds (:class:`PlantTruth`): each flow
gain +-20 %, bulk modulus +-30 %, load mass +-20 %, each leakage x0.5-2, and the seals carry
Coulomb friction of 0.3-2 % of the supply force PS AP with a Stribeck peak 1.2-2 times it
below 5-20 mm/s (:class:`PistonFriction`).  The sensors are the defaults, the pressure
transducers of the range class above the supply with the default 0.1 % of full scale noise.

The trial: 20 s of the ``excitation`` reference fitted to the nominal model, tracked at 1 kHz
by the weighted backstepping law with its rates' gains (``BacksteppingGains.from_rates``: k1
follows the mass), or by the default PID on a rig whose hydraulic mode lies above
``PID_ABOVE`` (light loads on wide bores), which a 1 kHz discretisation of the law does not
hold; identification needs a safe loop, not a good one.
:func:`~hydro_backstepping.sim.identification.identify` then estimates the parameters
from the measured signals, starting from the nominal model; per parameter the benchmark
reports the relative error's median and worst over the rigs and how often the 95 %
interval covers the truth.

The rigs run on the engine (:mod:`hydro_backstepping.tools.engine`): ``--jobs N`` local worker
processes, ``--scheduler ADDRESS`` an existing cluster; the results do not depend on which.

Run ``python -m benchmarks identification [--rigs N] [--seed S] [--jobs N]
[--scheduler ADDRESS] [--output F.json]`` (``--quick``: 4 rigs).
"""

import argparse
import math
from pathlib import Path
import platform
import time as wall_clock

import numpy as np

from benchmarks.report import print_table, write_json
from hydro_backstepping.core.backstepping import BacksteppingGains
from hydro_backstepping.core.parameters import ModelParameters
from hydro_backstepping.core.reference import Excitation
from hydro_backstepping.sim.identification import RigRecord, identify
from hydro_backstepping.sim.plant import PistonFriction, PlantOptions, PlantTruth
from hydro_backstepping.sim.sensors import SensorOptions
from hydro_backstepping.sim.simulation import Scenario
from hydro_backstepping.tools import engine

DEFAULT_OUTPUT = Path(__file__).resolve().parent / 'results' / 'identification.json'
DURATION = 20.0  # [s] the excitation trial
PID_ABOVE = 250.0  # [Hz] hydraulic modes a 1 kHz backstepping loop does not hold (trial_law)
TRANSDUCER_CLASSES = (1.0e7, 1.6e7, 2.5e7, 4.0e7)  # [Pa] full scales of pressure transducers

# The parameters scored, and the targets of the issue (relative error).
TARGETS = {'piston_flow_gain': 0.03, 'rod_flow_gain': 0.03, 'bulk_modulus': 0.03,
           'load_mass': 0.05, 'coulomb': 0.15, 'breakaway': 0.15}
COVERAGE_TARGET = 0.9


def _log_uniform(generator, low, high):
    return float(math.exp(generator.uniform(math.log(low), math.log(high))))


def draw_rig(seed):
    """Return (model, truth, friction, sensors) of the rig of ``seed``.

    The model is the nominal one the controller holds; truth and friction only the plant
    knows.
    """
    generator = np.random.default_rng(seed)
    bore = _log_uniform(generator, 0.025, 0.125)
    rod = bore * generator.uniform(0.4, 0.7)
    stroke = _log_uniform(generator, 0.1, 1.0)
    mass = _log_uniform(generator, 1.0, 500.0)
    supply = generator.uniform(5.0e6, 25.0e6)
    speed = generator.uniform(0.15, 0.5)  # [m/s] at full opening, half the supply per edge
    piston_area = math.pi * bore ** 2 / 4.0
    rod_side_area = piston_area - math.pi * rod ** 2 / 4.0
    dead = min(0.05, max(0.01, 0.1 * stroke))
    travel = ModelParameters().spool_travel_limit
    flow_gain = speed * piston_area / (travel * math.sqrt(0.5 * supply))
    size = bore / 0.038  # leakage paths grow with the seal's circumference
    model = ModelParameters(
        piston_flow_gain=flow_gain, rod_flow_gain=flow_gain, piston_area=piston_area,
        rod_side_area=rod_side_area, cylinder_length=stroke + 2.0 * dead, dead_length=dead,
        load_mass=mass, load_damping=0.02 * supply * piston_area / speed,
        load_force=generator.uniform(0.0, 0.1) * supply * rod_side_area,
        bulk_modulus=generator.uniform(0.8e9, 1.5e9), internal_leakage=1e-13 * size,
        external_leakage=1e-14 * size, supply_pressure=supply)
    truth = PlantTruth(
        piston_flow_gain=generator.uniform(0.8, 1.2), rod_flow_gain=generator.uniform(0.8, 1.2),
        bulk_modulus=generator.uniform(0.7, 1.3), load_mass=generator.uniform(0.8, 1.2),
        internal_leakage=_log_uniform(generator, 0.5, 2.0),
        external_leakage=_log_uniform(generator, 0.5, 2.0))
    coulomb = generator.uniform(0.003, 0.02) * supply * piston_area
    friction = PistonFriction(coulomb=coulomb, breakaway=coulomb * generator.uniform(1.2, 2.0),
                              stribeck_velocity=generator.uniform(0.005, 0.02))
    full_scale = next(scale for scale in TRANSDUCER_CLASSES if scale > 1.1 * supply)
    sensors = SensorOptions(pressure_range_high=full_scale, pressure_noise=1e-3 * full_scale,
                            seed=int(generator.integers(1, 2 ** 31 - 1)))
    return model, truth, friction, sensors


def true_values(model, truth, friction, options=None):
    """Return the true value of every estimated parameter of a rig."""
    options = PlantOptions() if options is None else options
    plant = truth.apply(model)
    values = {name: getattr(plant, name) for name in (
        'solenoid_force_constant', 'spool_mass', 'spool_stiffness', 'spool_damping',
        'piston_flow_gain', 'rod_flow_gain', 'bulk_modulus', 'internal_leakage',
        'external_leakage', 'load_mass', 'load_force')}
    values.update(load_damping=plant.load_damping + friction.viscous,
                  coulomb=friction.coulomb, breakaway=friction.breakaway,
                  stribeck_velocity=friction.stribeck_velocity,
                  current_time_constant=options.current_time_constant)
    return values


def hydraulic_frequency(model):
    """Return the hydraulic natural frequency [Hz] of the piston at mid stroke."""
    position = 0.5 * sum(model.stroke_limits)
    stiffness = model.bulk_modulus * (model.piston_area / position + model.rod_side_area
                                      / (model.cylinder_length - position))
    return math.sqrt(stiffness / model.load_mass) / (2.0 * math.pi)


def trial_law(model):
    """Return the law of the excitation trial: backstepping, PID above ``PID_ABOVE``."""
    return 'pid' if hydraulic_frequency(model) > PID_ABOVE else 'backstepping'


def excitation_trial(model, truth, friction, sensors, duration=DURATION):
    """Simulate the excitation trial of a rig; return its RigRecord."""
    scenario = Scenario(model=model, law=trial_law(model),
                        reference=Excitation().fitted_to(model),
                        backstepping_gains=BacksteppingGains.from_rates(model), truth=truth,
                        friction=friction, sensors=sensors)
    trajectory = scenario.run(duration)
    return RigRecord(trajectory.time, *trajectory.measured.T, trajectory.status_signal('force'))


def identify_rig(seed):
    """Draw, simulate and identify the rig of ``seed``; return its scores (plain data)."""
    model, truth, friction, sensors = draw_rig(seed)
    started = wall_clock.perf_counter()
    record = excitation_trial(model, truth, friction, sensors)
    simulated = wall_clock.perf_counter()
    found = identify(record, model)
    finished = wall_clock.perf_counter()
    truths = true_values(model, truth, friction)
    rows = {name: {'estimate': estimate.value, 'low': estimate.low, 'high': estimate.high,
                   'truth': truths[name], 'error': estimate.value / truths[name] - 1.0,
                   'covered': estimate.covers(truths[name])}
            for name, estimate in found.estimates.items() if name in truths}
    return {'seed': seed, 'law': trial_law(model),
            'hydraulic_frequency': hydraulic_frequency(model),
            'bore': math.sqrt(4.0 * model.piston_area / math.pi),
            'stroke': model.cylinder_length - 2.0 * model.dead_length,
            'mass': model.load_mass, 'supply': model.supply_pressure,
            'parameters': rows, 'simulation_time': simulated - started,
            'identification_time': finished - simulated}


def summarise(rigs):
    """Per parameter: median and worst |relative error| and the coverage of the intervals."""
    names = list(rigs[0]['parameters'])
    summary = {}
    for name in names:
        errors = np.array([abs(rig['parameters'][name]['error']) for rig in rigs])
        covered = np.mean([rig['parameters'][name]['covered'] for rig in rigs])
        summary[name] = {'median_error': float(np.median(errors)),
                         'worst_error': float(errors.max()), 'coverage': float(covered),
                         'target': TARGETS.get(name)}
    return summary


def run(rigs=20, seed=2024, jobs=None, scheduler=None):
    """Identify ``rigs`` rigs on the engine; return the report (plain data)."""
    seeds = engine.spawn_seeds(seed, rigs)
    with engine.Engine(jobs, scheduler) as place:
        started = wall_clock.perf_counter()
        results = place.map(identify_rig, seeds, progress=True, label='identification')
        wall = wall_clock.perf_counter() - started
        where = place.describe()
    return {'rigs': results, 'summary': summarise(results), 'wall_time': wall,
            'engine': where, 'seed': seed, 'machine': platform.platform(),
            'date': wall_clock.strftime('%Y-%m-%d', wall_clock.gmtime())}


def print_report(report):
    """Print the per-parameter table and the wall time."""
    rows = []
    for name, entry in report['summary'].items():
        target = entry['target']
        rows.append([name, f'{100 * entry["median_error"]:.2f}',
                     f'{100 * entry["worst_error"]:.2f}',
                     f'{100 * entry["coverage"]:.0f}',
                     '' if target is None else f'{100 * target:.0f}'])
    print_table(f'Identification of {len(report["rigs"])} rigs (seed {report["seed"]}), '
                f'{report["engine"]}, {report["wall_time"]:.0f} s',
                ['parameter', 'median |error| %', 'worst |error| %', 'coverage %',
                 'target %'], rows)


def main(argv=None):
    """Command line: ``python -m benchmarks identification --help``."""
    parser = argparse.ArgumentParser(prog='python -m benchmarks identification',
                                     description=__doc__.split('\n\n')[0])
    parser.add_argument('--rigs', type=int, default=20, help='number of rigs (default 20)')
    parser.add_argument('--seed', type=int, default=2024, help='master seed of the rigs')
    parser.add_argument('--quick', action='store_true', help='4 rigs')
    parser.add_argument('--output', type=Path, default=DEFAULT_OUTPUT,
                        help=f'JSON results (default {DEFAULT_OUTPUT})')
    engine.add_arguments(parser)
    options = parser.parse_args(argv)
    report = run(4 if options.quick else options.rigs, options.seed, options.jobs,
                 options.scheduler)
    print_report(report)
    write_json(report, options.output)
