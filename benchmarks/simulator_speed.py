"""Speed of the offline simulator and of the pieces of one control period.

- real-time factor of :class:`~hydro_backstepping.sim.simulation.Scenario` defaults (weighted
  backstepping at 1 kHz on the true plant with realistic sensors) over ``duration``, the
  median of five runs and their range (timing on a shared machine swings between runs);
- the same for the best law beyond the paper, ``backstepping_predictive``, its runs
  alternated with the first's so that both see the same machine;
- time per call [us], best of several ``timeit`` repeats, of the law (``evaluate_law`` at
  mid stroke, holding pressures, on the reference at t = 2.3 s, and ``CompiledLaw``, the same
  compiled, as the controller runs it), the predictive law's evaluation (every prediction pass,
  plain ``predictive_evaluation`` and ``CompiledPredictiveLaw``), a full controller step with
  either law, the true plant's ``advance``
  over 1 ms (compiled, and the same functions uncompiled through numba's ``py_func``), the
  matched plant's ``advance``, the estimator update, the sensor model and the reference
  samples; each also as a share of the 1 ms period;
- a cProfile of a short simulation: the top functions by own time.

Run ``python -m benchmarks speed [--quick] [--output PATH] [--markdown [FILE]]``.
"""

import contextlib
import cProfile
import io
from pathlib import Path
import pstats
import timeit

import numba

from benchmarks.report import command_line, print_note, print_table
from hydro_backstepping.core.backstepping import BacksteppingGains, CompiledLaw, evaluate_law
from hydro_backstepping.core.estimation import EstimatorOptions, StateEstimator
from hydro_backstepping.core.extended_laws import (
    CompiledPredictiveLaw,
    Estimates,
    ExtensionGains,
    predictive_evaluation,
)
from hydro_backstepping.core.model import ModelState
from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.core.reference import MultiSine, PointToPoint, Sine
from hydro_backstepping.sim import plant as plant_module
from hydro_backstepping.sim.plant import HydraulicPlant, PlantOptions, PlantState
from hydro_backstepping.sim.sensors import SensorModel, SensorOptions
from hydro_backstepping.sim.simulation import Scenario

PERIOD = 1.0e-3  # [s] the default control period
SAMPLE_TIME = 2.3  # [s] reference time of the typical state


BEST_EXTENDED = 'backstepping_predictive'  # the best law beyond the paper, docs/laws.md


@contextlib.contextmanager
def uncompiled_plant():
    """Within the block, every numba function of the plant runs as plain Python (py_func)."""
    compiled = {name: value for name, value in vars(plant_module).items()
                if isinstance(value, numba.core.registry.CPUDispatcher)}
    try:
        for name, dispatcher in compiled.items():
            setattr(plant_module, name, dispatcher.py_func)
        yield
    finally:
        for name, dispatcher in compiled.items():
            setattr(plant_module, name, dispatcher)


def microseconds_per_call(function, repeats):
    """Best time per call [us] over ``repeats`` timeit runs sized by autorange."""
    timer = timeit.Timer(function)
    number, _ = timer.autorange()
    return min(timer.repeat(repeats, number)) / number * 1e6


def typical_inputs(model):
    """Return a mid-stroke state at holding pressures, its measurement and a reference sample."""
    start = PlantState.at_rest(model)
    reference = Sine().sample(SAMPLE_TIME)
    state = ModelState(*start[:6])
    measurement = SensorModel(SensorOptions()).measure(start)
    return start, state, measurement, reference


def component_timings(quick):
    """Time per call [us] of each piece of a control period, by name."""
    repeats = 2 if quick else 5
    model = ModelParameters()
    start, state, measurement, reference = typical_inputs(model)
    gains = BacksteppingGains.default(model)
    law = CompiledLaw(model, gains)
    controller, _, _ = Scenario().build()
    controller.step(0.0, measurement)
    predictive, _, _ = Scenario(law=BEST_EXTENDED).build()
    predictive.step(0.0, measurement)
    steps = iter(range(1, 10 ** 9))
    estimator = StateEstimator(model, PERIOD, EstimatorOptions())
    estimator.reset(measurement)
    sensors = SensorModel(SensorOptions())
    true_plant = HydraulicPlant(model, PlantOptions(), start)
    matched_plant = HydraulicPlant(model, PlantOptions(matched=True), start)
    sine, multisine, point_to_point = Sine(), MultiSine(), PointToPoint()
    extension = ExtensionGains.for_model(model, PERIOD)
    compiled_predictive = CompiledPredictiveLaw(model, gains, extension)
    horizon = 0.5 * PERIOD
    predictive_inputs = (state, reference, Sine().sample(SAMPLE_TIME + horizon), horizon,
                         Estimates(0.0, model.load_force, 1.0, 0.0), 0.0, 2.0e-4)
    timings = {
        'law (evaluate_law)': microseconds_per_call(
            lambda: evaluate_law(model, gains, state, reference), repeats),
        'law (CompiledLaw)': microseconds_per_call(lambda: law(state, reference), repeats),
        f'{BEST_EXTENDED} (predictive_evaluation)': microseconds_per_call(
            lambda: predictive_evaluation(model, gains, extension, *predictive_inputs), repeats),
        f'{BEST_EXTENDED} (CompiledPredictiveLaw)': microseconds_per_call(
            lambda: compiled_predictive(*predictive_inputs), repeats),
        'controller step': microseconds_per_call(
            lambda: controller.step(next(steps) * PERIOD, measurement), repeats),
        f'controller step ({BEST_EXTENDED})': microseconds_per_call(
            lambda: predictive.step(next(steps) * PERIOD, measurement), repeats),
        'estimator update': microseconds_per_call(
            lambda: estimator.update(measurement, 0.0), repeats),
        'sensor measure': microseconds_per_call(lambda: sensors.measure(start), repeats),
        'reference Sine': microseconds_per_call(lambda: sine.sample(SAMPLE_TIME), repeats),
        'reference MultiSine': microseconds_per_call(
            lambda: multisine.sample(SAMPLE_TIME), repeats),
        'reference PointToPoint': microseconds_per_call(
            lambda: point_to_point.sample(1.0), repeats),
        'true plant advance 1 ms (numba)': microseconds_per_call(
            lambda: true_plant.advance(0.0, PERIOD), repeats),
        'matched plant advance 1 ms (Python)': microseconds_per_call(
            lambda: matched_plant.advance(0.0, PERIOD), repeats),
    }
    uncompiled = HydraulicPlant(model, PlantOptions(), start)
    with uncompiled_plant():
        timer = timeit.Timer(lambda: uncompiled.advance(0.0, PERIOD))
        calls = 2 if quick else 10
        timings['true plant advance 1 ms (py_func)'] = min(
            timer.repeat(repeats, calls)) / calls * 1e6
    return timings


