"""Sensor faults at the controller node over real DDS, each with its measured reaction time.

Adds to test_controller_node.py (which checks the hold, the named sensor and the restart after a
long loss): how long each fault takes to reach a 0 N command, how long the law takes to run
again once the data is good, and that the in-place resume has no force spike.  The controller
runs on the default configuration holding x_d = 0.15 m against ``sensor_feed`` (the state at
rest at x = 0.15 m), so the force before a fault and after the resume is the holding force.

Both run at a quarter of the default rate.  The rules count control periods, so they are the
same, with a quarter of the messages: the feed, the controller and this process's tapes then
fit in one core of a slow machine (at 1 kHz they took 15 000 message callbacks a second there,
and the controller fell to 55-73 Hz).
"""

import itertools
import math
import time

import pytest
from sensor_msgs.msg import FluidPressure
from std_msgs.msg import Float64

from hydro_backstepping.core.control_loop import COAST_LIMIT, STALE_PERIODS
from hydro_backstepping.nodes.diagnostics import decode_values, find_status
from hydro_backstepping.nodes.qos import QOS
from hydro_backstepping.nodes.sensor_messages import PressureReference
from hydro_backstepping.tools.installed_files import config_file

from support.fault_support import Tape, reaction
from support.listener import Listener
from support.nodes import (
    FEED_SENSORS,
    SENSOR_TOPICS,
    SENSORS,
    message_type,
    set_fault,
    start_feed,
)
from support.polling import wait_for

RATE = 250.0  # [Hz] the controller's and the feed's
STALE_LIMIT = STALE_PERIODS / RATE  # [s] the default stale_periods
# A fault seen by this process -> the 0 N seen by it: for a silence the stale limit and the
# coast limit (the last command kept meanwhile), then a control period, two deliveries and the
# scheduling, which the margin covers on a quiet machine.
HOLD_MARGIN = 0.05  # [s]
RESUME_MARGIN = 0.05  # [s] good data seen -> the law's first status seen
STOPPED_MARGIN = 0.02  # [s] after the first 0 N no status may come (the law does not run)
HELD_COMMANDS = int(0.1 * RATE)
FORCE_TOLERANCE = 0.05  # [N] beyond the largest holding force before the fault (~0.01 N)
CONTROLLER = {'control_rate': RATE, 'reference.kind': 'hold', 'reference.position': 0.15}


@pytest.fixture
def holding(node_process, ros_node, tmp_path):
    """Start the controller holding x = 0.15 m and the feed at once; return listener, tape."""
    listener = Listener(ros_node)
    tape = Tape(ros_node, {sensor: (topic.name, message_type(topic), QOS)
                           for sensor, topic in SENSORS.items()})
    overrides = tmp_path / 'controller.yaml'
    overrides.write_text('backstepping_controller:\n  ros__parameters:\n'
                         + ''.join(f'    {name}: {value}\n' for name, value in CONTROLLER.items()))
    node_process('hydro_backstepping.nodes.controller_node', '--ros-args', '--params-file',
                 config_file(), '--params-file', overrides, name='controller')
    start_feed(node_process, RATE, name='feed')
    listener.wait_matched()
    tape.wait_matched()
    listener.wait('1 s of statuses', lambda: len(listener.statuses) >= RATE, timeout=20.0)
    return listener, tape


def value_of(msg):
    """Return the value a sample carries, a pressure as the model's gauge pressure."""
    return (PressureReference().gauge(msg.fluid_pressure) if isinstance(msg, FluidPressure)
            else msg.position[0])


def stamp_of(msg):
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def is_faulty(fault, msg, previous):
    """Whether ``msg`` (after ``previous``) carries ``fault`` as sensor_feed makes it."""
    if fault == 'nan':
        return math.isnan(value_of(msg))
    if fault == 'out_of_range':
        return value_of(msg) == 1e9
    return stamp_of(msg) < stamp_of(previous)  # backwards


def fault_onset(tape, sensors, fault, set_at):
    """Receive time of the first faulty sample, or of the last sample before a silence."""
    if fault == 'silent':
        return min(tape[sensor][-1].time for sensor in sensors)  # the first one stale
    items = tape.since(sensors[0], set_at - 0.05)
    return next(item.time for previous, item in zip(items, items[1:], strict=False)
                if item.time >= set_at - 0.01 and is_faulty(fault, item.msg, previous.msg))


def first_zero(listener, since):
    """Receive time of the first 0 N command at or after ``since``."""
    wait_for('a 0 N command', lambda: 0.0 in listener.commands_since(since), 5.0)
    return next(item.time for item in listener.commands if item.time >= since
                and item.msg.data == 0.0)


