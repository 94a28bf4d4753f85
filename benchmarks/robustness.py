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

Laws: the paper's ``backstepping`` (weighted) and ``backstepping_paper`` (unit weights),
``pid`` (no feedforward), ``pid_feedforward`` (the same with the model's feedforward,
``pid.model_feedforward``), and the extended laws ``backstepping_integral``,
``backstepping_adaptive``, ``backstepping_observer`` and ``backstepping_predictive`` (with its
estimator, its record in ``core.laws``), each on the gains the controller derives from the
model and the control period (its parameter groups' defaults, :func:`law_scenario`);
``<law>_tuned`` runs a law with the values of the last tuning run.

Tuning (``--tune``): the package's tuner, :func:`hydro_backstepping.tools.tune.tune` (Optuna's
CMA-ES, seeded; the same margins and budget for every law), tunes each law of
:data:`TUNED_LAWS` on the default trial's parameter file (``config/default.yaml``: the
``nominal`` case's rig, sensors and sine) running that law (:func:`law_parameters`), over the
law's parameter groups (``backstepping.*``, ``pid.*``, ``extension.*``: every positive gain,
from a quarter to four times its model-derived default).  A candidate costs its nominal RMS
error after 1 s of a 6 s run, and must stay stable with the plant's flow gains halved and
doubled and with one more period of command delay (``tune.MARGINS``).  The generations run on
the engine (:mod:`hydro_backstepping.tools.engine`) with the benchmark's runs.  The tuned
values then run every case as ``<law>_tuned``; :data:`TUNED` holds those of the last full
tuning run (its date and results in docs/benchmarks/robustness.md), so that the benchmark
without ``--tune`` runs them.

Metrics: RMS and max |e| after ``settle`` (1 s), the fraction of steps at the force limit
(+-F_max), the least margin of (27) over the steps where the law ran, and ``diverged`` when
the error ever exceeds ``DIVERGED_ERROR`` or the simulation leaves the model's domain.

