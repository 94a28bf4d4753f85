"""Tune a law's gains against the offline simulation of the configured rig, with margins.

    ros2 run hydro_backstepping tune --params-file identified.yaml --law backstepping
        [--budget 32] [--output tuned.yaml] [--seed 0] [--duration 6] [--jobs N]
        [--scheduler ADDRESS]

The rig is the parameter file's: its model, plant (truth factors and friction included),
sensors, rates and reference, built as the nodes build them (the offline twin,
:func:`hydro_backstepping.tools.twin.build_twin`).  The knobs are the law's parameter groups
(:data:`LAW_GROUPS`: ``backstepping.*``, ``pid.*``, ``extension.*``), every positive number
among them, searched on a log scale from a quarter to four times the value the configured
model gives it (within the parameter's own range), with names and ranges from the groups'
``spec()`` declarations.

Cost: the RMS tracking error after ``SETTLE`` of a ``--duration`` run of the configured rig;
a candidate must also stay stable (|e| below ``DIVERGED_ERROR``, fewer than
``SATURATED_FRACTION`` of the steps at the force limit) on every margin of :data:`MARGINS`
(the plant's flow gains halved and doubled, one more period of command delay), or it costs
``PENALTY`` per margin lost.  The search is Optuna's CMA-ES, seeded: each generation is asked
whole, its runs (every candidate on the rig and on each margin) are evaluated in parallel on
the engine (:mod:`hydro_backstepping.tools.engine`), and the costs are told in the order asked,
so a seed gives the same gains on one worker, on a local cluster or on a cluster.  The first
candidate is the configured values themselves.

The output is the parameter file with the law and its tuned values in the controller's
section, and a comment with its provenance (law, cost before and after, margins, budget, seed,
package version).
"""

import argparse
import contextlib
import copy
from dataclasses import dataclass
from importlib import metadata
import math
from pathlib import Path
import warnings

import numpy as np
import yaml

from hydro_backstepping.core.laws import LAWS, REGISTRY
from hydro_backstepping.core.model import ModelDomainError
from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.nodes.controller_parameters import controller_groups
from hydro_backstepping.nodes.ros_parameters import CLOCK_SPECS, MODEL_SPECS, build, rig_clock
from hydro_backstepping.nodes.topics import CONTROLLER_NODE, PLANT_NODE
from hydro_backstepping.sim.simulation import RigWarning, simulate
from hydro_backstepping.tools import engine
from hydro_backstepping.tools.engine import Engine, ProgressLine
from hydro_backstepping.tools.twin import build_twin, node_parameters

# The controller's parameter groups each law reads its gains from.
LAW_GROUPS = {law: ('pid',) if law == 'pid' else
              ('backstepping', 'extension') if REGISTRY[law].extended else ('backstepping',)
              for law in LAWS}
# The plants a tuned law must stay stable on: flow-gain factors and extra periods of delay.
MARGINS = {'flow gains x0.5': (0.5, 0), 'flow gains x2': (2.0, 0),
           'one more period of delay': (1.0, 1)}
SEARCH_SPAN = 4.0  # each knob from its configured value / SEARCH_SPAN to x SEARCH_SPAN
SETTLE = 1.0  # [s] the error counts from here on
DIVERGED_ERROR = 5.0e-3  # [m] a larger |e| after SETTLE is a lost loop
SATURATED_FRACTION = 0.01  # a stable loop spends fewer of its steps at +-F_max
PENALTY = 1.0e4  # [um] cost of each lost margin (and of a lost nominal run)
DEFAULT_BUDGET = 32


@dataclass(frozen=True)
class Knob:
    """One tuned parameter: its dotted name, configured value and search range."""

    name: str
    value: float
    low: float
    high: float


def _model_and_period(document):
    values = node_parameters(document, CONTROLLER_NODE)
    model = build(ModelParameters, {spec.name: values.get(spec.name, spec.default)
                                    for spec in MODEL_SPECS})
    clock = rig_clock({spec.name: values.get(spec.name, spec.default) for spec in CLOCK_SPECS})
    return model, clock.control_period, values


