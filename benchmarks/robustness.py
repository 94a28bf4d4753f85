"""Robustness benchmark: every law on plants that depart from the controller's model.

Offline (no ROS), 1 kHz zero-order hold, the default realistic sensors and the default
0.05 m / 0.5 Hz sine about mid stroke; the controller always holds the shared model, and only
the plant is wrong (:class:`~hydro_backstepping.sim.plant.PlantTruth`,
:class:`~hydro_backstepping.sim.plant.PistonFriction`) or the loop slower or late:

- ``nominal``: the true plant with the model's parameters;
- ``flow_gain_+20`` / ``-20``: both metering edges' flow gains kP, kR off by +-20 %;
- ``bulk_modulus_+20`` / ``-20``, ``load_mass_+20`` / ``-20``: beta_e, mL off by +-20 %;
- ``coulomb_100``: 100 N of Coulomb friction on the piston (smoothed over 1 mm/s);
- ``stribeck_300_450``: 300 N Coulomb, 450 N breakaway, Stribeck speed 10 mm/s;
- ``delay_1``: one control period of command delay;
- ``rate_250``, ``rate_500``, ``rate_2000``: the loop at 250 Hz, 500 Hz and 2 kHz.

Laws: the paper's ``backstepping`` (weighted) and ``backstepping_paper`` (unit weights) with
their default gains, ``pid`` (default feedback, no feedforward), ``pid_feedforward`` (the same
with the model's feedforward, ``PidGains(model_feedforward=True)``), and the extended laws
``backstepping_integral``, ``backstepping_adaptive``, ``backstepping_observer`` and
``backstepping_predictive`` with their default gains (the predictive law with its estimator,
its record in ``core.laws``); ``<law>_tuned`` runs a law with the knobs of the last
tuning run.

Tuning (``--tune``; the same method, margins and budget for every law).  Coordinate search in
log scale over each law's knobs (:data:`KNOBS`), from its defaults: each knob in turn is tried
at x2^s and x2^-s of its best value, a move is kept when it lowers the RMS error of the
``nominal`` case (6 s runs, after 1 s) and the candidate passes the margins; after a round
without a move s halves (1, 1/2, 1/4).  Budget: ``TUNING_BUDGET`` candidate evaluations per
law.  Margins: the loop must stay stable (|e| bounded by ``DIVERGED_ERROR``, fewer than
``SATURATED_FRACTION`` of the steps at the force limit) with the plant's flow gains halved and
doubled (6 dB of valve gain either way: supply pressure and load move it in service) and with
one more period of command delay.  The observers' bandwidths are knobs of every law (the PID
sees the estimated position too; for the predictive law the piston bandwidth, the spool's drift
density and the pressure correction), and the smoothing gamma of (19)-(20) one of every
backstepping law: the true orifices have none, so it only shapes the controller's model.
:data:`TUNED_MOVES` holds the result of the last tuning run (its date and results in
docs/benchmarks/history.md, "Robustness").

Metrics: RMS and max |e| after ``settle`` (1 s), the fraction of steps at the force limit
(+-F_max), the least margin of (27) over the steps where the law ran, and ``diverged`` when
the error ever exceeds ``DIVERGED_ERROR`` or the simulation leaves the model's domain.

Run ``python -m benchmarks robustness [--quick] [--tune] [--jobs N] [--output F.json]
[--markdown [FILE]]``.
"""

from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import replace
import math
import os
import time as wall_clock

import numpy as np

from benchmarks.report import command_line, print_note, print_table
from hydro_backstepping.core.backstepping import DEFAULT_ALPHA, BacksteppingGains
from hydro_backstepping.core.estimation import EstimatorOptions
from hydro_backstepping.core.extensions import ExtensionGains
from hydro_backstepping.core.laws import EXTENDED_LAWS, REGISTRY
from hydro_backstepping.core.model import ModelDomainError
from hydro_backstepping.core.parameters import ModelParameters
from hydro_backstepping.core.pid import PidGains
from hydro_backstepping.sim.plant import PistonFriction, PlantTruth
from hydro_backstepping.sim.simulation import Scenario, simulate
from hydro_backstepping.tools.analysis import tracking_metrics

