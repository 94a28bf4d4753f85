"""The trial's failures, each run as a user runs it: one line, an exit code, nothing silent.

Every test starts ``python -m hydro_backstepping.tools.trial`` (what ``scripts/trial`` runs)
or the recorder as a process and judges what it prints, its exit code and what it leaves in
its output folder (docs/trial-failures.md has the table these rows come from).
"""

import json
import os
import re
import resource
import signal
import subprocess
import sys
import time

import pytest
from rosbags.rosbag2 import Reader
import yaml

from hydro_backstepping.tools.installed_files import config_file
from hydro_backstepping.tools.report import samples_lost

from support.polling import wait_for
from support.services import set_parameter

pytestmark = pytest.mark.dds  # every test starts the trial as a process
TRIAL = (sys.executable, '-m', 'hydro_backstepping.tools.trial')
EARLY_EXIT_LIMIT = 2.0  # [s] from a node's exit to the trial's end (docs/trial-failures.md)


def run_trial(*args, timeout=60.0):
    """Run a trial to its end; return the CompletedProcess (text)."""
    return subprocess.run([*TRIAL, *map(str, args)], capture_output=True, text=True,
                          timeout=timeout)


def changed_config(tmp_path, section, **changes):
    """Write the default configuration with ``changes`` in ``section``; return its path."""
    document = yaml.safe_load(config_file().read_text())
    document[section]['ros__parameters'].update(changes)
    path = tmp_path / 'params.yaml'
    path.write_text(yaml.safe_dump(document, sort_keys=False))
    return path


def assert_one_line(completed, *expected):
    """Exit 2, stderr one line holding each of ``expected``, no traceback."""
    assert completed.returncode == 2, (completed.stdout, completed.stderr)
    lines = completed.stderr.strip().splitlines()
    assert len(lines) == 1, completed.stderr
    assert 'Traceback' not in completed.stdout + completed.stderr
    for text in expected:
        assert text in lines[0], lines[0]


def test_a_yaml_syntax_error_is_one_line_and_leaves_no_folder(tmp_path):
    params = tmp_path / 'broken.yaml'
    params.write_text('/**:\n  ros__parameters:\n    load_mass: [1\n')
    output = tmp_path / 'run'
    assert_one_line(run_trial('--params-file', params, '--output', output),
                    f'{params} is not valid YAML at line 4')
    assert not output.exists()


def test_an_unwritable_output_is_one_line(tmp_path):
    blocker = tmp_path / 'a_file'
    blocker.write_text('')
    assert_one_line(run_trial('--output', blocker / 'run'),
                    f'--output {blocker / "run"} cannot be created: Not a directory')
    assert sorted(tmp_path.iterdir()) == [blocker]


@pytest.mark.parametrize('args, expected', [
    (('--law', 'fuzzy'), "argument --law: invalid choice: 'fuzzy'"),
    (('--time-mode', 'foo'), "argument --time-mode: invalid choice: 'foo'"),
    (('--duration', 'nan'), '--duration must be positive and finite'),
])
def test_an_unknown_option_value_is_one_line(tmp_path, args, expected):
    assert_one_line(run_trial('--output', tmp_path / 'run', *args), expected)
    assert not (tmp_path / 'run').exists()


def test_a_time_mode_the_file_does_not_know_is_one_line(tmp_path):
    params = changed_config(tmp_path, '/**', time_mode='foo')
    assert_one_line(run_trial('--params-file', params, '--output', tmp_path / 'run'),
                    "time_mode 'foo' (section /**) is not a time mode")
    assert not (tmp_path / 'run').exists()


def test_a_time_mode_that_contradicts_a_node_section_is_one_line(tmp_path):
    params = changed_config(tmp_path, 'hydraulic_plant', time_mode='wall')
    assert_one_line(
        run_trial('--params-file', params, '--time-mode', 'lockstep', '--output',
                  tmp_path / 'run'),
        "time_mode: wall in the hydraulic_plant section, which contradicts the trial's "
        'lockstep (from --time-mode)')
    assert_one_line(run_trial('--params-file', params, '--output', tmp_path / 'run'),
                    "contradicts the trial's lockstep (from the default)")


