"""Tracking benchmark: backstepping against PID on the offline simulator.

Cases (every law on each):

- ``matched_ideal``: the plant is the controller's model, ideal sensors;
- ``true_realistic``: the default true plant with the realistic sensors;
- ``perturbed_<seed>``: as ``true_realistic``, but the controller's load mass, bulk modulus,
  flow gains and leakages are each off by 10-20 % (sign and size drawn per parameter);
- ``delay_1``: as ``true_realistic`` with one control period of command delay;
- ``sine_1hz``, ``sine_2hz``, ``sine_2hz_25mm``, ``multisine``, ``point_to_point``: other
  references on ``true_realistic`` (which itself runs the 0.05 m, 0.5 Hz sine).

The valve fully open (ks z_max of solenoid force) moves the piston at about
ks z_max / Kv = 0.38 m/s in steady motion
(:func:`~hydro_backstepping.core.pid.nominal_velocity_gains` with the defaults); each trial
reports the peak reference velocity beside it.  The 0.05 m sine at 2 Hz asks for 0.63 m/s,
beyond what the valve can deliver, so ``sine_2hz_25mm`` halves its amplitude.

Laws: ``backstepping`` (weighted, default gains), ``backstepping_paper``, ``pid`` (default
gains, no feedforward) and ``pid_feedforward`` (the same with Kv the mean of the nominal
extending and retracting valve gains of the controller's model and Ka = Kv bs / ks for the
spool lag, as the :mod:`hydro_backstepping.core.pid` docstring derives them).

Metrics: RMS and max |e| after ``settle`` (the reference's 1 s ramp), and over the whole run
the peak |u|, the peak gamma |z| (condition (59)), the lowest pressure margin of (27) over the
steps where the law ran, and the number of steps it refused.  A matched plant that leaves the
model's domain stops the trial; it is reported as diverged at that time.  The rate sweep
halves the backstepping loop's rate from 2 kHz and reports the lowest rate that still tracks.

Run ``python -m benchmarks tracking [--quick] [--jobs N] [--output PATH] [--markdown [FILE]]``.
"""

from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
import math
import os
import random
import time as wall_clock

import numpy as np

from benchmarks.report import command_line, print_note, print_table
from hydro_backstepping.core.model import ModelDomainError
from hydro_backstepping.core.pid import PidGains, nominal_velocity_gains
from hydro_backstepping.core.reference import MultiSine, PointToPoint, Sine
from hydro_backstepping.sim.plant import PlantOptions
from hydro_backstepping.sim.sensors import SensorOptions
from hydro_backstepping.sim.simulation import Scenario, simulate
from hydro_backstepping.tools.analysis import tracking_metrics

LAW_VARIANTS = ('backstepping', 'backstepping_paper', 'pid', 'pid_feedforward')
PERTURBED_PARAMETERS = ('load_mass', 'bulk_modulus', 'piston_flow_gain', 'rod_flow_gain',
                        'internal_leakage', 'external_leakage')
PERTURBATION_SEEDS = (1, 2, 3)
PERTURBATION_SIZE = (0.1, 0.2)  # relative error drawn uniformly in this range
SWEEP_RATES = (2000.0, 1000.0, 500.0, 250.0)  # [Hz]
TRACKING_LIMIT = 100.0e-6  # [m] RMS error below which the loop tracks

REFERENCES = {
    'sine_1hz': Sine(frequency=1.0),
    'sine_2hz': Sine(frequency=2.0),
    'sine_2hz_25mm': Sine(amplitude=0.025, frequency=2.0),
    'multisine': MultiSine(),
    'point_to_point': PointToPoint(waypoints=(0.10, 0.20, 0.15, 0.10), move_time=1.0,
                                   dwell_time=1.0),
}


def feedforward_pid_gains(model, gains=None):
    """``gains`` (default PidGains()) with the feedforward of the model's valve."""
    gains = PidGains() if gains is None else gains
    velocity = float(np.mean(nominal_velocity_gains(model)))
    return replace(gains, velocity_feedforward=velocity,
                   acceleration_feedforward=velocity * model.spool_damping
                   / model.spool_stiffness)