CASES = {
    'nominal': {},
    'flow_gain_+20': {'truth': PlantTruth(piston_flow_gain=1.2, rod_flow_gain=1.2)},
    'flow_gain_-20': {'truth': PlantTruth(piston_flow_gain=0.8, rod_flow_gain=0.8)},
    'bulk_modulus_+20': {'truth': PlantTruth(bulk_modulus=1.2)},
    'bulk_modulus_-20': {'truth': PlantTruth(bulk_modulus=0.8)},
    'load_mass_+20': {'truth': PlantTruth(load_mass=1.2)},
    'load_mass_-20': {'truth': PlantTruth(load_mass=0.8)},
    'coulomb_100': {'friction': PistonFriction(coulomb=100.0)},
    'stribeck_300_450': {'friction': PistonFriction(coulomb=300.0, breakaway=450.0)},
    'delay_1': {'command_delay': 1},
    'rate_250': {'control_period': 1.0 / 250.0},
    'rate_500': {'control_period': 1.0 / 500.0},
    'rate_2000': {'control_period': 1.0 / 2000.0},
}
QUICK_CASES = ('nominal', 'flow_gain_+20')
BASE_LAWS = ('backstepping', 'backstepping_paper', 'pid', 'pid_feedforward', *EXTENDED_LAWS)
BACKSTEPPING_FAMILY = ('backstepping', 'backstepping_paper', *EXTENDED_LAWS)

# Knobs the tuner moves, per law; every value is a positive number tuned in log scale.
_OBSERVER_KNOBS = ('piston_bandwidth', 'spool_bandwidth')
_BACKSTEPPING_KNOBS = ('rate', 'coupling', 'flow_smoothing', *_OBSERVER_KNOBS)
# The predictive law runs with the model-trusting estimator: a Kalman spool observer (its
# drift density replaces the spool bandwidth) and pressures filtered through the model.
_PREDICTIVE_KNOBS = ('rate', 'coupling', 'flow_smoothing', 'piston_bandwidth',
                     'spool_drift_density', 'pressure_correction', 'integral',
                     'flow_ratio_rate')
KNOBS = {
    'pid_feedforward': ('proportional', 'integral', 'derivative', *_OBSERVER_KNOBS),
    'backstepping': _BACKSTEPPING_KNOBS,
    'backstepping_integral': (*_BACKSTEPPING_KNOBS, 'integral'),
    'backstepping_adaptive': (*_BACKSTEPPING_KNOBS, 'integral', 'flow_ratio_rate'),
    'backstepping_observer': (*_BACKSTEPPING_KNOBS, 'integral', 'flow_ratio_rate'),
    'backstepping_predictive': _PREDICTIVE_KNOBS,
}
# The last tuning run (``--tune``, full budget; docs/benchmarks/): each knob's move from its
# default, in powers of two (the search steps by 2^(+-s)), so that the run reproduces exactly.
TUNED_MOVES = {
    'pid_feedforward': {'proportional': 0.5, 'integral': 0.5, 'derivative': 0.75,
                        'piston_bandwidth': 0.5},
    'backstepping': {'rate': 0.5, 'flow_smoothing': 1.5, 'piston_bandwidth': 2.5,
                     'spool_bandwidth': 2.5},
    'backstepping_integral': {'flow_smoothing': 3.0, 'piston_bandwidth': 4.0,
                              'spool_bandwidth': 4.0, 'integral': -1.0},
    'backstepping_adaptive': {},
    'backstepping_observer': {'flow_smoothing': 3.0, 'piston_bandwidth': 3.0,
                              'spool_bandwidth': 3.0, 'flow_ratio_rate': 1.0},
    'backstepping_predictive': {'rate': -1.0, 'flow_smoothing': 3.0, 'piston_bandwidth': 2.0,
                                'spool_drift_density': -1.0, 'pressure_correction': -2.0,
                                'flow_ratio_rate': -1.0},
}
TUNING_BUDGET = 48  # candidate evaluations per law
TUNING_DURATION = 6.0  # [s] per run while tuning
SATURATED_FRACTION = 0.01  # a stable loop spends fewer of its steps at +-F_max (margins)
DIVERGED_ERROR = 5.0e-3  # [m] any larger |e| after the ramp counts as diverged


