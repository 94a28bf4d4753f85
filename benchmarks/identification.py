"""Identification benchmark: seeded simulated rigs nobody tuned for, identified from one trial.

Offline (no ROS).  The rigs are those of the declared envelope
(:func:`hydro_backstepping.sim.envelope.draw_rigs`: bore 25-125 mm, rod/bore 0.4-0.7, stroke
0.1-1 m, load mass 1-500 kg, supply 5-25 MPa, a valve sized to the cylinder, transducers ranged
to the supply with 0.1 % of full scale noise, the default encoder, LVDT and current sensor).
Each true plant departs from the nominal model the controller holds, drawn from the rig's own
seed (:func:`draw_rig`): each flow gain +-20 %, bulk modulus +-30 %, load mass +-20 %, each
leakage x0.5-2 (:class:`PlantTruth`), and seals with Coulomb friction of 0.3-2 % of the supply
force PS AP and a Stribeck peak 1.2-2 times it below 5-20 mm/s (:class:`PistonFriction`).

The trial: 20 s of the ``excitation`` reference fitted to the nominal model, tracked at 1 kHz
by the weighted backstepping law on its model defaults, or where that loop sits at the spool
stops or the force limit (light loads with strong friction, hydraulic modes too fast for the
law at 1 kHz) by the PID on its model defaults (:func:`excitation_trial`): identification
needs a loop that holds the rig, not a good one.
:func:`~hydro_backstepping.sim.identification.identify` then estimates the parameters from the
measured signals, starting from the nominal model; per parameter the benchmark reports the
relative error's median and worst over the rigs and how often the 95 %
interval covers the truth.

The rigs run on the engine (:mod:`hydro_backstepping.tools.engine`): ``--jobs N`` local worker
processes, ``--scheduler ADDRESS`` an existing cluster; the results do not depend on which.

Run ``python -m benchmarks identification [--rigs N] [--seed S] [--jobs N]
[--scheduler ADDRESS] [--quick] [--output F.json] [--markdown [FILE]]`` (``--quick``: 4 rigs).
"""

import math
import time as wall_clock
import warnings

import numpy as np

from benchmarks.report import command_line, print_note, print_table
from hydro_backstepping.core.capability import RigFrequencies
from hydro_backstepping.core.pid import PidGains
from hydro_backstepping.core.reference import Excitation
from hydro_backstepping.sim.envelope import draw_rigs, plant_step
from hydro_backstepping.sim.identification import RigRecord, identify
from hydro_backstepping.sim.plant import PistonFriction, PlantOptions, PlantTruth
from hydro_backstepping.sim.simulation import RigWarning, Scenario
from hydro_backstepping.tools import engine

RIGS = 20
QUICK_RIGS = 4
DURATION = 20.0  # [s] the excitation trial
PERIOD = 1.0e-3  # [s] control and sample period of the trial
# The laws tried for the excitation trial, on their model defaults, in turn (excitation_trial).
TRIAL_LAWS = ('backstepping', 'pid')
HELD_FRACTION = 0.01  # of the record at the spool stops or the force limit, at most
HEAVY_MASS = 40.0  # [kg] the rigs whose inertia a trial shows against the seals' friction

# The parameters scored, and the targets of the issue (relative error).
TARGETS = {'piston_flow_gain': 0.03, 'rod_flow_gain': 0.03, 'bulk_modulus': 0.03,
           'load_mass': 0.05, 'coulomb': 0.15, 'breakaway': 0.15}
COVERAGE_TARGET = 0.9


def _log_uniform(generator, low, high):
    return float(math.exp(generator.uniform(math.log(low), math.log(high))))


def draw_rig(seed, count, index):
    """Return (model, truth, friction, sensors) of rig ``index`` of ``count`` drawn from seed.

    Model and sensors are the envelope's rig; truth and friction, which only the plant knows,
    come from a generator of (seed, index).
    """
    rig = draw_rigs(count, seed)[index]
    model = rig.model
    generator = np.random.default_rng([seed, index])
    truth = PlantTruth(
        piston_flow_gain=generator.uniform(0.8, 1.2), rod_flow_gain=generator.uniform(0.8, 1.2),
        bulk_modulus=generator.uniform(0.7, 1.3), load_mass=generator.uniform(0.8, 1.2),
        internal_leakage=_log_uniform(generator, 0.5, 2.0),
        external_leakage=_log_uniform(generator, 0.5, 2.0))
    coulomb = generator.uniform(0.003, 0.02) * model.supply_pressure * model.piston_area
    friction = PistonFriction(coulomb=coulomb, breakaway=coulomb * generator.uniform(1.2, 2.0),
                              stribeck_velocity=generator.uniform(0.005, 0.02))
    return model, truth, friction, rig.sensors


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


def excitation_trial(model, truth, friction, sensors, duration=DURATION):
    """Simulate the excitation trial of a rig; return (law, RigRecord).

    The first of :data:`TRIAL_LAWS` that keeps the spool off its stops and the solenoid off
    its force limit (``HELD_FRACTION`` of the record at most) runs the trial; if none does,
    the one that comes closest.
    """
    trials = []
    for law in TRIAL_LAWS:
        scenario = Scenario(model=model, law=law, reference=Excitation().fitted_to(model),
                            pid_gains=PidGains.for_model(model, PERIOD),
                            plant=PlantOptions(integration_step=plant_step(model)),
                            truth=truth, friction=friction, sensors=sensors,
                            control_period=PERIOD)
        with warnings.catch_warnings():  # what the rig cannot do: the next law is tried then
            warnings.simplefilter('ignore', RigWarning)
            trajectory = scenario.run(duration)
        record = RigRecord(trajectory.time, *trajectory.measured.T,
                           trajectory.status_signal('force'))
        nonlinear = np.mean((np.abs(record.spool_position) > 0.95 * model.spool_travel_limit)
                            | (np.abs(record.force_command)
                               >= 0.95 * model.solenoid_force_limit))
        trials.append((nonlinear, law, record))
        if nonlinear <= HELD_FRACTION:
            break
    _, law, record = min(trials, key=lambda trial: trial[0])
    return law, record