def perturbed_model(model, seed):
    """Return ``model`` with each of PERTURBED_PARAMETERS off by a drawn +-10..20 %.

    Returns
    -------
    tuple
        (ModelParameters, {parameter name: factor applied}).
    """
    draw = random.Random(seed)
    factors = {name: 1.0 + draw.choice((-1.0, 1.0)) * draw.uniform(*PERTURBATION_SIZE)
               for name in PERTURBED_PARAMETERS}
    return replace(model, **{name: getattr(model, name) * factor
                             for name, factor in factors.items()}), factors


def law_scenario(scenario, variant):
    """Scenario running one of LAW_VARIANTS; PID feedforward comes from the believed model."""
    if variant == 'pid_feedforward':
        believed = scenario.controller_model or scenario.model
        return replace(scenario, law='pid', pid_gains=feedforward_pid_gains(believed))
    return replace(scenario, law=variant)


def run_trial(case, variant, scenario, duration, settle):
    """Simulate one trial and return its metrics (SI units) as a dict."""
    controller, plant, sensors = scenario.build()
    started = wall_clock.perf_counter()
    result = {'case': case, 'law': variant, 'rate_hz': 1.0 / scenario.control_period,
              'command_delay': scenario.command_delay,
              'reference_peak_velocity_m_s': scenario.reference.max_abs_derivatives()[1],
              'diverged_at_s': None}
    try:
        trajectory = simulate(controller, plant, sensors, duration, scenario.command_delay)
    except ModelDomainError:
        result.update(diverged_at_s=plant.time, rms_error_m=math.nan, max_error_m=math.nan,
                      peak_force_n=math.nan, peak_gamma_z=math.nan,
                      min_pressure_margin=math.nan, refused_steps=0,
                      wall_time_s=wall_clock.perf_counter() - started)
        return result
    metrics = tracking_metrics(trajectory.time, trajectory.tracking_error, settle)
    ran = trajectory.status_signal('fault') == 0.0
    margins = trajectory.status_signal('pressure_margin')[ran]
    spool = trajectory.plant_signal('spool_position')
    result.update(
        rms_error_m=metrics['rms_settled'], max_error_m=metrics['max_settled'],
        peak_force_n=float(np.max(np.abs(trajectory.status_signal('force')))),
        peak_gamma_z=float(scenario.model.flow_smoothing * np.max(np.abs(spool))),
        min_pressure_margin=float(np.min(margins)) if margins.size else math.nan,
        refused_steps=int(np.count_nonzero(~ran)), wall_time_s=trajectory.wall_time)
    return result


def build_trials(quick):
    """Return the list of (case, variant, scenario) to run."""
    realistic = Scenario()
    cases = {'true_realistic': realistic}
    perturbations = {}
    if not quick:
        cases['matched_ideal'] = Scenario(plant=PlantOptions(matched=True),
                                          sensors=SensorOptions.ideal())
        for seed in PERTURBATION_SEEDS:
            model, factors = perturbed_model(realistic.model, seed)
            cases[f'perturbed_{seed}'] = replace(realistic, controller_model=model)
            perturbations[f'perturbed_{seed}'] = factors
        cases['delay_1'] = replace(realistic, command_delay=1)
        for name, reference in REFERENCES.items():
            cases[name] = replace(realistic, reference=reference)
    trials = [(case, variant, law_scenario(scenario, variant))
              for case, scenario in cases.items() for variant in LAW_VARIANTS]
    rates = SWEEP_RATES[1:2] if quick else SWEEP_RATES
    sweep = [(f'rate_{rate:g}hz', 'backstepping', replace(realistic, control_period=1.0 / rate))
             for rate in rates]
    return trials, sweep, perturbations


def law_ratios(trials):
    """PID RMS / backstepping RMS per case, for both PID variants (None if one diverged)."""
    by_case = {}
    for trial in trials:
        by_case.setdefault(trial['case'], {})[trial['law']] = trial['rms_error_m']
    return {case: {variant: laws[variant] / laws['backstepping']
                   if math.isfinite(laws[variant] / laws['backstepping']) else None
                   for variant in ('pid', 'pid_feedforward')}
            for case, laws in by_case.items()}


