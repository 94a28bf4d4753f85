"""Smoke test of the benchmarks: each runs in its quick mode and writes its JSON."""

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
import yaml

from benchmarks import robustness
from benchmarks.__main__ import BENCHMARKS
from benchmarks.resume_after_loss import POLICIES
from benchmarks.robustness import BASE_LAWS, QUICK_CASES, TUNED_LAWS
from benchmarks.tracking import LAW_VARIANTS
from hydro_backstepping.core.laws import DEFAULT_LAW
from hydro_backstepping.sim.simulation import Scenario, simulate
from hydro_backstepping.tools.engine import Engine
from hydro_backstepping.tools.tune import PENALTY, candidate_document
from hydro_backstepping.tools.twin import build_twin

from support.paths import REPO, python_path

# Each starts `python -m benchmarks`; some run the nodes over DDS.
pytestmark = [pytest.mark.slow, pytest.mark.dds, pytest.mark.timeout(300)]


def benchmark_process(*arguments):
    """Run ``python -m benchmarks <arguments>`` from the repository root."""
    return subprocess.run([sys.executable, '-m', 'benchmarks', *arguments], cwd=REPO,
                          env={**os.environ, 'PYTHONPATH': python_path(REPO)}, capture_output=True,
                          text=True, timeout=240)


TRIAL_KEYS = {'case', 'law', 'rate_hz', 'command_delay', 'reference_peak_velocity_m_s',
              'diverged_at_s', 'rms_error_m', 'max_error_m', 'peak_force_n', 'peak_gamma_z',
              'min_pressure_margin', 'refused_steps', 'wall_time_s'}


def run_benchmark(name, output):
    """Run ``python -m benchmarks <name> --quick --output <output> --markdown <page>``.

    Returns its JSON, once the markdown page beside it holds the command, the run and tables.
    """
    page = output.with_suffix('.md')
    result = benchmark_process(name, '--quick', '--output', str(output), '--markdown', str(page))
    assert result.returncode == 0, f'{name} failed:\n{result.stdout}\n{result.stderr}'
    assert f'wrote {output}' in result.stdout
    text = page.read_text()
    assert text.startswith(f'# Benchmark `{name}`\n')
    assert f'| command | `python -m benchmarks {name} --quick --output {output}' in text
    for row in ('| date | ', '| machine | ', '| commit | '):
        assert row in text, row
    assert '|---|' in text.split('| JSON |')[1], 'no table after the run'
    report = json.loads(output.read_text())
    assert {'command', 'date', 'machine', 'commit'} <= report['run'].keys()
    return report


def test_tracking_quick_writes_every_law(tmp_path):
    report = run_benchmark('tracking', tmp_path / 'tracking.json')
    assert report['benchmark'] == 'tracking' and report['quick'] is True
    assert {trial['law'] for trial in report['trials']} == set(LAW_VARIANTS)
    for trial in report['trials'] + report['rate_sweep']:
        assert TRIAL_KEYS <= trial.keys()
    assert set(report['ratios']['true_realistic']) == {'pid', 'pid_feedforward'}
    sweep = report['rate_sweep']
    assert len(sweep) == 1 and {'tracks'} <= sweep[0].keys()
    assert report['lowest_tracking_rate_hz'] in (None, sweep[0]['rate_hz'])


def test_robustness_quick_writes_every_law_of_every_case(tmp_path):
    report = run_benchmark('robustness', tmp_path / 'robustness.json')
    assert report['benchmark'] == 'robustness' and report['quick'] is True
    assert [case['name'] for case in report['cases']] == list(QUICK_CASES)
    for case in report['cases']:
        assert set(BASE_LAWS) | {f'{law}_tuned' for law in TUNED_LAWS} == set(case['laws'])
        for law, result in case['laws'].items():
            assert {'rms_um', 'max_um', 'limited_fraction', 'min_pressure_margin',
                    'diverged'} <= result.keys(), law
            if not result['diverged']:
                assert 0.0 < result['rms_um'] <= result['max_um'], law
    assert report['ratios']['nominal']['best_law'].startswith('backstepping')


