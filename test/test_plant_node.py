"""The plant node over real DDS, in its own process: topics, watchdog, bad input, parameters."""

import math
from pathlib import Path
import subprocess
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import pytest
from rcl_interfaces.msg import ParameterType
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Float64
import yaml

from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.nodes import cdr, plant_node
from hydro_backstepping.nodes.qos import COMMAND_QOS
from hydro_backstepping.nodes.ros_parameters import CLOCK_SPECS, MODEL_SPECS
from hydro_backstepping.nodes.sensor_messages import (
    AMBIENT_PRESSURE,
    SENSOR_FRAMES,
    stamp_nanoseconds,
)
from hydro_backstepping.sim.plant import PlantState

from support.fault_support import Tape, diagnostics_topic, plant_status
from support.nodes import PLANT_TOPICS, message_type, start_plant
from support.polling import wait_for

CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'default.yaml'
MODULE = 'hydro_backstepping.nodes.plant_node'
PARAMS = ('--ros-args', '--params-file', CONFIG)
MODEL = ModelParameters()
CURRENT_PER_NEWTON = 1.0 / MODEL.solenoid_force_constant  # [A/N]
SENSORS = [(topic.name, message_type(topic)) for topic in PLANT_TOPICS]


def test_yaml_section_holds_every_plant_parameter_with_its_default():
    config = yaml.safe_load(CONFIG.read_text())
    section = dict(config['hydraulic_plant']['ros__parameters'])
    assert section.pop('sensor_frames') == {
        name.split('.')[1]: default for name, default in SENSOR_FRAMES.values()}
    groups = plant_node.plant_groups()
    specs = groups.plant.specs + groups.sensors.specs + groups.node.specs
    assert {name: type(value) for name, value in section.items()} == {
        spec.name: type(spec.default) for spec in specs}
    assert section == {spec.name: spec.default for spec in specs}
    shared = config['/**']['ros__parameters']
    # time_mode is left to its default (wall: a node started by hand) and to the trial
    # (lockstep unless --time-mode or a file says otherwise).
    clock = [spec for spec in CLOCK_SPECS if spec.name != 'time_mode']
    assert set(shared) == {spec.name for spec in MODEL_SPECS + tuple(clock) + (AMBIENT_PRESSURE,)}
    assert shared[AMBIENT_PRESSURE.name] == AMBIENT_PRESSURE.default
    assert {spec.name: shared[spec.name] for spec in clock} == {
        spec.name: spec.default for spec in clock}