Run ``python -m benchmarks robustness [--quick] [--tune] [--budget N] [--jobs N]
[--scheduler ADDRESS] [--output F.json] [--markdown [FILE]]`` (``--quick``: 0.5 s runs of two
cases; with ``--tune``, 2 candidates of 1.5 s runs per law).
"""

from dataclasses import replace
import math
import time as wall_clock

import numpy as np
import yaml

from benchmarks.report import command_line, print_note, print_table
from hydro_backstepping.core.laws import EXTENDED_LAWS
from hydro_backstepping.core.model import ModelDomainError
from hydro_backstepping.nodes.controller_parameters import controller_groups
from hydro_backstepping.nodes.topics import CONTROLLER_NODE
from hydro_backstepping.sim.plant import PistonFriction, PlantTruth
from hydro_backstepping.sim.simulation import Scenario, simulate
from hydro_backstepping.tools import engine
from hydro_backstepping.tools import tune as tuner
from hydro_backstepping.tools.analysis import tracking_metrics
from hydro_backstepping.tools.installed_files import config_file
from hydro_backstepping.tools.trial import trial_parameters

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

# The laws the tuner tunes: each runs every case with its tuned values as ``<law>_tuned``.
TUNED_LAWS = ('pid_feedforward', 'backstepping', *EXTENDED_LAWS)
# The last full tuning run (``--tune``, default budget; docs/benchmarks/robustness.md): per
# law, the tuned value of every parameter the tuner moved, by its dotted name (none: no
# candidate beat the defaults on every margin).
TUNED = {
    'pid_feedforward': {
        'pid.proportional': 4056.432136750502,
        'pid.integral': 1274544.916352814,
        'pid.derivative': 5.472946907442482,
        'pid.derivative_filter_time': 0.0026083155772891058,
        'pid.output_limit': 61.88224252542751,
        'pid.velocity_feedforward_asymmetry': 0.09667903896548594,
    },
    'backstepping': {
        'backstepping.alpha': 203.9149947736886,
        'backstepping.k1': 3083.303351338417,
        'backstepping.k2': 215.37594255826934,
        'backstepping.k3': 70.73013431003302,
        'backstepping.k4': 235.135531320867,
        'backstepping.coupling_force': 398.7085364480879,
        'backstepping.coupling_spool': 290.13948643712615,
        'backstepping.coupling_velocity': 640.5094186887278,
    },
    'backstepping_integral': {},
    'backstepping_adaptive': {},
    'backstepping_observer': {},
    'backstepping_predictive': {
        'backstepping.alpha': 392.17462191626976,
        'backstepping.k1': 10947.320635348948,
        'backstepping.k2': 165.60915810200515,
        'backstepping.k3': 81.89672982068126,
        'backstepping.k4': 124.22750854417501,
        'backstepping.coupling_force': 731.2394902902555,
        'backstepping.coupling_spool': 562.0168347309478,
        'backstepping.coupling_velocity': 538.2262483813714,
        'extension.integral': 28525.92279004785,
        'extension.flow_ratio_rate': 0.0006217619312781737,
        'extension.flow_ratio_min': 0.7083952179127577,
        'extension.flow_ratio_max': 2.273115457959687,
        'extension.load_force_rate': 1684.3715068302774,
        'extension.load_force_bound': 1054.974662524931,
        'extension.friction_rate': 9911.1571318283,
        'extension.friction_bound': 1110.6907984603865,
        'extension.friction_velocity': 0.0022282825288930837,
    },
}
QUICK_TUNING = {'budget': 2, 'duration': 1.5}  # per law, with --quick --tune
TUNING_DURATION = 6.0  # [s] per run while tuning
DIVERGED_ERROR = tuner.DIVERGED_ERROR  # [m] any larger |e| after the ramp counts as diverged


def controller_law(law):
    """Return the controller's law of a benchmark law ('pid_feedforward' is the PID)."""
    return 'pid' if law == 'pid_feedforward' else law


def law_parameters(law):
    """Return the default trial's parameter file running ``law``, as ``trial --law`` does.

    The predictive law gets its estimator options (its record in ``core.laws``), the PID with
    feedforward ``pid.model_feedforward: true``.
    """
    document = yaml.safe_load(trial_parameters(config_file(), law=controller_law(law)))
    if controller_law(law) == 'pid':
        controller = document[CONTROLLER_NODE]['ros__parameters']
        controller.setdefault('pid', {})['model_feedforward'] = law == 'pid_feedforward'
    return yaml.safe_dump(document, sort_keys=False)


def law_scenario(scenario, law, values=None):
    """``scenario`` running ``law`` with the controller's parameter values ``values``.

    ``values`` maps dotted parameter names (``backstepping.alpha``, ``pid.proportional``,
    ``extension.integral``, as the tuner writes them) to values; the others take the
    defaults the controller derives from the scenario's model and control period, and the
    gains are built by the controller's own parameter groups.
    """
    groups = controller_groups(scenario.controller_model or scenario.model,
                               scenario.control_period)
    given = {**(values or {}), 'pid.model_feedforward': law == 'pid_feedforward'}
    tuning, pid, extension = (group.checked(group.values(given)) for group in (
        groups.backstepping, groups.pid, groups.extension))
    return replace(scenario, law=controller_law(law),
                   backstepping_gains=tuning.gains(scenario.controller_model or scenario.model),
                   pid_gains=pid, extension_gains=extension)


def run_case(job):
    """Simulate one (case, law, scenario, duration, settle); return its metrics, errors in um."""
    name, law, scenario, duration, settle = job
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


def moved(result):
    """Return the tuned values of a tuner's result that differ from their defaults."""
    return {name: value for name, value in result['values'].items()
            if not math.isclose(value, result['defaults'][name], rel_tol=1e-3)}