def test_robustness_tunes_with_the_package_tuner():
    with Engine(jobs=1) as place:
        results = robustness.tune_laws(place, budget=1, duration=1.5)
    assert set(results) == set(TUNED_LAWS)
    for law, result in results.items():  # the first candidate is the configured values
        assert result['values'] == result['defaults'] and result['cost_after'] < PENALTY, law
        assert robustness.moved(result) == {}


@pytest.mark.parametrize('law, values', [
    ('backstepping', {'backstepping.alpha': 200.0, 'backstepping.coupling_spool': 400.0}),
    ('pid_feedforward', {'pid.proportional': 4000.0}),
    ('backstepping_predictive', {'extension.integral': 5000.0})])
def test_a_tuned_law_runs_the_nominal_case_as_its_tuned_file_runs(law, values):
    """The benchmark's nominal case with the tuner's values is the twin of the tuned file."""
    document = candidate_document(yaml.safe_load(robustness.law_parameters(law)),
                                  robustness.controller_law(law), values)
    loop, plant, sensors, sensor_period = build_twin(yaml.safe_dump(document))
    twin = simulate(loop.controller, plant, sensors, 0.3, sensor_period=sensor_period,
                    loop=loop)
    benchmark = simulate(*robustness.law_scenario(Scenario(), law, values).build(), 0.3)
    np.testing.assert_array_equal(benchmark.status_signal('force'), twin.status_signal('force'))


def test_envelope_runs_the_laws_asked_for_with_the_baseline_and_the_default_laws(tmp_path):
    output = tmp_path / 'envelope.json'
    result = benchmark_process('envelope', '--quick', '--rigs', '2', '--laws', 'backstepping',
                               '--jobs', '1', '--output', str(output))
    assert result.returncode == 0, result.stderr
    report = json.loads(output.read_text())
    assert set(report['summary']) == {'backstepping', 'pid', DEFAULT_LAW, 'default'}
    assert all(set(row['laws']) == set(report['summary']) for row in report['rigs'])
    wrong = benchmark_process('envelope', '--quick', '--laws', 'backstepping,fuzzy')
    assert wrong.returncode == 2 and "argument --laws: unknown law 'fuzzy'" in wrong.stderr


def test_speed_quick_writes_timings_and_profile(tmp_path):
    report = run_benchmark('speed', tmp_path / 'speed.json')
    assert report['benchmark'] == 'simulator_speed' and report['quick'] is True
    for key in ('real_time_factor', 'simulated_step_us', 'numba_speedup'):
        assert math.isfinite(report[key]) and report[key] > 0.0
    assert {'law (evaluate_law)', 'law (CompiledLaw)', 'estimator update', 'reference Sine',
            'true plant advance 1 ms (numba)',
            'true plant advance 1 ms (py_func)'} <= report['component_us'].keys()
    assert len(report['profile_top']) == 10
    assert {'function', 'calls', 'tottime_s', 'cumtime_s', 'share'} <= (
        report['profile_top'][0].keys())


def test_dispatch_rejects_an_unknown_benchmark():
    result = benchmark_process('speeed')
    names = ','.join([*BENCHMARKS, 'all'])
    assert result.returncode != 0 and f'{{{names}}}' in result.stderr
    assert {'tracking', 'robustness', 'envelope', 'identification', 'speed', 'realtime',
            'lockstep', 'recorder', 'resume', 'soak'} == set(BENCHMARKS)