def test_the_file_time_mode_stands_unless_time_mode_is_given(tmp_path):
    """The trial's first line names the mode; a node refusing the file ends it (no wait)."""
    params = changed_config(tmp_path, '/**', time_mode='wall', load_mass=-1.0)
    completed = run_trial('--params-file', params, '--output', tmp_path / 'file', '--no-report')
    assert '(wall)' in completed.stdout.splitlines()[0], completed.stdout
    completed = run_trial('--params-file', params, '--output', tmp_path / 'given',
                          '--time-mode', 'lockstep', '--no-report')
    assert '(lockstep)' in completed.stdout.splitlines()[0], completed.stdout
    written = yaml.safe_load((tmp_path / 'given' / 'params.yaml').read_text())
    assert written['/**']['ros__parameters']['time_mode'] == 'lockstep'


@pytest.mark.parametrize('section, change, node, expected', [
    ('backstepping_controller', {'backstepping.k1': -5.0}, 'controller',
     'backstepping.k1 is outside its allowed range'),
    ('backstepping_controller', {'no_such_gain': 1.0}, 'controller', 'no_such_gain'),
    ('/**', {'load_mass': 'heavy'}, 'controller', 'load_mass'),
    ('hydraulic_plant', {'command_timeout': -1.0}, 'plant',
     'command_timeout is outside its allowed range'),
])
def test_a_node_that_refuses_its_parameters_ends_the_trial_at_once(tmp_path, section, change,
                                                                   node, expected):
    """Its own line on the console and exit code 2, not a timeout 30 s later.

    The node refuses to configure (it stays unconfigured: the trial names its reason and
    stops it).  In lockstep the controller starts first: a model value both nodes refuse
    stops it.
    """
    params = changed_config(tmp_path, section, **change)
    output = tmp_path / 'run'
    completed = run_trial('--params-file', params, '--output', output, '--no-report')
    assert completed.returncode == 2, (completed.stdout, completed.stderr)
    last = completed.stderr.strip().splitlines()[-1]
    assert re.match(r'trial failed: \w+ failed to configure while the trial waited for', last), \
        last
    assert expected in last and 'Traceback' not in completed.stderr, completed.stderr
    assert last.startswith(f'trial failed: {node} failed'), last
    # It ended on the refusal, not on a wait running out (how long it took is the machine's).
    assert 'timed out' not in completed.stderr


class TimedLines:
    """The lines of a trial's merged stdout and stderr, each with when it came."""

    def __init__(self, *args):
        self.process = subprocess.Popen([*TRIAL, *map(str, args)], stdout=subprocess.PIPE,
                                        stderr=subprocess.STDOUT, text=True,
                                        start_new_session=True)
        self.lines = []  # (time.monotonic(), line)

    def until(self, text, timeout):
        """Read until a line holds ``text``; return when it came (fail at the end or timeout)."""
        def read():
            line = self.process.stdout.readline()
            assert line, self.text()
            self.lines.append((time.monotonic(), line.rstrip('\n')))
            return text in line
        wait_for(repr(text), read, timeout, period=0.0, seen=self.text)
        return self.lines[-1][0]

    def finish(self, timeout):
        """Read to the end; return the exit code."""
        rest, _ = self.process.communicate(timeout=timeout)
        self.lines += [(time.monotonic(), line) for line in rest.splitlines()]
        return self.process.returncode

    def text(self):
        return '\n'.join(line for _, line in self.lines)

    def kill(self):
        if self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGKILL)
            self.process.wait()