def identify_rig(job):
    """Draw, simulate and identify rig ``index`` of ``(seed, count, index)``; its scores."""
    seed, count, index = job
    model, truth, friction, sensors = draw_rig(seed, count, index)
    started = wall_clock.perf_counter()
    law, record = excitation_trial(model, truth, friction, sensors)
    simulated = wall_clock.perf_counter()
    try:
        found = identify(record, model)
    except ValueError as error:  # the trial left too little to fit: scored as a failure
        return {'index': index, 'law': law, 'failed': str(error),
                'mass': model.load_mass}
    finished = wall_clock.perf_counter()
    truths = true_values(model, truth, friction)
    rows = {name: {'estimate': estimate.value, 'low': estimate.low, 'high': estimate.high,
                   'truth': truths[name], 'error': estimate.value / truths[name] - 1.0,
                   'covered': estimate.covers(truths[name])}
            for name, estimate in found.estimates.items() if name in truths}
    return {'index': index, 'law': law,
            'hydraulic_frequency': RigFrequencies.of(model, PERIOD).hydraulic / (2.0 * math.pi),
            'bore': math.sqrt(4.0 * model.piston_area / math.pi),
            'stroke': model.cylinder_length - 2.0 * model.dead_length,
            'mass': model.load_mass, 'supply': model.supply_pressure,
            'parameters': rows, 'simulation_time': simulated - started,
            'identification_time': finished - simulated}


def summarise(rigs):
    """Per parameter: median and worst |relative error| and the coverage of the intervals.

    A rig whose identification failed counts as uncovered, and its error as infinite.
    """
    identified = [rig for rig in rigs if 'failed' not in rig]
    names = list(identified[0]['parameters']) if identified else []
    summary = {}
    for name in names:
        errors = np.array([abs(rig['parameters'][name]['error']) for rig in identified]
                          + [math.inf] * (len(rigs) - len(identified)))
        covered = sum(rig['parameters'][name]['covered'] for rig in identified) / len(rigs)
        summary[name] = {'median_error': float(np.median(errors)),
                         'worst_error': float(errors.max()), 'coverage': float(covered),
                         'target': TARGETS.get(name)}
    return summary


def run(rigs=20, seed=0, jobs=None, scheduler=None):
    """Identify ``rigs`` rigs on the engine; return the report (plain data)."""
    with engine.Engine(jobs, scheduler) as place:
        started = wall_clock.perf_counter()
        results = place.map(identify_rig, [(seed, rigs, index) for index in range(rigs)],
                            progress=True, label='identification')
        wall = wall_clock.perf_counter() - started
        where = place.describe()
    heavy = [rig for rig in results if rig['mass'] >= HEAVY_MASS]
    return {'rigs': results, 'summary': summarise(results),
            'summary_heavy': summarise(heavy) if heavy else {}, 'heavy': len(heavy),
            'wall_time': wall,
            'failed': sum('failed' in rig for rig in results),
            'engine': where, 'seed': seed}


def print_report(report):
    """Print the per-parameter tables (every rig, the heavy ones) and the wall time."""
    _print_summary(report['summary'],
                   f'Identification of {len(report["rigs"])} rigs (seed {report["seed"]}), '
                   f'{report["engine"]}, {report["wall_time"]:.0f} s')
    if report['summary_heavy']:
        _print_summary(report['summary_heavy'],
                       f'The {report["heavy"]} rigs of {HEAVY_MASS:g} kg and more')
    failed = [rig for rig in report['rigs'] if 'failed' in rig]
    print_note(f'{len(report["rigs"])} rigs, {len(failed)} not identified; wall time '
               f'{report["wall_time"]:.0f} s on {report["engine"]}')
    for rig in failed:
        print_note(f'rig {rig["index"]}: {rig["failed"]}')


def _print_summary(summary, title):
    rows = []
    for name, entry in summary.items():
        target = entry['target']
        rows.append([name, f'{100 * entry["median_error"]:.2f}',
                     f'{100 * entry["worst_error"]:.2f}',
                     f'{100 * entry["coverage"]:.0f}',
                     '' if target is None else f'{100 * target:.0f}'])
    print_table(title, ['parameter', 'median |error| %', 'worst |error| %', 'coverage %',
                 'target %'], rows)


def _options(parser):
    parser.add_argument('--rigs', type=int, default=None, help='rigs (default 20; --quick: 4)')
    parser.add_argument('--seed', type=int, default=0, help='seed of the rigs (default 0)')
    engine.add_arguments(parser)


def measure(arguments):
    """Identify the rigs on the engine, print the tables; return the report."""
    rigs = arguments.rigs or (QUICK_RIGS if arguments.quick else RIGS)
    report = run(rigs, arguments.seed, arguments.jobs, arguments.scheduler)
    print_report(report)
    return report


def main(argv=None):
    """Run the identification benchmark from its command line."""
    return command_line('identification', __doc__, measure, argv,
                        quick=f'{QUICK_RIGS} rigs', options=_options)