@pytest.mark.timeout(60)
@pytest.mark.parametrize('sensors, fault, problem', [
    (['cylinder_position'], 'silent', 'cylinder/position stale: last sample'),
    (list(FEED_SENSORS), 'silent', 'spool/position stale: last sample'),
    (['cylinder_position'], 'nan', 'cylinder/position invalid: value nan m is not finite'),
    (['piston_pressure'], 'out_of_range', 'cylinder/piston_pressure invalid: value 1e+09 Pa'),
    (['spool_position'], 'backwards', 'spool/position invalid: timestamp went backwards'),
], ids=['cylinder-stops', 'all-stop', 'cylinder-nan',
        'piston-pressure-out-of-range', 'spool-stamps-backwards'])
def test_a_sensor_fault_commands_0_n_in_time_names_the_sensor_and_resumes_without_a_spike(
        holding, ros_node, machine, sensors, fault, problem):
    listener, tape = holding
    before = time.monotonic()
    holding_forces = [status['force'] for status in listener.statuses_since(before - 1.0)]
    assert len(holding_forces) > 10
    set_at = time.monotonic()
    set_fault(ros_node, fault, sensors)
    listener.wait('the named problem', lambda: listener.last_diagnostics()[1].get(
        'problems', '').startswith(problem))
    onset = fault_onset(tape, sensors, fault, set_at)
    zero_at = first_zero(listener, onset)
    name = f'{"all sensors" if len(sensors) > 1 else SENSOR_TOPICS[sensors[0]]} {fault}'
    late_only = STALE_LIMIT + COAST_LIMIT if fault == 'silent' else 0.0
    reaction(f'{name} -> 0 N command', zero_at - onset, machine.limit(late_only, HOLD_MARGIN))
    # The hold goes on at the control rate (test_controller_node checks the rate): the next
    # HELD_COMMANDS commands are all 0 N, however late this process receives them.
    assert set(listener.next_commands(time.monotonic(), HELD_COMMANDS, 2.0)) == {0.0}
    # The law does not run.
    assert not listener.statuses_since(zero_at + machine.limit(0.0, STOPPED_MARGIN))

    cleared = time.monotonic()
    set_fault(ros_node, 'none', sensors)
    listener.wait('the law again', lambda: listener.statuses_since(cleared), 5.0)
    resumed_at = listener.statuses[bisect_index(listener.statuses, cleared)].time
    good = min(max(item.time for item in tape[sensor] if item.time < resumed_at)
               for sensor in sensors)
    limit = machine.limit(0.0, RESUME_MARGIN)
    # As this process saw it; when it got no sample for longer than the limit meanwhile (a
    # busy machine, 126 ms seen), its receipt times say nothing of the controller, and the
    # controller's own figure judges instead: the age of the newest sample when its first
    # step after the resume published its command.
    # The longest silence of every sensor topic here, from the first sample after the clear
    # to the first status.
    receipts = sorted(item.time for sensor in FEED_SENSORS for item in tape.since(sensor, cleared)
                      if item.time <= resumed_at)
    gap = max((later - earlier for earlier, later in itertools.pairwise([*receipts, resumed_at])),
              default=resumed_at - cleared)
    if gap <= limit:
        reaction(f'{name} cleared -> control law runs', resumed_at - good, limit)
    else:
        reaction(f'{name} cleared -> control law runs (by the controller: nothing received '
                 f'here for {1e3 * gap:.0f} ms)',
                 listener.statuses_since(cleared)[0]['sensor_latency'], limit)
    resumed_statuses = int(0.2 * RATE)
    listener.wait('0.2 s of control',
                  lambda: len(listener.statuses_since(resumed_at)) > resumed_statuses)
    resumed = listener.statuses_since(resumed_at)[:resumed_statuses]
    spike = max(abs(status['force']) for status in resumed)
    print(f'{name}: largest |u| after the resume {spike:.3f} N, before the fault '
          f'{max(map(abs, holding_forces)):.3f} N')
    assert spike <= max(map(abs, holding_forces)) + FORCE_TOLERANCE
    assert all(math.isfinite(item.msg.data) for item in listener.commands)
    listener.wait_for_state('running')


def bisect_index(items, start):
    return next(index for index, item in enumerate(items) if item.time >= start)


def test_the_current_sensor_alone_never_holds_the_loop(holding, ros_node):
    listener, _ = holding
    start = time.monotonic()
    with ros_node.publish_at_rate('solenoid/current', Float64, RATE,
                                  lambda index: Float64(data=math.nan), QOS):
        # Counted once the controller discovered this new publisher: on a loaded machine
        # that took more than 10 s (beside two CPU hogs, 0 counted by then).
        listener.wait('invalid current samples counted', lambda: int(
            listener.last_diagnostics()[1].get('invalid_samples.solenoid/current', 0)) > 50,
            timeout=40.0)
        # The law runs on: 100 statuses while the NaN go on (this process may get them late).
        listener.wait('0.4 s of statuses during the NaN', lambda: len(
            listener.statuses_since(start)) > 0.4 * RATE)
    problems = [decode_values(status)['problems'] for item in listener.diagnostics
                if item.time > start
                for status in [find_status(item.msg, 'backstepping_controller')] if status]
    assert problems and not any('solenoid/current' in problem for problem in problems)