def knobs(document, law):
    """Return the law's Knobs on the rig of a parsed parameter file.

    Raises
    ------
    ValueError
        For an unknown law.
    """
    if law not in LAW_GROUPS:
        raise ValueError(f'unknown law {law!r}; valid laws are: {", ".join(LAW_GROUPS)}')
    model, period, values = _model_and_period(document)
    groups = controller_groups(model, period)
    found = []
    for group in LAW_GROUPS[law]:
        for spec in getattr(groups, group).specs:
            value = values.get(spec.name, spec.default)
            if (spec.read_only or isinstance(value, bool) or not isinstance(value, float)
                    or value <= 0.0 or spec.allowed is None):
                continue
            low, high = spec.allowed
            found.append(Knob(spec.name, value, max(value / SEARCH_SPAN, low * (1 + 1e-9)),
                              min(value * SEARCH_SPAN, high * (1 - 1e-9))))
    return found


def _nested(section, dotted, value):
    keys = dotted.split('.')
    for key in keys[:-1]:
        section = section.setdefault(key, {})
    section[keys[-1]] = value


def candidate_document(document, law, values, flow=1.0):
    """Return a copy of the parameter file running ``law`` with ``values``, flow gains x flow."""
    document = copy.deepcopy(document)
    controller = document.setdefault(CONTROLLER_NODE, {}).setdefault('ros__parameters', {})
    controller['law'] = law
    for name, value in values.items():
        _nested(controller, name, float(value))
    if flow != 1.0:
        plant = document.setdefault(PLANT_NODE, {}).setdefault('ros__parameters', {})
        truth = plant.setdefault('truth', {})
        for edge in ('piston_flow_gain', 'rod_flow_gain'):
            truth[edge] = float(truth.get(edge, 1.0)) * flow
    return document


def run_case(job):
    """Run one (parameter text, extra delay, duration) on the offline twin; return metrics."""
    text, delay, duration = job
    loop, plant, sensors, sensor_period = build_twin(text)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter('ignore', RigWarning)
            trajectory = simulate(loop.controller, plant, sensors, duration, delay,
                                  sensor_period=sensor_period, loop=loop)
    except ModelDomainError:
        return {'rms_um': math.inf, 'lost': True}
    error = trajectory.tracking_error[trajectory.time >= SETTLE]
    limit = plant.model.solenoid_force_limit
    limited = np.abs(trajectory.status_signal('force')) >= limit * (1.0 - 1e-9)
    largest = float(np.max(np.abs(error))) if error.size else math.inf
    lost = (not math.isfinite(largest) or largest > DIVERGED_ERROR
            or float(np.mean(limited)) >= SATURATED_FRACTION)
    return {'rms_um': 1e6 * float(np.sqrt(np.mean(error ** 2))), 'lost': bool(lost)}


def _jobs(document, law, values, duration):
    """Return the runs of one candidate: the configured rig first, then each margin."""
    runs = [(yaml.safe_dump(candidate_document(document, law, values)), 0, duration)]
    for flow, delay in MARGINS.values():
        runs.append((yaml.safe_dump(candidate_document(document, law, values, flow)), delay,
                     duration))
    return runs


def _cost(outcomes):
    """Cost [um] of a candidate from its runs (nominal first)."""
    nominal, *margins = outcomes
    lost = sum(outcome['lost'] for outcome in margins)
    if nominal['lost']:
        return PENALTY * (1 + lost) + PENALTY
    return nominal['rms_um'] + PENALTY * lost