def default_knobs(law):
    """Return the package defaults of a law's knobs (what ``<law>`` runs untuned)."""
    pid, extension = PidGains(), ExtensionGains()
    estimator = EstimatorOptions()
    values = {'rate': DEFAULT_ALPHA, 'coupling': 500.0,
              'flow_smoothing': ModelParameters().flow_smoothing,
              'piston_bandwidth': estimator.piston_bandwidth,
              'spool_bandwidth': estimator.spool_bandwidth,
              'integral': extension.integral, 'flow_ratio_rate': extension.flow_ratio_rate,
              'proportional': pid.proportional, 'derivative': pid.derivative,
              **REGISTRY['backstepping_predictive'].estimator_options}
    if law == 'pid_feedforward':
        values['integral'] = pid.integral
    return {knob: values[knob] for knob in KNOBS[law]}


def tuned_knobs(law):
    """Return the knobs of the last tuning run (:data:`TUNED_MOVES`) for ``law``."""
    moves = TUNED_MOVES[law]
    return {knob: value * 2.0 ** moves.get(knob, 0.0)
            for knob, value in default_knobs(law).items()}


def law_scenario(scenario, law, knobs=None):
    """``scenario`` running ``law`` ('pid_feedforward' included) with the given knobs."""
    name = 'pid' if law == 'pid_feedforward' else law
    scenario = replace(scenario, law=name)
    if law == 'pid_feedforward':
        scenario = replace(scenario, pid_gains=PidGains(model_feedforward=True))
    if not knobs:
        if law != 'backstepping_predictive':
            return scenario
        knobs = default_knobs(law)  # its estimator is part of the law
    options = scenario.estimator_options()
    estimator = replace(options, piston_bandwidth=knobs['piston_bandwidth'],
                        spool_bandwidth=knobs.get('spool_bandwidth', options.spool_bandwidth))
    if 'spool_drift_density' in knobs:
        estimator = replace(estimator, spool_drift_density=knobs['spool_drift_density'],
                            pressure_correction=min(1.0, knobs['pressure_correction']))
    if law == 'pid_feedforward':
        return replace(scenario, estimator=estimator, pid_gains=replace(
            scenario.pid_gains, proportional=knobs['proportional'],
            integral=knobs['integral'], derivative=knobs['derivative']))
    rate, coupling = knobs['rate'], knobs['coupling']
    # gamma of (19)-(20) is the controller's alone: the true plant's orifices have none
    believed = (scenario.controller_model or scenario.model).with_changes(
        flow_smoothing=knobs['flow_smoothing'])
    gains = BacksteppingGains.from_rates(believed, rate, (rate,) * 4, (coupling,) * 3)
    extension = scenario.extension_gains or ExtensionGains.for_model(believed,
                                                                     scenario.control_period)
    if 'integral' in knobs:
        extension = replace(extension, integral=knobs['integral'])
    if 'flow_ratio_rate' in knobs:
        extension = replace(extension, flow_ratio_rate=knobs['flow_ratio_rate'])
    return replace(scenario, controller_model=believed, estimator=estimator,
                   backstepping_gains=gains, extension_gains=extension)


