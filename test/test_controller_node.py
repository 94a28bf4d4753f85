"""The controller node over real DDS: rate, status layout, retuning, sensor loss, bad input.

The node runs as its own process on the default configuration, against the plant node or
against ``sensor_feed`` (a process publishing the four sensor topics at 1 kHz from the state
at rest at x = 0.15 m, with faults on demand); the test side records what the node publishes.
"""

import itertools
import math
import subprocess
import sys
import time

import pytest
from rcl_interfaces.srv import SetParametersAtomically
from rclpy.parameter import Parameter
import yaml

from hydro_backstepping.core.backstepping import BacksteppingGains
from hydro_backstepping.core.control_loop import STALE_PERIODS, STATUS_FIELDS
from hydro_backstepping.core.extended_laws import ExtensionGains
from hydro_backstepping.core.laws import DEFAULT_LAW
from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.core.reference import Sine
from hydro_backstepping.nodes.controller_parameters import controller_groups
from hydro_backstepping.nodes.status import decode
from hydro_backstepping.sim.simulation import Scenario
from hydro_backstepping.tools.installed_files import config_file
from hydro_backstepping.tools.twin import build_twin

from support.listener import Listener
from support.nodes import SENSOR_TOPICS, controller_parameter_file, set_fault
from support.polling import wait_for
from support.services import call, get_parameter, set_parameter

MODEL = ModelParameters()
PERIOD = 1e-3  # [s] default control period
RESTART_PERIODS = 1000  # set by the sensor-loss test
NODE = '/backstepping_controller'
FEED_POSITION = 0.15  # [m] the sensor feed's constant piston position


def test_the_default_config_holds_the_core_defaults():
    with open(config_file()) as stream:
        section = yaml.safe_load(stream)['backstepping_controller']['ros__parameters']
    flat = {}
    for name, value in section.items():
        if isinstance(value, dict):
            flat.update((f'{name}.{field}', inner) for field, inner in value.items())
        else:
            flat[name] = value
    defaults = {spec.name: spec.default for spec in controller_groups(MODEL, 1.0e-3).specs}
    assert set(flat) <= set(defaults)
    assert flat == {name: defaults[name] for name in flat}
    assert {type(value) for value in flat.values()} <= {str, int, float, bool}
    # The gains come from the model: the file that describes the rig sets none of them.
    assert not {name for name in flat if name.split('.')[0] in ('backstepping', 'pid',
                                                                 'extension')}


def test_the_default_yaml_gives_the_node_the_offline_default_gains():
    """The node's gains from the default YAML are the simulator's, on any cylinder."""
    text = config_file().read_text()
    loop, *_ = build_twin(text)  # the loop as the node builds it
    offline, _, _ = Scenario().build()
    assert loop.controller._backstepping_gains == BacksteppingGains.default(MODEL)
    assert offline._backstepping_gains == BacksteppingGains.default(MODEL)
    assert loop.controller._backstepping_gains.k1 == 3000.0
    bore_63 = text.replace('piston_area: 1.140e-3', 'piston_area: 3.117e-3').replace(
        'rod_side_area: 9.42e-4', 'rod_side_area: 2.099e-3')
    loop, *_ = build_twin(bore_63)
    model = loop.controller.model
    assert model.piston_area == 3.117e-3
    assert loop.controller._backstepping_gains == BacksteppingGains.default(model)
    assert loop.controller._backstepping_gains != BacksteppingGains.default(MODEL)
    assert loop.controller._extension_gains == ExtensionGains.for_model(model, 1e-3)


@pytest.mark.dds
def test_help_prints_usage_and_exits_without_ros():
    result = subprocess.run([sys.executable, '-m', 'hydro_backstepping.nodes.controller_node',
                             '--help'],
                            capture_output=True, text=True, timeout=30)
    assert result.returncode == 0, result.stderr
    assert 'usage: controller_node' in result.stdout
    assert '--params-file config/default.yaml' in result.stdout
    assert 'ros2 param set /backstepping_controller' in result.stdout