def micrometres(value):
    """Format a length [m] in um, or '-' for nan."""
    return '-' if math.isnan(value) else f'{value * 1e6:.2f}'


def trial_row(trial):
    """One table row of a trial."""
    if trial['diverged_at_s'] is not None:
        outcome = f'diverged at t = {trial["diverged_at_s"]:.4f} s'
        return [trial['case'], trial['law'], outcome, '', '', '', '', '']
    return [trial['case'], trial['law'], micrometres(trial['rms_error_m']),
            micrometres(trial['max_error_m']), f'{trial["peak_force_n"]:.1f}',
            f'{trial["peak_gamma_z"]:.3f}', f'{trial["min_pressure_margin"]:.3f}',
            str(trial['refused_steps'])]


def run(quick=False, jobs=2):
    """Run the tracking benchmark and print its tables; return the results."""
    duration = 0.5 if quick else 10.0
    settle = 0.25 if quick else 1.0
    trials, sweep, perturbations = build_trials(quick)
    started = wall_clock.perf_counter()
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = [pool.submit(run_trial, case, variant, scenario, duration, settle)
                   for case, variant, scenario in trials + sweep]
        outcomes = [future.result() for future in futures]
    results = outcomes[:len(trials)]
    sweep_results = outcomes[len(trials):]
    for trial in sweep_results:
        trial['tracks'] = (trial['diverged_at_s'] is None
                           and trial['rms_error_m'] < TRACKING_LIMIT)
    tracking_rates = [trial['rate_hz'] for trial in sweep_results if trial['tracks']]
    ratios = law_ratios(results)
    report = {
        'benchmark': 'tracking', 'quick': quick, 'duration_s': duration, 'settle_s': settle,
        'cpu_count': os.cpu_count(), 'jobs': jobs, 'trials': results, 'ratios': ratios,
        'perturbations': perturbations, 'rate_sweep': sweep_results,
        'tracking_limit_m': TRACKING_LIMIT,
        'lowest_tracking_rate_hz': min(tracking_rates) if tracking_rates else None,
        'wall_time_s': wall_clock.perf_counter() - started,
    }
    print_table(f'Tracking after {settle:g} s of {duration:g} s runs '
                '(errors in um, force in N, margin of (27) as a fraction of PS - PT)',
                ['case', 'law', 'RMS e', 'max e', 'peak |u|', 'peak gz', 'min margin',
                 'refused', 'peak vd [m/s]'],
                [[*trial_row(trial), f'{trial["reference_peak_velocity_m_s"]:.2f}']
                 for trial in results])
    print_table('PID RMS / backstepping RMS', ['case', 'pid', 'pid_feedforward'],
                [[case, *('diverged' if pair[variant] is None else f'{pair[variant]:.1f}'
                          for variant in ('pid', 'pid_feedforward'))]
                 for case, pair in ratios.items()])
    for case, factors in perturbations.items():
        print_note(f'{case}: ' + ', '.join(f'{name} x{factor:.3f}'
                                      for name, factor in factors.items()))
    print_table(f'Backstepping control rate sweep (tracks: RMS < {TRACKING_LIMIT * 1e6:g} um, '
                'no divergence)', ['rate [Hz]', 'RMS e', 'max e', 'refused', 'tracks'],
                [[f'{trial["rate_hz"]:g}', *trial_row(trial)[2:4], str(trial['refused_steps']),
                  'yes' if trial['tracks'] else 'no'] for trial in sweep_results])
    print_note(f'lowest tracking rate: {report["lowest_tracking_rate_hz"]} Hz; '
          f'wall time {report["wall_time_s"]:.1f} s')
    return report


def main(argv=None):
    """Command line: ``python -m benchmarks tracking [--quick] [--jobs N] ...``."""
    return command_line(
        'tracking', __doc__, lambda arguments: run(arguments.quick, arguments.jobs), argv,
        quick='0.5 s runs of the true_realistic case only (smoke test)',
        options=lambda parser: parser.add_argument('--jobs', type=int, default=2,
                                                   help='worker processes (default 2)'))


if __name__ == '__main__':
    main()