def profile_summary(duration, count=10):
    """Top ``count`` functions by own time in a simulation of ``duration`` [s]."""
    profiler = cProfile.Profile()
    profiler.runcall(Scenario().run, duration)
    stats = pstats.Stats(profiler, stream=io.StringIO())
    total = stats.total_tt
    rows = []
    for (path, line, function), (_, calls, own, cumulative, _) in sorted(
            stats.stats.items(), key=lambda item: item[1][2], reverse=True)[:count]:
        rows.append({'function': f'{Path(path).name}:{line}({function})', 'calls': calls,
                     'tottime_s': own, 'cumtime_s': cumulative, 'share': own / total})
    return rows, total


def run(quick=False):
    """Run the speed benchmark and print its tables; return the results."""
    duration, runs = (0.5, 1) if quick else (10.0, 5)
    runs_of = [(Scenario(), []), (Scenario(law=BEST_EXTENDED), [])]
    for _ in range(runs):  # alternated: both laws on the same machine, load and all
        for scenario, trajectories in runs_of:
            trajectories.append(scenario.run(duration))
    trajectory, best_extended = (
        sorted(trajectories, key=lambda run: run.wall_time)[len(trajectories) // 2]
        for _, trajectories in runs_of)  # the median runs
    factors, best_extended_factors = (
        sorted(run.real_time_factor for run in trajectories) for _, trajectories in runs_of)
    timings = component_timings(quick)
    profile, profiled_time = profile_summary(0.2 if quick else 2.0)
    step_time = trajectory.wall_time / len(trajectory.time) * 1e6
    best_extended_step = best_extended.wall_time / len(best_extended.time) * 1e6
    report = {
        'benchmark': 'simulator_speed', 'quick': quick, 'simulated_s': duration,
        'wall_time_s': trajectory.wall_time, 'real_time_factor': trajectory.real_time_factor,
        'real_time_factors': factors, 'best_extended_law': BEST_EXTENDED,
        'best_extended_real_time_factor': best_extended.real_time_factor,
        'best_extended_real_time_factors': best_extended_factors,
        'best_extended_step_us': best_extended_step,
        'simulated_step_us': step_time, 'component_us': timings,
        'numba_speedup': (timings['true plant advance 1 ms (py_func)']
                          / timings['true plant advance 1 ms (numba)']),
        'profile_top': profile, 'profiled_s': profiled_time,
    }
    print_note(f'Simulator, median of {runs} runs: {duration:g} s simulated in '
          f'{trajectory.wall_time:.2f} s, real-time factor {trajectory.real_time_factor:.2f} '
          f'(runs {min(factors):.2f}-{max(factors):.2f}), {step_time:.0f} us per simulated '
          f'1 ms step; {BEST_EXTENDED}, runs alternated with these: real-time factor '
          f'{best_extended.real_time_factor:.2f} (runs {min(best_extended_factors):.2f}-'
          f'{max(best_extended_factors):.2f}), {best_extended_step:.0f} us per simulated 1 ms '
          f'step')
    print_table('Time per call (best of repeats)', ['piece', 'us', '% of 1 ms',
                                                     '% of a simulated step'],
                [[name, f'{value:.1f}', f'{value / (PERIOD * 1e6) * 100:.1f}',
                  f'{value / step_time * 100:.1f}'] for name, value in timings.items()])
    print_note(f'numba / py_func speed-up of the true plant: {report["numba_speedup"]:.0f}x')
    print_table(f'cProfile of a {0.2 if quick else 2.0:g} s simulation, top by own time '
                f'(total {profiled_time:.2f} s)', ['function', 'calls', 'tottime [s]',
                                                   'cumtime [s]', 'share'],
                [[row['function'], str(row['calls']), f'{row["tottime_s"]:.3f}',
                  f'{row["cumtime_s"]:.3f}', f'{row["share"] * 100:.1f} %'] for row in profile])
    return report


def main(argv=None):
    """Command line: ``python -m benchmarks speed [--quick] [--output PATH] ...``."""
    return command_line('speed', __doc__, lambda arguments: run(arguments.quick), argv,
                        quick='0.5 s simulation and short timings (smoke test)')


if __name__ == '__main__':
    main()