@pytest.mark.dds
@pytest.mark.parametrize('override, message', [
    ({'backstepping.k2': -1.0}, 'backstepping.k2 is outside its allowed range [0.001, 100000]'),
    ({'law': 'fuzzy'}, "law 'fuzzy' is unknown; valid values are: backstepping, backstepping_"),
    ({'reference.kind': 'square'}, "reference.kind 'square' is unknown; valid values are: sine"),
    ({'reference.frequencies': [0.5, 0.0]},
     'reference.frequencies[1] = 0.0 Hz is outside its allowed range (0, inf)'),
    ({'reference.amplitude': 0.2}, 'the reference reaches x_d = -0.05 m, below [0.03, 0.27] m'),
    ({'control_rate': 5.0}, 'control_rate is outside its allowed range [10, 10000]'),
    ({'backstepping.alpha': 200}, 'backstepping.alpha must be a floating-point number'),
])
def test_invalid_parameters_at_start_up_exit_2_with_one_message(override, message, tmp_path):
    result = subprocess.run(
        [sys.executable, '-m', 'hydro_backstepping.nodes.controller_node', '--ros-args',
         '--params-file', str(config_file()),
         '--params-file', str(controller_parameter_file(tmp_path, override))],
        capture_output=True, text=True, timeout=30)
    assert result.returncode == 2, result.stderr
    assert result.stderr.startswith('backstepping_controller: invalid parameter: ')
    assert message in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