def run_case(name, law, scenario, duration, settle):
    """Simulate one (case, law) and return its metrics, errors in um."""
    controller, plant, sensors = scenario.build()
    result = {'case': name, 'law': law}
    try:
        trajectory = simulate(controller, plant, sensors, duration, scenario.command_delay)
    except ModelDomainError:
        return {**result, 'rms_um': math.nan, 'max_um': math.nan, 'limited_fraction': math.nan,
                'min_pressure_margin': math.nan, 'diverged': True}
    error = trajectory.tracking_error
    metrics = tracking_metrics(trajectory.time, error, settle)
    ran = trajectory.status_signal('fault') == 0.0
    margins = trajectory.status_signal('pressure_margin')[ran]
    limit = scenario.model.solenoid_force_limit
    limited = np.abs(trajectory.status_signal('force')) >= limit * (1.0 - 1e-9)
    settled = trajectory.time >= settle
    diverged = (not np.all(np.isfinite(error))
                or float(np.max(np.abs(error[settled]))) > DIVERGED_ERROR)
    return {**result, 'rms_um': 1e6 * metrics['rms_settled'],
            'max_um': 1e6 * metrics['max_settled'],
            'limited_fraction': float(np.mean(limited)),
            'min_pressure_margin': float(np.min(margins)) if margins.size else math.nan,
            'diverged': bool(diverged)}


def _stable(law, knobs, scenario, duration):
    """Whether a law with these knobs stays stable on ``scenario`` (a margin test)."""
    outcome = run_case('margin', law, law_scenario(scenario, law, knobs), duration, 1.0)
    return not outcome['diverged'] and outcome['limited_fraction'] < SATURATED_FRACTION


def margin_scenarios():
    """Return the plants a tuned law must stay stable on: valve gain x0.5, x2, more delay."""
    return (Scenario(truth=PlantTruth(piston_flow_gain=0.5, rod_flow_gain=0.5)),
            Scenario(truth=PlantTruth(piston_flow_gain=2.0, rod_flow_gain=2.0)),
            Scenario(command_delay=1))


def tune(law, budget=TUNING_BUDGET, duration=TUNING_DURATION):
    """Tune one law by the module's coordinate search; return (knobs, cost [um], history)."""
    best = default_knobs(law)

    def cost(knobs):
        outcome = run_case('nominal', law, law_scenario(Scenario(), law, knobs), duration, 1.0)
        return math.inf if outcome['diverged'] else outcome['rms_um']

    best_cost, spent, history = cost(best), 1, []
    step = 1.0
    while spent < budget and step >= 0.25:
        moved = False
        for knob in KNOBS[law]:
            for sign in (1.0, -1.0):
                if spent >= budget:
                    break
                candidate = {**best, knob: best[knob] * 2.0 ** (sign * step)}
                value = cost(candidate)
                spent += 1
                accepted = value < best_cost and all(
                    _stable(law, candidate, plant, duration) for plant in margin_scenarios())
                history.append({'knobs': candidate, 'rms_um': value, 'accepted': accepted})
                if accepted:
                    best, best_cost, moved = candidate, value, True
                    break
        if not moved:
            step *= 0.5
    return best, best_cost, history


def build_runs(quick, tuned):
    """Return the (case, law label, scenario) triples to run."""
    names = QUICK_CASES if quick else tuple(CASES)
    runs = []
    for name in names:
        case = Scenario(**CASES[name])
        for law in BASE_LAWS:
            runs.append((name, law, law_scenario(case, law)))
        for law, knobs in tuned.items():
            runs.append((name, f'{law}_tuned', law_scenario(case, law, knobs)))
    return runs


def ratios(cases, reference='pid_feedforward_tuned'):
    """Per case: the best backstepping-family law and its RMS over ``reference``'s RMS."""
    out = {}
    for case in cases:
        laws = case['laws']
        family = {law: result['rms_um'] for law, result in laws.items()
                  if law.removesuffix('_tuned') in BACKSTEPPING_FAMILY
                  and not result['diverged']}
        if not family or reference not in laws:
            continue
        best = min(family, key=family.get)
        out[case['name']] = {'best_law': best, 'rms_um': family[best],
                             'reference_rms_um': laws[reference]['rms_um'],
                             'ratio': family[best] / laws[reference]['rms_um']}
    return out


def cell(result):
    """Table cell 'RMS / max' in um, or 'diverged'."""
    if result['diverged'] or not math.isfinite(result['rms_um']):
        return 'diverged'
    return f'{result["rms_um"]:.3g} / {result["max_um"]:.3g}'