def tune_laws(place, budget, duration, seed=0):
    """Tune every law of :data:`TUNED_LAWS` with the package's tuner on ``place``.

    Returns
    -------
    dict
        Per law: the tuner's result (``values``, ``defaults``, ``cost_before``,
        ``cost_after`` [um], ``history``).
    """
    results = {}
    for law in TUNED_LAWS:
        result = tuner.tune(law_parameters(law), controller_law(law), budget, seed, duration,
                            place=place)
        results[law] = result
        print(f'tuned {law}: nominal RMS {result["cost_before"]:.3g} -> '
              f'{result["cost_after"]:.3g} um in {len(result["history"])} candidates',
              flush=True)
    return results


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


def run(quick=False, tune_laws_first=False, jobs=None, scheduler=None, budget=None):
    """Run the benchmark (and the tuning if asked) and print its tables; return the report."""
    duration, settle = (0.5, 0.25) if quick else (10.0, 1.0)
    tuning_budget, tuning_duration = (
        (QUICK_TUNING['budget'], QUICK_TUNING['duration']) if quick
        else (tuner.DEFAULT_BUDGET, TUNING_DURATION))
    tuning_budget = budget or tuning_budget
    started = wall_clock.perf_counter()
    tuned, tuning = dict(TUNED), {}
    with engine.Engine(jobs, scheduler) as place:
        if tune_laws_first:
            tuning = tune_laws(place, tuning_budget, tuning_duration)
            tuned = {law: moved(result) for law, result in tuning.items()}
        tuning_time = wall_clock.perf_counter() - started
        outcomes = place.map(run_case, [(*run, duration, settle)
                                        for run in build_runs(quick, tuned)],
                             progress=True, label='robustness')
        where = place.describe()
    cases = []
    for outcome in outcomes:
        if not cases or cases[-1]['name'] != outcome['case']:
            cases.append({'name': outcome['case'], 'laws': {}})
        cases[-1]['laws'][outcome['law']] = {key: value for key, value in outcome.items()
                                            if key not in ('case', 'law')}
    report = {'benchmark': 'robustness', 'quick': quick, 'duration_s': duration,
              'settle_s': settle, 'engine': where, 'cases': cases, 'tuned': tuned,
              'tuning': tuning, 'tuning_budget': tuning_budget if tuning else None,
              'ratios': ratios(cases), 'tuning_time_s': tuning_time if tuning else None,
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
    for law, result in tuning.items():
        print_note(f'{law} tuned ({result["budget"]} candidates, seed {result["seed"]}, '
                   f'{result["duration"]:g} s runs): nominal RMS {result["cost_before"]:.4g} '
                   f'-> {result["cost_after"]:.4g} um; ' + ', '.join(
                       f'{name} {value:.4g} (default {result["defaults"][name]:.4g})'
                       for name, value in moved(result).items()))
    if not tuning:
        print_note('tuned laws: the values of the last tuning run (TUNED in '
                   'benchmarks/robustness.py)')
    print_note(f'wall time {report["wall_time_s"]:.1f} s on {where}'
               + (f', of which tuning {tuning_time:.1f} s' if tuning else ''))
    return report


def _options(parser):
    parser.add_argument('--tune', action='store_true',
                        help="tune every law first with the package's tuner (tools/tune.py)")
    parser.add_argument('--budget', type=int, default=None,
                        help=f'candidates per law with --tune (default {tuner.DEFAULT_BUDGET}; '
                             f'--quick: {QUICK_TUNING["budget"]})')
    engine.add_arguments(parser)


def main(argv=None):
    """Command line: ``python -m benchmarks robustness [--quick] [--tune] [--jobs N] ...``."""
    return command_line(
        'robustness', __doc__,
        lambda arguments: run(arguments.quick, arguments.tune, arguments.jobs,
                              arguments.scheduler, arguments.budget), argv,
        quick='0.5 s runs of two cases (smoke test)', options=_options)


if __name__ == '__main__':
    main()