@pytest.mark.timeout(90)
def test_default_config_runs_against_the_plant_at_its_rate_and_status_decodes(
        start_controller, node_process, ros_node, machine):
    listener = Listener(ros_node)
    process = start_controller()
    listener.wait_matched()
    node_process('hydro_backstepping.nodes.plant_node', '--ros-args', '--params-file',
                 config_file())
    # Wait for a second of control, by reference time.
    listener.wait('1 s of control', lambda: listener.statuses and decode(
        listener.statuses[-1].msg)['time'] > 1.0, timeout=30.0)
    # Before the law runs only 0 N is sent: a command that reached this process before the
    # first status did (their deliveries race on a busy machine) is 0 N or one of the law's.
    first = listener.statuses[0].time
    early_forces = {decode(item.msg)['force'] for item in listener.statuses[:100]}
    assert {item.msg.data for item in listener.commands if item.time < first} <= \
        {0.0} | early_forces
    first = listener.statuses[0].msg
    assert tuple(decode(first)) == STATUS_FIELDS
    assert first.layout.dim[0].size == first.layout.dim[0].stride == len(first.data)
    statuses = listener.statuses_since(0.0)
    assert statuses[0]['time'] < 0.01  # the reference clock starts with the sensors
    # A 1 kHz steady-clock timer, as the node measures it (judged below).
    periods = sorted(status['period'] for status in statuses)
    median_period = periods[len(periods) // 2]
    assert median_period > 0.5 * PERIOD
    # The reference runs at the samples' time: a sample stepped on twice repeats its time.
    assert all(later['time'] >= earlier['time'] or later['time'] < 2 * PERIOD
               for earlier, later in zip(statuses, statuses[1:], strict=False))
    reference = Sine()  # the default reference: 0.05 m, 0.5 Hz about 0.15 m
    for status in statuses:
        assert all(math.isfinite(value) for value in status.values())
        assert status['reference_position'] == pytest.approx(
            reference.sample(status['time'])[0], abs=1e-12)
        assert abs(status['force']) <= MODEL.solenoid_force_limit
        assert status['period'] > 0.0 and status['compute_time'] > 0.0
        assert 0.0 <= status['sensor_latency'] < machine.limit(0.0, 0.1)
    # The status is the plant's state as the law saw it: the estimate follows the measurement.
    assert all(abs(status['estimated_position'] - 0.15) < 0.1 for status in statuses)
    assert any(status['force'] != 0.0 for status in statuses)
    message, values = listener.wait_for_state('running')
    assert values['law'] == DEFAULT_LAW and values['control_rate [Hz]'] == '1000'
    # 1 kHz, never more; less only on a machine too busy to hold it, and then the node says so.
    achieved = float(values['achieved_rate [Hz]'])
    assert achieved < 1050.0
    # The tolerance is for a loaded machine (late ticks lengthen periods); it tells 1 kHz from
    # 100 Hz, which beside two CPU hogs the first second of control was (10.4 ms).
    if achieved <= 500.0 or median_period >= machine.limit(PERIOD, PERIOD):
        wait_for('the node to say that it does not hold 1000 Hz',
                 lambda: 'does not hold 1000 Hz' in process.output(), 5.0)
    ended = process.terminate()
    assert (ended.returncode, ended.killed) == (0, False), process.output()
    assert ended.elapsed < machine.limit(0.0, 2.0)
    listener.wait('the final 0 N', lambda: listener.commands[-1].msg.data == 0.0,
                  machine.limit(0.0, 2.0))


@pytest.mark.timeout(60)
def test_valid_changes_take_effect_and_invalid_ones_are_rejected_with_a_reason(
        running, ros_node):
    # The law on the samples' state (not on the state predicted over their age, which moves
    # under the commands while the feed stays where it is).
    process, listener = running(**{'law': 'backstepping', 'reference.kind': 'hold',
                                   'reference.position': 0.15, 'predict_delay': False})
    result = set_parameter(ros_node, 'reference.position', 0.16)
    assert result.successful, result.reason
    start = time.monotonic()
    listener.wait('x_d = 0.16 m', lambda: any(
        status['reference_position'] == 0.16 for status in listener.statuses_since(start)))
    # The feed is at rest at x = 0.15 m, so the velocity estimate is zero: r = alpha e (29).
    status = decode(listener.statuses[-1].msg)  # the newest, after the change
    alpha = get_parameter(ros_node, 'backstepping.alpha')
    assert status['tracking_error'] == pytest.approx(0.01, rel=1e-9)
    assert status['filtered_error'] == pytest.approx(alpha * 0.01, rel=1e-6)
    assert set_parameter(ros_node, 'backstepping.alpha', 100.0).successful
    start = time.monotonic()
    listener.wait('r = 100 e', lambda: any(
        status['filtered_error'] == pytest.approx(100.0 * 0.01, rel=1e-6)
        for status in listener.statuses_since(start)))
    assert get_parameter(ros_node, 'backstepping.alpha') == 100.0

    rejected = {  # (name, value): what the reason says
        ('backstepping.k2', -1.0): 'Parameter backstepping.k2 out of range Min: 0.001',
        ('backstepping.coupling_force', 0.0): 'Parameter backstepping.coupling_force out of '
                                              'range Min: 1.0',
        ('law', 'fuzzy'): "law = 'fuzzy' rejected: law 'fuzzy' is unknown; valid values are: "
                          'backstepping, backstepping_paper, pid',
        ('reference.position', 0.29): 'reference.position = 0.29 rejected: reference: the '
                                      'reference reaches x_d = 0.29 m, above [0.03, 0.27] m',
        ('reference.kind', 'square'): "reference.kind 'square' is unknown; valid values are: "
                                      'sine, multisine, point_to_point, hold',
        ('reference.frequency', 0.0): 'reference.frequency = 0.0 rejected: reference.frequency '
                                      '= 0.0 Hz is outside its allowed range (0, inf)',
        ('reference.amplitude', -0.01): 'Parameter reference.amplitude out of range Min: 0.0',
        ('reference.waypoints', (0.1,)): 'reference.waypoints must be a list of at least 2 '
                                        'number(s) in m',
        ('reference.amplitudes', (0.01, -0.01)): 'reference.amplitudes[1] = -0.01 m is outside '
                                                 'its allowed range [0, inf)',
        ('pid.proportional', -5.0): 'Parameter pid.proportional out of range Min: 0.0',
        ('control_rate', 500.0): 'read-only parameter: control_rate',
        ('estimator.piston_bandwidth', 100.0): 'read-only parameter: estimator.piston_bandwidth',
        ('spool_mass', 0.1): 'read-only parameter: spool_mass',
    }
    for (name, value), reason in rejected.items():
        result = set_parameter(ros_node, name, list(value) if isinstance(value, tuple) else value)
        assert not result.successful, (name, value)
        assert reason in result.reason
    assert get_parameter(ros_node, 'law') == 'backstepping'
    assert get_parameter(ros_node, 'reference.position') == 0.16
    start = time.monotonic()
    listener.wait('status after the rejections', lambda: len(listener.statuses_since(start)) > 50)
    assert listener.statuses_since(start)[-1]['filtered_error'] == pytest.approx(1.0, rel=1e-6)

    # A multisine needs its three arrays changed together: one atomic request.
    changes = {'reference.amplitudes': [0.01, 0.01, 0.01],
               'reference.frequencies': [0.5, 1.0, 2.0], 'reference.phases': [0.0, 0.0, 0.0]}
    request = SetParametersAtomically.Request(parameters=[
        Parameter(name, value=value).to_parameter_msg() for name, value in changes.items()])
    result = call(ros_node, SetParametersAtomically, f'{NODE}/set_parameters_atomically',
                  request).result
    assert result.successful, result.reason
    assert set_parameter(ros_node, 'reference.kind', 'multisine').successful
    start = time.monotonic()
    listener.wait('the multisine', lambda: any(
        status['reference_position'] != 0.16 for status in listener.statuses_since(start)))

    assert set_parameter(ros_node, 'law', 'pid').successful
    listener.wait('law pid in diagnostics',
                  lambda: listener.last_diagnostics()[1].get('law') == 'pid')
    assert process.poll() is None


@pytest.mark.timeout(60)
def test_sensor_loss_keeps_the_command_then_holds_zero_force_names_the_sensor_and_resumes(
        running, ros_node, machine):
    # 1 s instead of the default 0 between a resume in place and a restart: a loaded machine
    # can stretch the test's own short loss (two parameter calls) well past its length.
    process, listener = running(piston=True, restart_periods=RESTART_PERIODS)
    listener.wait('0.3 s of control', lambda: len(listener.statuses) >= 300)

    # A short loss resumes in place: the reference clock runs on through the hold.
    set_fault(ros_node, 'none', ['cylinder_position'])  # the feed's parameter client is ready
    before = listener.statuses_since(0.0)[-1]['time']
    lost = time.monotonic()
    set_fault(ros_node, 'silent', ['cylinder_position'])
    listener.wait('the hold', lambda: 0.0 in listener.commands_since(lost))
    resume = time.monotonic()
    set_fault(ros_node, 'none', ['cylinder_position'])
    listener.wait('status after the resume', lambda: len(listener.statuses_since(resume)) >= 20)
    resumed = listener.statuses_since(resume)[0]['time']
    assert before < resumed < before + RESTART_PERIODS * PERIOD

    # A long one: the last command for the coast limit, then 0 N, then a restart from the
    # measured state on the running reference.
    set_fault(ros_node, 'silent', ['cylinder_position'])
    _, values = listener.wait_for_state('holding: stale cylinder/position')
    assert values['problems'].startswith('cylinder/position stale: last sample')
    assert int(values['coasts']) > 0
    last_sample = listener.pistons[-1].time
    after_loss = [item for item in listener.statuses if item.time > last_sample]
    # The law stops within the stale limit (plus what was in flight to this busy test process;
    # without the limit it would go on for the whole hold).
    assert len(after_loss) <= STALE_PERIODS + machine.limit(0.0, 10 * PERIOD) / PERIOD
    held_from = listener.statuses_since(0.0)[-1]['time']
    time.sleep(1.5 * RESTART_PERIODS * PERIOD)
    # From the first 0 N: the kept commands and those of the law sent before the hold come
    # first.
    held = list(itertools.dropwhile(lambda force: force != 0.0,
                                    listener.commands_since(last_sample)))
    assert len(held) > 20 and set(held) == {0.0}
    resume = time.monotonic()
    set_fault(ros_node, 'none', ['cylinder_position'])
    listener.wait('control after the resume', lambda: listener.statuses_since(resume))
    first = listener.statuses_since(resume)[0]
    # The reference time ran on through the 1.5 s hold, and the estimator starts again from
    # the measured position.
    assert first['time'] > held_from + RESTART_PERIODS * PERIOD
    assert first['estimated_position'] == pytest.approx(FEED_POSITION, abs=1e-5)
    assert listener.wait_for_state('running')[1]['restarts'] == '1'

    set_fault(ros_node, 'silent')
    listener.wait_for_state('holding: stale spool/position, stale cylinder/position, '
                            'stale cylinder/piston_pressure, stale cylinder/rod_pressure')
    set_fault(ros_node, 'none')
    listener.wait_for_state('running')
    assert process.poll() is None


@pytest.mark.timeout(60)
@pytest.mark.parametrize('sensor, fault, state, problem', [
    ('cylinder_position', 'nan', 'holding: invalid cylinder/position',
     'cylinder/position invalid: value nan m is not finite'),
    ('piston_pressure', 'out_of_range', 'holding: invalid cylinder/piston_pressure',
     'cylinder/piston_pressure invalid: value 1e+09 Pa is outside its physical range'),
    # each stamp 1 ms before the last: the step seen grows with the time the controller stalls
    ('rod_pressure', 'backwards', 'holding: invalid cylinder/rod_pressure',
     'cylinder/rod_pressure invalid: timestamp went backwards by '),
    ('spool_position', 'no_joint', 'holding: invalid spool/position',
     "spool/position invalid: no joint 'spool' in the message (joints: ['other'])"),
    ('rod_pressure', 'truncated', 'holding: invalid cylinder/rod_pressure',
     'cylinder/rod_pressure invalid: malformed FluidPressure: unpack_from requires a buffer'),
])
def test_bad_sensor_input_holds_zero_force_and_resumes(running, ros_node, sensor, fault, state,
                                                        problem):
    process, listener = running()
    set_fault(ros_node, fault, [sensor])
    _, values = listener.wait_for_state(state)
    assert values['problems'].startswith(problem)
    assert set(listener.next_commands(time.monotonic(), 100)) == {0.0}
    set_fault(ros_node, 'none', [sensor])
    listener.wait_for_state('running')
    assert int(listener.last_diagnostics()[1][f'invalid_samples.{SENSOR_TOPICS[sensor]}']) > 10
    assert process.poll() is None
    assert all(math.isfinite(item.msg.data) for item in listener.commands)
    assert all(all(math.isfinite(value) for value in item.msg.data)
               for item in listener.statuses)


@pytest.mark.timeout(60)
def test_a_control_rate_the_law_is_not_declared_for_is_warned_of_in_one_line(start_controller):
    """At 250 Hz the law inverts modes of 832 and 632 rad/s: the node says so, and the fix.

    Left to the model, the law at that rate is the PID, which inverts no mode: no warning.
    """
    chosen = start_controller(control_rate=250.0)
    wait_for('the start line', lambda: 'pid law at 250 Hz' in chosen.output(), 30.0)
    assert 'law pid: the default at 250 Hz on this rig, where backstepping_predictive needs ' \
           'control_rate >= 833 Hz' in chosen.output() and 'inverts' not in chosen.output()
    assert chosen.terminate().returncode == 0, chosen.output()
    process = start_controller(control_rate=250.0, law='backstepping')
    wait_for('the warning', lambda: 'law backstepping at 250 Hz inverts' in process.output(),
             30.0)
    line = next(line for line in process.output().splitlines()
                if 'law backstepping at 250 Hz inverts' in line)
    assert '[WARN]' in line and 'raise control_rate to 833 Hz or more' in line
    ended = process.terminate()
    assert ended.returncode == 0, process.output()


@pytest.mark.timeout(60)
def test_transducers_that_miss_the_supply_pressure_are_warned_of_by_the_controller(
        start_controller):
    """A driver's pressure range, given to the controller: 0-5 MPa cannot read PS = 7.2 MPa."""
    process = start_controller(pressure_range_low=0.0, pressure_range_high=5.0e6)
    wait_for('the warning', lambda: 'the pressure transducers read [0, 5e+06] Pa' in
             process.output(), 30.0)
    ended = process.terminate()
    assert ended.returncode == 0, process.output()