def tune(parameters_text, law, budget=DEFAULT_BUDGET, seed=0, duration=6.0, jobs=None,
         scheduler=None, progress=True, place=None):
    """Tune ``law`` on the rig of a parameter file; return the result (plain data).

    ``place``: an entered :class:`~hydro_backstepping.tools.engine.Engine` to run on (a study
    that tunes several laws keeps one); ``jobs`` and ``scheduler`` are then not used.

    Returns
    -------
    dict
        ``values`` (tuned, by dotted name), ``defaults`` (configured), ``cost_before`` and
        ``cost_after`` [um], ``history`` (values and cost of every candidate, in order),
        ``engine`` (where it ran).
    """
    import optuna
    from optuna.distributions import FloatDistribution

    if budget < 1:
        raise ValueError(f'budget must be at least 1 candidate, got {budget}')
    document = yaml.safe_load(parameters_text) or {}
    found = knobs(document, law)
    if not found:
        raise ValueError(f'law {law!r} has no positive gain to tune on this rig')
    distributions = {knob.name: FloatDistribution(knob.low, knob.high, log=True)
                     for knob in found}
    defaults = {knob.name: knob.value for knob in found}
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    generation = 4 + int(3 * math.log(len(found)))  # CMA-ES's own default population
    # The search starts at the centre of the log ranges: the configured values.
    sampler = optuna.samplers.CmaEsSampler(seed=seed, popsize=generation,
                                           warn_independent_sampling=False)
    study = optuna.create_study(sampler=sampler, direction='minimize')
    study.enqueue_trial(defaults)
    history = []
    line = ProgressLine(f'tune {law}') if progress else None
    with contextlib.ExitStack() as stack:
        if place is None:
            place = stack.enter_context(Engine(jobs, scheduler))
        while len(history) < budget:
            trials = [study.ask(distributions)
                      for _ in range(min(generation, budget - len(history)))]
            runs = [run for trial in trials for run in _jobs(document, law, trial.params,
                                                              duration)]
            outcomes = place.map(run_case, runs)
            width = 1 + len(MARGINS)
            for index, trial in enumerate(trials):
                cost = _cost(outcomes[index * width:(index + 1) * width])
                study.tell(trial, cost)
                history.append({'values': dict(trial.params), 'cost_um': cost})
            if line:
                line.extra = f'best {min(item["cost_um"] for item in history):.4g} um'
                line(len(history), budget)
        where = place.describe()
    best = min(history, key=lambda item: item['cost_um'])
    return {'law': law, 'values': best['values'], 'defaults': defaults,
            'cost_before': history[0]['cost_um'], 'cost_after': best['cost_um'],
            'history': history, 'budget': budget, 'seed': seed, 'duration': duration,
            'engine': where}


def tuned_parameters(parameters_text, result):
    """Return the tuned parameter file's text, its provenance in a comment."""
    document = candidate_document(yaml.safe_load(parameters_text) or {}, result['law'],
                                  result['values'])
    try:
        version = metadata.version('hydro_backstepping')
    except metadata.PackageNotFoundError:
        version = 'unknown'
    header = [f'# Tuned by `tune` (hydro_backstepping {version}): law {result["law"]}, '
              f'{result["budget"]} candidates,',
              f'# CMA-ES seed {result["seed"]}, {result["duration"]:g} s runs; RMS error after '
              f'{SETTLE:g} s: {result["cost_before"]:.4g} um configured, '
              f'{result["cost_after"]:.4g} um tuned;',
              ('# stable on every margin: ' if result['cost_after'] < PENALTY else
               '# NOT stable on every margin (no candidate was): ') + ', '.join(MARGINS) + '.']
    header += [f'# {name}: {result["defaults"][name]:.5g} -> {value:.5g}'
               for name, value in result['values'].items()]
    return '\n'.join(header) + '\n' + yaml.safe_dump(document, sort_keys=False)


def main(args=None):
    """Command line (the module docstring has the usage)."""
    parser = argparse.ArgumentParser(prog='tune', description=__doc__.splitlines()[0])
    parser.add_argument('--params-file', type=Path, required=True,
                        help='parameter file of the rig (e.g. what identify wrote)')
    parser.add_argument('--law', required=True, choices=LAWS, help='law to tune')
    parser.add_argument('--budget', type=int, default=DEFAULT_BUDGET,
                        help=f'candidates to evaluate (default {DEFAULT_BUDGET})')
    parser.add_argument('--output', '-o', type=Path, default=Path('tuned.yaml'),
                        help='tuned parameter file (default tuned.yaml)')
    parser.add_argument('--seed', type=int, default=0, help='seed of the search (default 0)')
    parser.add_argument('--duration', type=float, default=6.0,
                        help='simulated seconds of each run (default 6)')
    engine.add_arguments(parser)
    options = parser.parse_args(args)
    if not options.params_file.is_file():
        parser.error(f"{options.params_file} is not a file; give the rig's parameter file")
    text = options.params_file.read_text()
    try:
        result = tune(text, options.law, options.budget, options.seed, options.duration,
                      options.jobs, options.scheduler)
    except ValueError as error:
        parser.exit(1, f'tune: {error}\n')
    options.output.write_text(tuned_parameters(text, result))
    print(f'tune: {options.law} RMS {result["cost_before"]:.4g} um -> '
          f'{result["cost_after"]:.4g} um on {result["engine"]}; wrote {options.output}')


if __name__ == '__main__':
    main()