def test_realtime_quick_runs_a_trial_over_dds(tmp_path):
    report = run_benchmark('realtime', tmp_path / 'realtime.json')
    assert [(case['rate'], case['executor']) for case in report['cases']] == [
        (1000.0, 'events'), (1000.0, 'single-threaded')]
    for case in report['cases']:
        assert 'failed' not in case, case['failed']
        timing = case['timing']
        assert isinstance(case['samples_lost'], str)  # '' unless the machine was too busy
        assert timing['rate'] > 0 and {'p50', 'p99', 'max'} <= timing['sensor_latency'].keys()
        assert set(case['cpu_percent']) == {'recorder', 'plant', 'controller'}
        assert set(case['loop_counts']) == {'holds', 'coasts', 'restarts'}
        for role in ('plant', 'controller', 'recorder'):
            assert case['floor_per_period_s'][role] > 0.0
            assert case['cpu_per_period_s'][role] > 0.0
        floor = case['floor_timing']  # the bare loop's, beside the package's
        assert floor['rate'] > 0 and floor['missed_periods'] >= 0
        assert {'p50', 'p99', 'max'} <= floor['sensor_latency'].keys()
    (bare,) = report['floors']
    assert (bare['rate'], bare['realtime_priority']) == (1000.0, 0)


def test_lockstep_quick_runs_a_trial_that_equals_its_twin(tmp_path):
    report = run_benchmark('lockstep', tmp_path / 'lockstep.json')
    (case,) = report['cases']
    assert (case['sensor_rate'], case['control_rate']) == (1000.0, 1000.0)
    assert case['real_time_factor'] > 0.0
    assert case['offline_twin']['max_force_difference'] == 0.0
    assert set(case['cpu_percent']) == {'recorder', 'plant', 'controller'}
    # The bare handshake of the same processes ran before and after it: the floor beside it.
    assert case['ticks_per_second'] == case['real_time_factor'] * 1000.0
    for floor in (case['floor_before'], case['floor_after']):
        assert floor['ticks_per_second'] > 0.0
        assert set(floor['cpu_percent']) == {'recorder', 'plant', 'controller'}


def test_recorder_quick_records_every_topic(tmp_path):
    report = run_benchmark('recorder', tmp_path / 'recorder.json')
    (rate,) = report['rates']
    assert rate['published'] == 2000 * rate['topics'] and rate['recorded'] > 0


def test_resume_quick_writes_every_policy_and_the_default_wins_a_long_loss(tmp_path):
    report = run_benchmark('resume', tmp_path / 'resume.json')
    losses = report['losses']
    assert {(loss['loss_ms'], loss['policy']) for loss in losses} == {
        (length, policy) for length in (6, 200) for policy in POLICIES}
    assert all(math.isfinite(loss['max_error_m']) for loss in losses)
    # At the sine's peak velocity, keeping the last command through a 0.2 s loss ends nearer
    # the reference than 0 N at once (offline: deterministic, no timing).
    peak = {loss['policy']: loss['max_error_m'] for loss in losses if loss['loss_ms'] == 200}
    assert peak['coast 100 ms, restart (default)'] < 0.5 * peak['0 N, in place']


@pytest.mark.timing
def test_soak_quick_keeps_the_memory_of_every_process_flat(tmp_path):
    """The short soak: 10 s at 1 kHz; no process may grow by more than 20 MB.

    Marked ``timing``, to run alone: the recorder keeps the samples its executor has not yet
    taken (a deep history) and the ones not yet written (its writer's queue), so a recorder that
    other tests starve of CPU grows by its backlog, not by a leak (27 MB once in a run beside the
    other tests on 2 CPUs; flat alone, on one CPU and beside three busy loops).
    """
    report = run_benchmark('soak', tmp_path / 'soak.json')
    assert len(report['windows']) in (4, 5)  # 2.5 s windows; the last may be a part
    assert set(report['memory_bytes']) == {'recorder', 'plant', 'controller'}
    for name, memory in report['memory_bytes'].items():
        print(f'{name}: {memory["start"] / 1e6:.1f} -> {memory["end"] / 1e6:.1f} MB')
        assert memory['end'] - memory['start'] < 20e6, name
