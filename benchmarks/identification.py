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
law at 1 kHz) by the PID on its model's feedback gains alone (:func:`excitation_trial`):
identification needs a loop that holds the rig, not a good one.
:func:`~hydro_backstepping.sim.identification.identify` then estimates the parameters from the
measured signals, starting from the nominal model; per parameter the benchmark reports on how
many rigs it was identified (``identify`` says where the trial does not determine it and keeps
the configured value) and, over those rigs, the relative error's median and worst and how
often the 95 % interval covers the truth.

Identified is as good as known? The tracking study (:func:`track_rig`) takes the rigs of
:data:`TRACKING_RIGS` (the default rig, and cylinders, loads and supplies its defaults were not
tuned for), each with a true plant drawn as above, runs its excitation trial and identifies
it; then the paper's weighted law (:data:`TRACKING_LAW`) tracks a sine about mid stroke
(:func:`tracking_reference`) on the TRUE plant, on the gains the law derives from each of
three models: the true one, the identified one, and the nominal one the user started from.
The score is the identified model's RMS error over the true model's (target
:data:`TRACKING_TARGET`).  With a tuning budget, ``tune`` (:mod:`hydro_backstepping.tools.tune`)
then tunes the law on the identified parameter file as ``identify`` writes it (the rig's
nominal file, :func:`rig_parameters`, with the estimates), and its gains run on the true plant
as well: the workflow of docs/identification.md, offline.

The rigs run on the engine (:mod:`hydro_backstepping.tools.engine`): ``--jobs N`` local worker
processes, ``--scheduler ADDRESS`` an existing cluster; the results do not depend on which.