@pytest.mark.slow
@pytest.mark.timeout(400)
def test_a_plant_killed_mid_trial_ends_it_with_a_report_marked_incomplete(tmp_path):
    """SIGKILL of the plant: the trial says so within EARLY_EXIT_LIMIT and reports the bag."""
    output = tmp_path / 'run'
    trial = TimedLines('--duration', 60, '--output', output, '--no-plots')
    try:
        trial.until('simulated in', 300.0)
        plant = int(re.search(r'started plant \(pid (\d+)\)', trial.text()).group(1))
        os.kill(plant, signal.SIGKILL)
        killed = time.monotonic()
        said = trial.until('plant was killed by SIGKILL during the trial', 30.0)
        returncode = trial.finish(120.0)
    finally:
        trial.kill()
    assert said - killed < EARLY_EXIT_LIMIT, said - killed
    assert returncode == 128 + signal.SIGKILL, trial.text()
    last = trial.lines[-1][1]
    assert last.startswith('trial failed: plant was killed by SIGKILL during the trial'), last
    report = json.loads((output / 'report.json').read_text())
    assert 'plant was killed by SIGKILL' in report['incomplete']
    assert 'INCOMPLETE: the trial ended early' in trial.text()
    assert (output / 'bag' / 'metadata.yaml').is_file()
    with Reader(output / 'bag') as reader:
        assert reader.message_count > 0


RECORDER = (sys.executable, '-m', 'hydro_backstepping.tools.recorder')
FILE_SIZE_LIMIT = 3 * 2**20  # [bytes] the bag's third chunk (of 1 MiB) does not fit


def test_an_existing_bag_folder_is_one_line(tmp_path):
    completed = subprocess.run([*RECORDER, '--output', str(tmp_path)], capture_output=True,
                               text=True, timeout=60.0)
    assert_one_line(completed, f'recorder: {tmp_path} exists already; give a new bag folder')


def limit_file_size():
    """In the child: files stop growing at FILE_SIZE_LIMIT (Python ignores SIGXFSZ: EFBIG)."""
    resource.setrlimit(resource.RLIMIT_FSIZE, (FILE_SIZE_LIMIT, FILE_SIZE_LIMIT))