def run(quick=False, tune_laws=False, jobs=None):
    """Run the benchmark (and the tuning if asked) and print its tables; return the report."""
    jobs = jobs or min(4, os.cpu_count() or 1)
    duration, settle = (0.5, 0.25) if quick else (10.0, 1.0)
    started = wall_clock.perf_counter()
    tuned, tuning = {law: tuned_knobs(law) for law in KNOBS}, {}
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        if tune_laws:
            budget = 3 if quick else TUNING_BUDGET
            futures = {law: pool.submit(tune, law, budget, 1.5 if quick else TUNING_DURATION)
                       for law in KNOBS}
            for law, future in futures.items():
                knobs, cost, history = future.result()
                tuned[law] = knobs
                tuning[law] = {'default': default_knobs(law), 'tuned': knobs,
                               'nominal_rms_um': cost, 'evaluations': len(history) + 1,
                               'history': history}
                print(f'tuned {law}: nominal RMS {cost:.3g} um after {len(history) + 1} '
                      f'evaluations ({wall_clock.perf_counter() - started:.0f} s)', flush=True)
        futures = [pool.submit(run_case, name, law, scenario, duration, settle)
                   for name, law, scenario in build_runs(quick, tuned)]
        for done, _ in enumerate(as_completed(futures), 1):
            if done % 20 == 0 or done == len(futures):
                print(f'{done} of {len(futures)} runs '
                      f'({wall_clock.perf_counter() - started:.0f} s)', flush=True)
        outcomes = [future.result() for future in futures]
    cases = []
    for outcome in outcomes:
        if not cases or cases[-1]['name'] != outcome['case']:
            cases.append({'name': outcome['case'], 'laws': {}})
        cases[-1]['laws'][outcome['law']] = {key: value for key, value in outcome.items()
                                            if key not in ('case', 'law')}
    report = {'benchmark': 'robustness', 'quick': quick, 'duration_s': duration,
              'settle_s': settle, 'cpu_count': os.cpu_count(), 'jobs': jobs,
              'cases': cases, 'tuned': tuned, 'tuning': tuning, 'ratios': ratios(cases),
              'wall_time_s': wall_clock.perf_counter() - started}
    laws = list(cases[0]['laws'])
    print_table(f'RMS / max error after {settle:g} s of {duration:g} s runs [um]',
                ['case', *laws], [[case['name'], *(cell(case['laws'][law]) for law in laws)]
                                  for case in cases])
    print_table('Steps at the force limit [%] / least margin of (27)', ['case', *laws],
                [[case['name'], *(f'{100 * case["laws"][law]["limited_fraction"]:.1f} / '
                                  f'{case["laws"][law]["min_pressure_margin"]:.2f}'
                                  for law in laws)] for case in cases])
    print_table('Best backstepping-family law against the tuned PID with feedforward',
                ['case', 'best law', 'RMS [um]', 'PID+FF tuned [um]', 'ratio'],
                [[name, item['best_law'], f'{item["rms_um"]:.3g}',
                  f'{item["reference_rms_um"]:.3g}', f'{item["ratio"]:.2f}']
                 for name, item in report['ratios'].items()])
    for law, knobs in tuned.items():
        print_note(f'{law}: ' + ', '.join(f'{knob} {value:.4g} (default {default:.4g})'
                                     for (knob, value), default in zip(
                                         knobs.items(), default_knobs(law).values(),
                                         strict=True)))
    print_note(f'wall time {report["wall_time_s"]:.1f} s')
    return report


def _options(parser):
    parser.add_argument('--tune', action='store_true',
                        help='tune every law first (coordinate search, same margins and budget)')
    parser.add_argument('--jobs', type=int, default=None,
                        help='worker processes (default: the CPU count, at most 4)')


def main(argv=None):
    """Command line: ``python -m benchmarks robustness [--quick] [--tune] [--jobs N] ...``."""
    return command_line(
        'robustness', __doc__,
        lambda arguments: run(arguments.quick, arguments.tune, arguments.jobs), argv,
        quick='0.5 s runs of two cases (smoke test)', options=_options)


if __name__ == '__main__':
    main()