Run ``python -m benchmarks identification [--rigs N] [--seed S] [--budget N] [--jobs N]
[--scheduler ADDRESS] [--quick] [--output F.json] [--markdown [FILE]]`` (``--quick``: 4 rigs,
the tracking study on the default rig with 2 tuner candidates of 1.5 s runs, 3 s of sine).
``--markdown`` also plots the tracking errors beside the page.
"""

import dataclasses
from dataclasses import replace
import math
import time as wall_clock
import warnings

import numpy as np
import yaml

from benchmarks.report import command_line, print_note, print_table
from benchmarks.robustness import law_scenario
from hydro_backstepping.core.capability import RigCapability, RigFrequencies
from hydro_backstepping.core.model import ModelDomainError
from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.core.pid import PidGains
from hydro_backstepping.core.reference import Excitation, Sine
from hydro_backstepping.nodes.topics import CONTROLLER_NODE, PLANT_NODE
from hydro_backstepping.sim.envelope import draw_rigs, plant_step, ranged_sensors, sized_model
from hydro_backstepping.sim.identification import RigRecord, identify
from hydro_backstepping.sim.plant import PistonFriction, PlantOptions, PlantTruth
from hydro_backstepping.sim.sensors import SensorOptions
from hydro_backstepping.sim.simulation import RigWarning, Scenario
from hydro_backstepping.tools import engine
from hydro_backstepping.tools.analysis import tracking_metrics
from hydro_backstepping.tools.identify import identified_parameters
from hydro_backstepping.tools.installed_files import config_file
from hydro_backstepping.tools.tune import DEFAULT_BUDGET, DIVERGED_ERROR, PENALTY, tune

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


def draw_departure(model, generator):
    """Return (truth, friction) of a true plant off ``model``, drawn from ``generator``.

    Each flow gain +-20 %, bulk modulus +-30 %, load mass +-20 %, each leakage x0.5-2, and
    Coulomb friction of 0.3-2 % of PS AP with a Stribeck peak 1.2-2 times it below 5-20 mm/s.
    """
    truth = PlantTruth(
        piston_flow_gain=generator.uniform(0.8, 1.2), rod_flow_gain=generator.uniform(0.8, 1.2),
        bulk_modulus=generator.uniform(0.7, 1.3), load_mass=generator.uniform(0.8, 1.2),
        internal_leakage=_log_uniform(generator, 0.5, 2.0),
        external_leakage=_log_uniform(generator, 0.5, 2.0))
    coulomb = generator.uniform(0.003, 0.02) * model.supply_pressure * model.piston_area
    friction = PistonFriction(coulomb=coulomb, breakaway=coulomb * generator.uniform(1.2, 2.0),
                              stribeck_velocity=generator.uniform(0.005, 0.02))
    return truth, friction


def draw_rig(seed, count, index):
    """Return (model, truth, friction, sensors) of rig ``index`` of ``count`` drawn from seed.

    Model and sensors are the envelope's rig; truth and friction, which only the plant knows,
    come from a generator of (seed, index) (:func:`draw_departure`).
    """
    rig = draw_rigs(count, seed)[index]
    truth, friction = draw_departure(rig.model, np.random.default_rng([seed, index]))
    return rig.model, truth, friction, rig.sensors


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
                            pid_gains=PidGains.for_model(model, PERIOD, model_feedforward=False),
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
                   'covered': estimate.covers(truths[name]),
                   'identified': estimate.identified, 'reason': estimate.reason}
            for name, estimate in found.estimates.items() if name in truths}
    return {'index': index, 'law': law,
            'hydraulic_frequency': RigFrequencies.of(model, PERIOD).hydraulic / (2.0 * math.pi),
            'bore': math.sqrt(4.0 * model.piston_area / math.pi),
            'stroke': model.cylinder_length - 2.0 * model.dead_length,
            'mass': model.load_mass, 'supply': model.supply_pressure,
            'parameters': rows, 'simulation_time': simulated - started,
            'identification_time': finished - simulated}


def summarise(rigs):
    """Per parameter: the rigs it was identified on, its |relative error| and coverage there.

    The error's median and worst and the intervals' coverage are over those rigs.  A rig
    where the parameter was not identified (the tool keeps the configured value and says
    why) counts apart; a rig whose identification failed counts as identified with an
    infinite error, uncovered.
    """
    fitted = [rig for rig in rigs if 'failed' not in rig]
    failed = len(rigs) - len(fitted)
    names = list(fitted[0]['parameters']) if fitted else []
    summary = {}
    for name in names:
        rows = [rig['parameters'][name] for rig in fitted
                if rig['parameters'][name]['identified']]
        errors = np.array([abs(row['error']) for row in rows] + [math.inf] * failed)
        counted = len(rows) + failed
        summary[name] = {
            'identified': counted, 'not_identified': len(rigs) - counted,
            'median_error': float(np.median(errors)) if counted else math.nan,
            'worst_error': float(errors.max()) if counted else math.nan,
            'coverage': sum(row['covered'] for row in rows) / counted if counted else math.nan,
            'target': TARGETS.get(name)}
    return summary


# The rigs of the tracking study: the default rig, and rigs its defaults were not tuned for
# (envelope.sized_model's arguments, or changes to the default model).
TRACKING_RIGS = {
    'default rig (20 kg)': {},
    'bore 50/28 mm, stroke 300 mm, 30 kg, 10 MPa': {
        'bore': 0.050, 'rod': 0.028, 'stroke': 0.3, 'mass': 30.0, 'supply': 10.0e6,
        'valve_speed': 0.4},
    'bore 63/36 mm, stroke 500 mm, 80 kg, 16 MPa': {
        'bore': 0.063, 'rod': 0.036, 'stroke': 0.5, 'mass': 80.0, 'supply': 16.0e6,
        'valve_speed': 0.4},
    'default cylinder, 200 kg load': {'load_mass': 200.0},
}
QUICK_TRACKING_RIGS = ('default rig (20 kg)',)
TRACKING_LAW = 'backstepping'  # the paper's law, on the gains its model gives
TRACKING_DURATION = 10.0  # [s] of the sine; the error counts after SETTLE
QUICK_TRACKING_DURATION = 3.0
SETTLE = 1.0  # [s]
TRACKING_TARGET = 1.5  # the identified model's RMS error over the true model's, at most
QUICK_TUNING = {'budget': 2, 'duration': 1.5}  # the tuner with --quick
TRACE_STEP = 5.0e-3  # [s] between the error samples kept for the plot
RUN_LABELS = {'true': 'true model', 'identified': 'identified model',
              'nominal': 'nominal model', 'identified, tuned': 'identified model, tuned gains'}


def tracking_rig(name):
    """Return (model, sensors) of the tracking study's rig ``name`` (:data:`TRACKING_RIGS`)."""
    changes = TRACKING_RIGS[name]
    if 'bore' in changes:
        model = sized_model(**changes)
        return model, ranged_sensors(model, seed=1)
    return ModelParameters().with_changes(**changes), SensorOptions()