@pytest.mark.slow
@pytest.mark.timeout(400)
def test_a_write_error_stops_recorder_and_trial_and_the_bag_reads_back(tmp_path):
    """The bag cannot grow (a file size limit: EFBIG, as ENOSPC on a full disk).

    The recorder stops at once with one line and exit 1, the bag is finalised up to its last
    chunk written whole, the trial stops and says why, and reports that bag, incomplete.
    """
    output = tmp_path / 'run'
    completed = subprocess.run([*TRIAL, '--duration', '60', '--output', str(output),
                                '--no-plots'], capture_output=True, text=True, timeout=380.0,
                               preexec_fn=limit_file_size)
    last = completed.stderr.strip().splitlines()[-1]
    assert completed.returncode == 1, (completed.stdout, completed.stderr)
    assert last.startswith('trial failed: recorder exited with code 1 during the trial: '
                           f'recorder: writing the bag {output / "bag"} failed: File too '
                           'large'), last
    recorder_log = (output / 'logs' / 'recorder.log').read_text().strip().splitlines()
    assert recorder_log[-1].startswith('recorder: writing the bag'), recorder_log[-3:]
    assert 'Traceback' not in '\n'.join(recorder_log)
    summary = json.loads(recorder_log[-2])
    with Reader(output / 'bag') as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert sum(1 for _ in reader.messages()) == reader.message_count > 0
    assert counts == summary['counts']
    report = json.loads((output / 'report.json').read_text())
    assert 'writing the bag' in report['incomplete']
    assert report['offline_twin']['max_force_difference'] == 0.0


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_the_twin_replays_every_runtime_change_and_flags_a_jump_of_x_d(ros_node, tmp_path):
    """``backstepping.k1`` and ``reference.amplitude`` set mid-trial: the twin stays exact.

    The twin applies each change after the control step the controller applied it after
    (controller/settings), so it differs by 0 N and 0 m; the amplitude change moves x_d at
    once, which the report flags with its size.
    """
    output = tmp_path / 'run'
    trial = TimedLines('--duration', 4, '--output', output, '--no-plots')
    try:
        trial.until('simulated in', 300.0)
        assert set_parameter(ros_node, 'backstepping.k1', 6000.0).successful
        trial.until('simulated in', 60.0)
        assert set_parameter(ros_node, 'reference.amplitude', 0.03).successful
        returncode = trial.finish(300.0)
    finally:
        trial.kill()
    assert returncode == 0, trial.text()
    report = json.loads((output / 'report.json').read_text())
    changes = report['settings']['changes']
    assert [list(change['parameters']) for change in changes] == [
        ['backstepping.k1'], ['reference.amplitude']]
    twin = report['offline_twin']
    assert (twin['max_force_difference'], twin['max_error_difference']) == (0.0, 0.0), twin
    (k1_time, k1_jump), (amplitude_time, amplitude_jump) = twin['reference_jumps']
    assert (k1_time, k1_jump) == (changes[0]['time'], 0.0)
    assert amplitude_time == changes[1]['time'] and abs(amplitude_jump) > 1e-4
    assert any(flag.startswith(f'the runtime change at {amplitude_time:.3f} s made the '
                               f'reference x_d jump') for flag in report['flags']), \
        report['flags']


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_a_wall_trial_whose_recorder_stalls_says_what_it_lost_last_and_in_its_exit_code(
        tmp_path):
    """The recorder stopped 2 s in wall mode; the exit code and the last line say what it lost.

    Its publishers keep 10 samples, so the middleware usually drops what it cannot deliver
    (exit 3, ``trial lost samples: ...`` last); on a machine where the plant itself falls
    behind meanwhile there may be nothing to lose (exit 0).  Either way the trial's verdict is
    the report's (``samples_lost``), and the report accounts for every expected tick.
    """
    output = tmp_path / 'run'
    trial = TimedLines('--duration', 8, '--time-mode', 'wall', '--output', output,
                       '--no-plots')
    try:
        trial.until(' Hz, ', 300.0)  # the first progress line of a wall trial
        recorder = int(re.search(r'started recorder \(pid (\d+)\)', trial.text()).group(1))
        os.kill(recorder, signal.SIGSTOP)
        time.sleep(2.0)
        os.kill(recorder, signal.SIGCONT)
        returncode = trial.finish(300.0)
    finally:
        trial.kill()
    report = json.loads((output / 'report.json').read_text())
    assert report['ticks']['expected'] == 8000
    assert any(line.startswith('ticks: 8000 expected, ') for _, line in trial.lines)
    lost = samples_lost(report)
    if lost:
        assert returncode == 3, trial.text()
        assert trial.lines[-1][1] == f'trial lost samples: {lost}', trial.text()
    else:
        assert returncode == 0, trial.text()


def test_what_a_trial_lost_is_the_middlewares_losses_in_wall_mode_and_every_gap_in_lockstep():
    """Wall mode: a tick missing from every topic may be the plant's own miss, not a loss."""
    ticks = {'missing_from_every_topic': 3, 'missing_spans': '1.000-1.003 s',
             'expected': 10, 'recorded': 7}
    wall = {'time_mode': 'wall', 'ticks': ticks, 'recorder_lost': {'/diagnostics': 2}}
    assert samples_lost(wall) == ''
    wall['recorder_lost']['cylinder/position'] = 5
    assert samples_lost(wall) == 'lost by the middleware: cylinder/position 5'
    lockstep = {'time_mode': 'lockstep', 'ticks': ticks, 'recorder_lost': None}
    assert samples_lost(lockstep) == ('3 ticks missing from every sensor topic '
                                      '(1.000-1.003 s); 7 of 10 ticks recorded')