@pytest.mark.dds
def test_help_prints_the_usage_and_exits_without_ros():
    result = subprocess.run([sys.executable, '-m', MODULE, '--help'], capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 0
    assert result.stdout.startswith(f'usage: {plant_node.USAGE}')
    assert '[INFO]' not in result.stdout + result.stderr


@pytest.mark.dds
@pytest.mark.parametrize('setting, message', [
    ('spool_mass: 100.0', 'spool_mass is outside its allowed range [0.0001, 10] kg'),
    ('sensor_rate: 1000', 'sensor_rate must be a floating-point number'),
    ('lvdt_noise: -1.0e-6', 'lvdt_noise is outside its allowed range [0, 0.0001] m'),
    ('matched: 1', 'matched must be true or false'),
    ('rod_side_area: 2.0e-3', 'must be smaller than piston_area'),
    ('initial_piston_position: 0.29', 'outside the stroke [0.025, 0.275] m'),
    ('sensor_frames: {rod_pressure: /rod}', 'sensor_frames.rod_pressure must be a frame name'),
    ('ambient_pressure: 3.0e+5', 'ambient_pressure is outside its allowed range'),
])
def test_invalid_start_parameters_end_with_one_clear_message(tmp_path, setting, message):
    override = tmp_path / 'override.yaml'
    override.write_text(f'hydraulic_plant:\n  ros__parameters:\n    {setting}\n')
    command = [sys.executable, '-m', MODULE, '--ros-args', '--params-file', override]
    result = subprocess.run(command, capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith('hydraulic_plant: invalid parameter: ')
    assert message in lines[0]


def test_sensor_topics_at_their_rate_with_types_and_units(node_process, ros_node, tmp_path,
                                                          machine):
    start_plant(node_process, ros_node, tmp_path)
    tape = Tape(ros_node, {'diagnostics': diagnostics_topic()})
    # One 1 kHz subscription at a time: the test process must keep up with what it checks.
    cylinder = [item.msg for item in ros_node.collect('cylinder/position', JointState,
                                                      duration=2.0)]
    received = {topic: [item.msg for item in ros_node.collect(topic, msg_type, count=100)]
                for topic, msg_type in SENSORS}
    # The floor of the plant's own rate below: on one core the plant shares it with this
    # process, which receives at 1 kHz too (835 Hz seen).
    assert len(cylinder) >= 2.0 * machine.rate_floor(1000.0, 0.75), \
        f'{len(cylinder)} encoder messages in 2 s'
    # Stamped with the tick's time on the plant's grid, however late its timer fired: whole
    # periods apart, a tick apart at the median.
    stamps = np.array([stamp_nanoseconds(msg.header.stamp) for msg in cylinder])
    assert np.all(np.diff(stamps) % 1_000_000 == 0) and np.all(np.diff(stamps) > 0)
    assert np.median(np.diff(stamps)) == 1_000_000
    types = dict(ros_node.node.get_topic_names_and_types())
    for topic, msg_type in SENSORS:
        assert types[f'/{topic}'] == [f'{msg_type.__module__.split(".")[0]}/msg/'
                                      f'{msg_type.__name__}']
    rest = PlantState.at_rest(MODEL)
    assert all(msg.name == ['cylinder'] and len(msg.velocity) == 0 for msg in cylinder)
    assert cylinder[-1].header.frame_id == 'cylinder_position_sensor'
    position = cylinder[-1].position[0]
    assert position == pytest.approx(rest.piston_position, abs=1e-3)  # [m], creeping
    assert position / 1e-6 == pytest.approx(round(position / 1e-6), abs=1e-6)  # 1 um counts
    spool = received['spool/position'][-1]
    assert spool.name == ['spool'] and abs(spool.position[0]) < 1e-5  # [m], centred
    assert spool.header.frame_id == 'spool_position_sensor'
    for topic in ('cylinder/piston_pressure', 'cylinder/rod_pressure'):
        pressure = received[topic][-1]
        # Absolute (test_sensor_messages.py), an atmosphere above the model's gauge pressure.
        assert 1.0e6 < pressure.fluid_pressure < MODEL.supply_pressure  # [Pa]
        assert pressure.variance == pytest.approx(1.0e4 ** 2)
        assert pressure.header.frame_id == topic.split('/')[1] + '_sensor'
    current = [msg.data for msg in received['solenoid/current']]
    assert abs(sum(current) / len(current)) < 1e-3  # [A]: no command, 1 mA noise
    assert 2e-4 < max(current) - min(current) < 1e-2
    values, _ = plant_status(tape, time.monotonic())
    assert values['watchdog_active'] == 'true' and values['commands_received'] == '0'
    # A rate, not a tick count: within 25 % of 1 kHz on a quiet machine (907 Hz seen loaded).
    rate = float(values['achieved_rate [Hz]'])
    assert machine.rate_floor(1000.0, 0.75) <= rate <= 1250.0, rate
    window = ros_node.collect('diagnostics', DiagnosticArray, duration=1.0)
    assert machine.rate_floor(10.0, 0.7) <= len(window) <= 12  # 10 Hz


def test_matched_mode_publishes_true_velocities(node_process, ros_node, tmp_path):
    start_plant(node_process, ros_node, tmp_path, matched=True)
    for topic in ('cylinder/position', 'spool/position'):
        msg = ros_node.collect(topic, JointState, count=5)[-1].msg
        assert len(msg.velocity) == 1 and math.isfinite(msg.velocity[0])
    pressure = ros_node.collect('cylinder/piston_pressure', FluidPressure, count=20)
    values = np.array([item.msg.fluid_pressure for item in pressure])
    # Ideal sensors: the pressure drifts smoothly (leakage), with none of the 10 kPa noise of
    # the default transducers, whose second differences have a median of about 16 kPa.  (A
    # tick that caught up on missed periods adds the drift of those periods, about 0.2 kPa
    # each.)
    assert np.median(np.abs(np.diff(values, 2))) < 1e3


def test_watchdog_engages_within_its_timeout_and_releases(node_process, ros_node, tmp_path,
                                                          machine):
    timeout = 0.05
    start_plant(node_process, ros_node, tmp_path, command_timeout=timeout)
    tape = Tape(ros_node, {'current': ('solenoid/current', Float64, 10),
                           'diagnostics': diagnostics_topic()})
    tape.wait_matched()
    force = 10.0
    commanded = force * CURRENT_PER_NEWTON  # [A]
    sent = []  # send times

    def make(index):
        sent.append(time.monotonic())
        return Float64(data=force)

    def near(amperes, tolerance=5e-3):
        return lambda msg: abs(msg.data - amperes) < tolerance

    # Waits on what arrives, not windows of time: a test process on one busy core can get no
    # current at all for 0.3 s.
    with ros_node.publish_at_rate('solenoid/force_command', Float64, 1000.0, make,
                                  COMMAND_QOS):
        tape.wait_first('current', near(commanded), time.monotonic(), 'the commanded current',
                        timeout=30.0)
    stopped = sent[-1]
    dropped = tape.wait_first('current', near(0.0, 0.05), stopped, 'the current at 0 A',
                              timeout=10.0).time
    # The upper slack covers the delivery of the current to this process, which a busy 2-core
    # machine holds up by 0.1 s at times; test_command_gate.py times the watchdog itself.
    assert dropped - stopped < machine.limit(timeout, 0.2)
    earliest = timeout - 0.005  # [s] from the last command to the current at 0 A
    # Not early, unless this 1 kHz sender paused past the timeout just before its last command
    # (seen once, quiet: the current at 0 A 8.7 ms after it): the plant then tripped in the
    # pause, before that command came.
    pause = max(later - earlier for earlier, later in zip(sent, sent[1:], strict=False)
                if later > stopped - 0.1)
    print(f'current at 0 A {1e3 * (dropped - stopped):.1f} ms after the last command; the '
          f"sender's longest pause in its last 0.1 s {1e3 * pause:.1f} ms")
    if pause < earliest:
        assert dropped - stopped > earliest
    # The first status that says so: one received after the current at 0 A may have left the
    # plant before it.
    values, level = plant_status(
        tape, dropped, lambda values: values['watchdog_active'] == 'true',
        'the watchdog active in diagnostics')
    # At least the trip of the stop: the test's 1 kHz sender can pause past 50 ms when busy.
    assert int(values['watchdog_trips']) >= 1
    assert level == b'\x01'  # WARN while holding 0 N
    with ros_node.publish_at_rate('solenoid/force_command', Float64, 1000.0, make,
                                  COMMAND_QOS):
        back = tape.wait_first('current', near(commanded), time.monotonic(),
                               'the current again', timeout=30.0)
        _, level = plant_status(
            tape, back.time, lambda values: values['watchdog_active'] == 'false',
            'the watchdog released in diagnostics')
    assert level == b'\x00'


def test_non_finite_huge_and_malformed_commands_never_reach_the_physics(node_process, ros_node,
                                                                       tmp_path):
    plant = start_plant(node_process, ros_node, tmp_path)
    tape = Tape(ros_node, {'current': ('solenoid/current', Float64, 10),
                           'diagnostics': diagnostics_topic()})
    tape.wait_matched()
    truncated = cdr.float64_bytes(1.0)[:8]  # no Float64: ignored, and said so
    with ros_node.publish_at_rate('solenoid/force_command', Float64, 1000.0,
                                  lambda index: truncated, COMMAND_QOS):
        wait_for('the plant to log a malformed command', lambda: 'malformed Float64: ' in
                 plant.stderr_path.read_text(), 30.0)
    assert plant.process.poll() is None
    values, _ = plant_status(tape, time.monotonic())
    assert values['commands_received'] == '0'
    bad = [math.nan, math.inf, -math.inf]
    limit = MODEL.solenoid_force_limit * CURRENT_PER_NEWTON  # 2.4 A
    # Counts, not windows of time: the plant first has to match each new publisher.
    with ros_node.publish_at_rate('solenoid/force_command', Float64, 1000.0,
                                  lambda index: Float64(data=bad[index % 3]), COMMAND_QOS) as sent:
        start = time.monotonic()
        plant_status(tape, start, lambda values: int(values['rejected_non_finite']) >= 100,
                     '100 rejected commands', timeout=30.0)
        wait_for('11 currents during the bad commands',
                 lambda: len(tape.since('current', start)) > 10, 30.0)
    rejected = sent.count
    during_bad = tape.since('current', start)
    with ros_node.publish_at_rate('solenoid/force_command', Float64, 1000.0,
                                  lambda index: Float64(data=1e12), COMMAND_QOS):
        huge = time.monotonic()
        reached = tape.wait_first('current', lambda msg: abs(msg.data - limit) < 5e-3, huge,
                                  'the current at the limit', timeout=30.0)
        wait_for('100 currents at the limit', lambda: len(tape.since('current', reached.time))
                 >= 100, 30.0)
        values, _ = plant_status(tape, time.monotonic())
    assert len(during_bad) > 10 and all(abs(item.msg.data) < 0.01 for item in during_bad)
    readings = [item.msg.data for item in tape.since('current', huge)]
    assert all(math.isfinite(reading) and abs(reading) < limit + 0.01 for reading in readings)
    # Commands sent before the plant matched the new publisher are lost; the rest all count.
    assert 100 <= int(values['rejected_non_finite']) <= rejected
    assert int(values['limited']) > 0
    # Limited commands count as received (they feed the watchdog); whether it is active when
    # the snapshot is taken depends on this process's 1 kHz sender keeping its pace.
    assert int(values['commands_received']) == (int(values['rejected_non_finite'])
                                                + int(values['limited']))
    for key in ('piston_position [m]', 'piston_pressure [Pa]', 'rod_pressure [Pa]'):
        assert math.isfinite(float(values[key]))


def wait_future(future, timeout=10.0):
    wait_for('an answer from the parameter service', future.done, timeout)
    return future.result()


def test_runtime_parameter_changes_are_validated(node_process, ros_node, tmp_path):
    start_plant(node_process, ros_node, tmp_path)
    client = AsyncParameterClient(ros_node.node, 'hydraulic_plant')
    assert client.wait_for_services(timeout_sec=10.0)

    def set_one(name, value):
        result = wait_future(client.set_parameters([Parameter(name, value=value)]))
        return result.results[0]

    rejected_range = set_one('lvdt_noise', -1.0)
    assert not rejected_range.successful and 'lvdt_noise' in rejected_range.reason
    crossed = set_one('pressure_range_low', 2.0e7)
    assert not crossed.successful
    assert 'must be below pressure_range_high' in crossed.reason
    read_only = set_one('spool_mass', 0.06)
    assert not read_only.successful and 'read-only' in read_only.reason
    assert set_one('command_timeout', 0.05).successful
    assert set_one('lvdt_noise', 5.0e-6).successful
    values = wait_future(client.get_parameters(['command_timeout', 'lvdt_noise', 'spool_mass']))
    assert [value.double_value for value in values.values] == [0.05, 5.0e-6, 0.05]
    described = wait_future(client.describe_parameters(['spool_mass'])).descriptors[0]
    assert described.read_only and described.type == ParameterType.PARAMETER_DOUBLE
    assert '[kg]' in described.description
    assert described.floating_point_range[0].to_value == 10.0


def test_sigint_stops_the_node_cleanly_within_2_s(node_process, ros_node, tmp_path, machine):
    plant = start_plant(node_process, ros_node, tmp_path)
    ros_node.collect('solenoid/current', Float64, count=10)
    ended = plant.terminate(timeout=5.0)
    assert ended.returncode == 0 and not ended.killed
    assert ended.elapsed < machine.limit(0.0, 2.0)
    assert 'Traceback' not in plant.stderr_path.read_text()