def tracking_reference(model):
    """Return the sine of the tracking study on ``model``'s rig.

    About mid stroke over 0.4 of the half stroke, at the share of the valve's no-load speed
    that the default sine asks of the default rig: on the default rig, the default sine.
    """
    def speed(rig):
        capability = RigCapability.of(rig)
        return min(capability.extending_speed, capability.retracting_speed)

    default = Sine()
    share = 2.0 * math.pi * default.amplitude * default.frequency / speed(ModelParameters())
    low, high = model.stroke_limits
    amplitude = 0.2 * (high - low)
    return replace(default, amplitude=amplitude, offset=0.5 * (low + high),
                   frequency=share * speed(model) / (2.0 * math.pi * amplitude))


def rig_parameters(model, sensors, plant, reference, law=TRACKING_LAW):
    """Return the default parameter file with this rig's model, sensors, plant step and sine.

    What a user of the rig writes before an identification: the nominal model, no truth
    factors, no friction.
    """
    document = yaml.safe_load(config_file().read_text())
    shared = document['/**']['ros__parameters']
    shared.update({name: float(getattr(model, name))
                   for name in ModelParameters.__dataclass_fields__})
    plant_section = document[PLANT_NODE]['ros__parameters']
    plant_section.update(dataclasses.asdict(sensors), integration_step=plant.integration_step,
                         initial_piston_position=reference.offset)
    controller = document[CONTROLLER_NODE]['ros__parameters']
    controller['law'] = law
    controller['reference'] = {'kind': 'sine', **dataclasses.asdict(reference)}
    return yaml.safe_dump(document, sort_keys=False)


def track(scenario, duration):
    """Run ``scenario``; return its RMS and largest |e| after SETTLE [um], and a trace."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter('ignore', RigWarning)
            trajectory = scenario.run(duration)
    except ModelDomainError:
        return {'rms_um': math.inf, 'max_um': math.inf, 'lost': True, 'trace': []}
    error = trajectory.tracking_error
    metrics = tracking_metrics(trajectory.time, error, SETTLE)
    every = max(1, round(TRACE_STEP / scenario.control_period))
    lost = not math.isfinite(metrics['max_settled']) or metrics['max_settled'] > DIVERGED_ERROR
    return {'rms_um': 1e6 * metrics['rms_settled'], 'max_um': 1e6 * metrics['max_settled'],
            'lost': bool(lost), 'trace': [float(value) for value in error[::every]]}


def track_rig(job):
    """Identify a tracking rig from its excitation trial, then track on the true plant.

    ``job``: (seed, rig name, tuning budget, tuning duration [s], tracking duration [s]).
    The default law runs the rig's sine on the true plant with the gains of three models:
    the true one, the identified one and the nominal one (what the user knew before);
    with a budget, also with the gains the tuner finds on the identified parameter file.
    """
    seed, name, budget, tuning_duration, duration = job
    model, sensors = tracking_rig(name)
    index = list(TRACKING_RIGS).index(name)
    truth, friction = draw_departure(model, np.random.default_rng([seed, 1, index]))
    trial_law, record = excitation_trial(model, truth, friction, sensors)
    found = identify(record, model)
    identified = model.with_changes(**found.model_changes())
    reference = tracking_reference(model)
    base = Scenario(model=model, law=TRACKING_LAW, reference=reference,
                    plant=PlantOptions(integration_step=plant_step(model)), truth=truth,
                    friction=friction, sensors=sensors, control_period=PERIOD)
    scenarios = {'true': replace(base, controller_model=truth.apply(model)),
                 'identified': replace(base, controller_model=identified),
                 'nominal': base}
    result = {'rig': name, 'trial_law': trial_law, 'truth': dataclasses.asdict(truth),
              'friction': dataclasses.asdict(friction)}
    if budget:
        text = identified_parameters(rig_parameters(model, sensors, base.plant, reference),
                                     model, found)
        tuned = tune(text, TRACKING_LAW, budget, seed, tuning_duration, jobs=1,
                     progress=False)
        scenarios['identified, tuned'] = law_scenario(scenarios['identified'], TRACKING_LAW,
                                                      tuned['values'])
        result['tuning'] = {key: tuned[key] for key in (
            'values', 'defaults', 'cost_before', 'cost_after', 'budget', 'duration')}
        result['tuning']['stable_on_margins'] = tuned['cost_after'] < PENALTY
    result['runs'] = {label: track(scenario, duration) for label, scenario in scenarios.items()}
    true, known = result['runs']['true'], result['runs']['identified']
    result['ratio'] = (known['rms_um'] / true['rms_um']
                       if not (true['lost'] or known['lost']) else math.nan)
    return result


def run_tracking(names, seed, budget, tuning_duration, duration, place):
    """Run :func:`track_rig` on each rig of ``names`` on the engine ``place``."""
    return place.map(track_rig, [(seed, name, budget, tuning_duration, duration)
                                 for name in names], progress=True, label='tracking')


def run(rigs=20, seed=0, jobs=None, scheduler=None, tracking=tuple(TRACKING_RIGS),
        budget=DEFAULT_BUDGET, tuning_duration=6.0, tracking_duration=TRACKING_DURATION):
    """Identify ``rigs`` rigs and run the tracking study on the engine; return the report."""
    with engine.Engine(jobs, scheduler) as place:
        started = wall_clock.perf_counter()
        results = place.map(identify_rig, [(seed, rigs, index) for index in range(rigs)],
                            progress=True, label='identification')
        wall = wall_clock.perf_counter() - started
        tracked = run_tracking(tracking, seed, budget, tuning_duration, tracking_duration,
                               place)
        tracking_wall = wall_clock.perf_counter() - started - wall
        where = place.describe()
    heavy = [rig for rig in results if rig['mass'] >= HEAVY_MASS]
    return {'rigs': results, 'summary': summarise(results),
            'summary_heavy': summarise(heavy) if heavy else {}, 'heavy': len(heavy),
            'wall_time': wall,
            'failed': sum('failed' in rig for rig in results),
            'tracking': tracked, 'tracking_wall_time': tracking_wall,
            'tracking_duration': tracking_duration,
            'engine': where, 'seed': seed}


def _rms(run):
    return 'lost' if run['lost'] else f'{run["rms_um"]:.3g}'


def _moves(tuning):
    """Each gain the tuner moved by more than 1 %, as 'name x factor'."""
    factors = {name.removeprefix(f'{TRACKING_LAW}.'): value / tuning['defaults'][name]
               for name, value in tuning['values'].items()}
    return ', '.join(f'{name} x{factor:.2f}' for name, factor in factors.items()
                     if abs(factor - 1.0) > 0.01) or 'none'


def print_report(report):
    """Print the per-parameter tables (every rig, the heavy ones), the tracking, the times."""
    _print_summary(report['summary'],
                   f'Identification of {len(report["rigs"])} rigs (seed {report["seed"]}), '
                   f'{report["engine"]}, {report["wall_time"]:.0f} s')
    if report['summary_heavy']:
        _print_summary(report['summary_heavy'],
                       f'The {report["heavy"]} rigs of {HEAVY_MASS:g} kg and more')
    _print_not_identified(report['rigs'])
    failed = [rig for rig in report['rigs'] if 'failed' in rig]
    print_note(f'{len(report["rigs"])} rigs, {len(failed)} whose identification failed; wall time '
               f'{report["wall_time"]:.0f} s on {report["engine"]}')
    for rig in failed:
        print_note(f'rig {rig["index"]}: {rig["failed"]}')
    tracked = report['tracking']
    if not tracked:
        return
    tuned = 'identified, tuned' in tracked[0]['runs']
    print_table(f'Tracking on the true plant: {TRACKING_LAW} on the gains of each model, '
                f'RMS |e| after {SETTLE:g} s of {report["tracking_duration"]:g} s [um]',
                ['rig', 'excitation law', 'true model', 'identified', 'identified / true',
                 'nominal model', *(['identified, tuned'] if tuned else [])],
                [[rig['rig'], rig['trial_law'], _rms(rig['runs']['true']),
                  _rms(rig['runs']['identified']), f'{rig["ratio"]:.2f}',
                  _rms(rig['runs']['nominal']),
                  *([_rms(rig['runs']['identified, tuned'])] if tuned else [])]
                 for rig in tracked])
    if tuned:
        print_table(f'Tuning on the identified parameter file (tune, {TRACKING_LAW}), its own '
                    'cost [um]',
                    ['rig', 'candidates', 'configured', 'tuned', 'stable on every margin',
                     'gains moved (x default)'],
                    [[rig['rig'], str(rig['tuning']['budget']),
                      f'{rig["tuning"]["cost_before"]:.3g}',
                      f'{rig["tuning"]["cost_after"]:.3g}',
                      'yes' if rig['tuning']['stable_on_margins'] else 'no',
                      _moves(rig['tuning'])]
                     for rig in tracked])
    met = sum(rig['ratio'] <= TRACKING_TARGET for rig in tracked)
    print_note(f'identified / true within {TRACKING_TARGET:g}: {met} of {len(tracked)} rigs; '
               f'tracking study {report["tracking_wall_time"]:.0f} s on {report["engine"]}')

def _print_not_identified(rigs):
    """Print the rigs where a parameter of TARGETS was not identified, with the rig's size."""
    rows = []
    for rig in rigs:
        missing = [name for name in TARGETS if 'failed' not in rig
                   and not rig['parameters'][name]['identified']]
        if missing:
            rows.append([str(rig['index']), rig['law'], f'{1e3 * rig["bore"]:.0f}',
                         f'{rig["mass"]:.3g}', f'{1e-6 * rig["supply"]:.3g}',
                         ', '.join(missing)])
    if rows:
        print_table('Rigs where a scored parameter was not identified (the configured value '
                    'kept)', ['rig', 'excitation law', 'bore [mm]', 'load mass [kg]',
                              'supply [MPa]', 'not identified'], rows)

def _print_summary(summary, title):
    rows = []
    for name, entry in summary.items():
        target = entry['target']
        rows.append([name, f'{entry["identified"]} of '
                           f'{entry["identified"] + entry["not_identified"]}',
                     f'{100 * entry["median_error"]:.2f}',
                     f'{100 * entry["worst_error"]:.2f}',
                     f'{100 * entry["coverage"]:.0f}',
                     '' if target is None else f'{100 * target:.0f}'])
    print_table(f'{title}; error and coverage over the rigs where the parameter was identified',
                ['parameter', 'identified on', 'median |error| %', 'worst |error| %',
                 'coverage %', 'target %'], rows)


def plot_tracking(tracked, duration, path):
    """Write the tracking errors of every rig and model over time to the PNG ``path``."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(len(tracked), 1, figsize=(9, 2.4 * len(tracked)), sharex=True,
                                squeeze=False)
    for axis, rig in zip(axes[:, 0], tracked, strict=True):
        for label, run in rig['runs'].items():
            if run['trace']:
                time = np.arange(len(run['trace'])) * TRACE_STEP
                axis.plot(time, 1e6 * np.asarray(run['trace']), linewidth=0.8,
                          label=f'{RUN_LABELS[label]} ({_rms(run)} um RMS)')
        axis.set_title(rig['rig'], fontsize=9)
        axis.set_ylabel('e [um]')
        axis.axvspan(0.0, SETTLE, color='0.9')
        axis.legend(fontsize=7, loc='upper right')
        axis.set_xlim(0.0, duration)
    axes[-1, 0].set_xlabel('time [s]')
    figure.suptitle(f'{TRACKING_LAW} on the true plant, on the gains of each model', fontsize=10)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def _options(parser):
    parser.add_argument('--rigs', type=int, default=None,
                        help=f'rigs identified (default {RIGS}; --quick: {QUICK_RIGS}; 0: none)')
    parser.add_argument('--seed', type=int, default=0, help='seed of the rigs (default 0)')
    parser.add_argument('--budget', type=int, default=None,
                        help=f'tuner candidates per tracking rig (default {DEFAULT_BUDGET}; '
                             f'--quick: {QUICK_TUNING["budget"]}; 0: no tuning)')
    engine.add_arguments(parser)


def measure(arguments):
    """Identify the rigs and run the tracking study on the engine, print; return the report.

    With ``--markdown`` the tracking errors are plotted beside the page
    (``identification-tracking.png``).
    """
    quick = arguments.quick
    rigs = arguments.rigs if arguments.rigs is not None else QUICK_RIGS if quick else RIGS
    budget = (arguments.budget if arguments.budget is not None
              else QUICK_TUNING['budget'] if quick else DEFAULT_BUDGET)
    duration = QUICK_TRACKING_DURATION if quick else TRACKING_DURATION
    report = run(rigs, arguments.seed, arguments.jobs, arguments.scheduler,
                 QUICK_TRACKING_RIGS if quick else tuple(TRACKING_RIGS), budget,
                 QUICK_TUNING['duration'] if quick else 6.0, duration)
    print_report(report)
    if arguments.markdown is not None and report['tracking']:
        path = arguments.markdown.parent / 'identification-tracking.png'
        path.parent.mkdir(parents=True, exist_ok=True)
        plot_tracking(report['tracking'], duration, path)
        print_note(f'![Tracking error on the true plant]({path.name})')
    return report


def main(argv=None):
    """Run the identification benchmark from its command line."""
    return command_line('identification', __doc__, measure, argv,
                        quick=f'{QUICK_RIGS} rigs; tracking on the default rig, 2 tuner '
                              'candidates', options=_options)
