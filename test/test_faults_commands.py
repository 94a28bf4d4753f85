"""Bad force commands to the plant node over real DDS: values, bursts, rivals, a killed sender.

Adds to test_plant_node.py (NaN/Inf with the watchdog already engaged, +1e12, the watchdog of a
stopped rate publisher): subnormal and -1e12 values, NaN between valid commands, a burst, two
publishers, a sender killed with SIGKILL and one that comes back, each with its reaction time.
"""

import math
import time

import pytest
from std_msgs.msg import Float64

from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.nodes.qos import COMMAND_QOS
from hydro_backstepping.nodes.ros_parameters import CLOCK_SPECS
from hydro_backstepping.nodes.topics import PLANT_NODE

from support.fault_support import (
    COMMAND_TIMEOUT,
    WATCHDOG_MARGIN,
    Tape,
    diagnostics_topic,
    plant_status,
    reaction,
    status_values,
    watchdog_limit,
    watchdog_reaction,
)
from support.nodes import SENSORS, message_type, start_plant, start_talker
from support.polling import wait_for

MODEL = ModelParameters()
AMPERE_PER_NEWTON = 1.0 / MODEL.solenoid_force_constant
CURRENT_LIMIT = MODEL.solenoid_force_limit * AMPERE_PER_NEWTON  # [A]
# Diagnostics (10 Hz) are for people; the coil current is the safety reaction, timed above.
# Right after a participant is killed the plant's diagnostics were seen up to 1 s late.
DIAGNOSTICS_MARGIN = 2.0  # [s]
DISCOVERY_MARGIN = 5.0  # [s] a new participant found by the plant: Fast DDS takes up to 2.5 s
BURST_MARGIN = 0.5  # [s] the burst's commands drained, the valid sender's current back
PATIENT_TIMEOUT = 0.2  # [s] the watchdog of the patient_plant fixture
SENSOR_RATE = next(spec.default for spec in CLOCK_SPECS if spec.name == 'sensor_rate')  # [Hz]
MIXED_CURRENTS = 300  # coil currents checked while NaN come between valid commands
CURRENT_NOISE = 0.01  # [A] well above the 1 mA sensor noise
SENSOR_TAPE = {sensor: (topic.name, message_type(topic), 10) for sensor, topic in SENSORS.items()}


@pytest.fixture
def start(node_process, ros_node, tmp_path):
    """Give ``start(**settings)``: the plant and a tape of its current, commands, diagnostics."""
    def start(**settings):
        process = start_plant(node_process, ros_node, tmp_path, **settings)
        tape = Tape(ros_node, {'current': ('solenoid/current', Float64, 10),
                               'command': ('solenoid/force_command', Float64, COMMAND_QOS),
                               'diagnostics': diagnostics_topic()})
        wait_for('the plant current', lambda: tape['current'], 10.0)
        return process, tape
    return start


@pytest.fixture
def plant(start):
    """Start the default plant (its watchdog at COMMAND_TIMEOUT); return it and its tape."""
    return start()


@pytest.fixture
def patient_plant(start):
    """Start the plant with its watchdog at PATIENT_TIMEOUT; return it and its tape.

    For the tests of what the plant does with the values it gets: the test node's 1 kHz
    publisher pauses for more than the default 20 ms now and then on a loaded machine, and a
    trip there would say nothing of the values.
    """
    return start(command_timeout=PATIENT_TIMEOUT)


def current_near(amperes):
    return lambda msg: abs(msg.data - amperes) < CURRENT_NOISE


def test_killed_sender_trips_the_watchdog_and_a_new_one_releases_it(
        plant, node_process, ros_node, machine):
    process, tape = plant
    force = 20.0  # [N]
    talker = start_talker(node_process, force)
    start = time.monotonic()
    tape.wait_first('command', lambda msg: msg.data == force, start, 'the sender on the tape',
                    timeout=15.0)
    tape.wait_first('current', current_near(force * AMPERE_PER_NEWTON), start,
                    'the commanded current', timeout=15.0)
    trips_before = int(plant_status(tape, time.monotonic())[0]['watchdog_trips'])
    talker.kill()  # SIGKILL: no last message, no goodbye to DDS
    killed = time.monotonic()  # the sender published until here (this tape's best-effort
    # copy of its commands can miss the last ones on a busy machine)
    watchdog_reaction(tape, killed, 'commands stop (SIGKILL) -> coil current 0 A',
                      watchdog_limit(machine), COMMAND_TIMEOUT)
    tripped = tape.wait_first(
        'diagnostics', lambda msg: (status_values(msg, PLANT_NODE) or ({},))[0].get(
            'watchdog_active') == 'true', killed, 'watchdog_active in diagnostics')
    reaction('commands stop (SIGKILL) -> watchdog_active in diagnostics',
             tripped.time - killed, machine.limit(0.0, DIAGNOSTICS_MARGIN))
    values, level = status_values(tripped.msg, PLANT_NODE)
    # At least the one trip of the kill: a 1 kHz Python sender on a busy machine can pause for
    # more than 20 ms now and then, which the watchdog counts as well.
    assert int(values['watchdog_trips']) >= trips_before + 1 and level == b'\x01'
    assert float(values['applied_force_command [N]']) == 0.0

    talker = start_talker(node_process, -force)
    back = time.monotonic()
    first = tape.wait_first('command', lambda msg: msg.data == -force, back,
                            'the new sender', timeout=15.0)
    resumed = tape.wait_first('current', current_near(-force * AMPERE_PER_NEWTON), first.time,
                              'the current of the new sender')
    # A new sender process is a new DDS participant: the plant discovers it on its own time,
    # which dominates (the test side may match it first).
    reaction('commands come back (new sender process) -> commanded current',
             resumed.time - first.time, machine.limit(0.0, DISCOVERY_MARGIN))
    # Released: a diagnostics message after the current came back says so (a later one may
    # say active again when this machine pauses the 1 kHz Python sender past the timeout).
    values = plant_status(tape, resumed.time, lambda values: values['watchdog_active'] == 'false',
                          'watchdog released in diagnostics')[0]
    assert int(values['watchdog_trips']) >= trips_before + 1
    assert values['rejected_non_finite'] == '0' and values['limited'] == '0'
    assert process.poll() is None


def test_nan_between_valid_commands_never_moves_the_current_and_alone_trips_the_watchdog(
        patient_plant, ros_node, machine):
    process, tape = patient_plant
    force = 15.0
    sequence = [force, math.nan, math.inf, -math.inf]
    with ros_node.publish_at_rate('solenoid/force_command', Float64, 1000.0,
                                  lambda index: Float64(data=sequence[index % 4]),
                                  COMMAND_QOS) as mixed:
        start = time.monotonic()
        settled = tape.wait_first('current', current_near(force * AMPERE_PER_NEWTON), start,
                                  'the current of the valid commands')
        # A count, not a time: a busy test process receives the current in bursts.
        wait_for(f'{MIXED_CURRENTS} currents during the mixed commands', lambda: len(
            tape.since('current', settled.time)) >= MIXED_CURRENTS, 30.0)
        values = plant_status(tape, time.monotonic())[0]
    currents = [item.msg.data for item in tape.since('current', settled.time)][:MIXED_CURRENTS]
    assert max(abs(current - force * AMPERE_PER_NEWTON) for current in currents) < CURRENT_NOISE
    rejected = int(values['rejected_non_finite'])
    assert 0.5 * 0.75 * mixed.count <= rejected <= 0.75 * mixed.count + 3
    assert values['watchdog_trips'] == '0'  # every fourth command valid: 4 ms < 200 ms

    with ros_node.publish_at_rate('solenoid/force_command', Float64, 1000.0,
                                  lambda index: Float64(data=math.nan), COMMAND_QOS):
        start = time.monotonic()
        tape.wait_first('current', current_near(0.0), start, 'the current at 0 A')
        last_valid = max(item.time for item in tape['command'] if item.msg.data == force)
        dropped = watchdog_reaction(tape, last_valid, 'only NaN commands -> coil current 0 A',
                                    machine.limit(PATIENT_TIMEOUT, WATCHDOG_MARGIN),
                                    PATIENT_TIMEOUT)
        # The first snapshot that counts a trip: one received after the 0 A current may have
        # left the plant before it (a busy test process takes the topics in bursts).
        values = plant_status(tape, dropped.time, lambda values: values['watchdog_trips'] != '0',
                              'plant diagnostics that count the trip')[0]
    assert values['watchdog_active'] == 'true' and values['watchdog_trips'] == '1'
    assert int(values['rejected_non_finite']) > rejected
    assert process.poll() is None


@pytest.mark.parametrize('value, current', [
    (5e-324, 0.0),  # the smallest subnormal: accepted as it is, no force
    (-1e12, -CURRENT_LIMIT),  # limited to -F_max
    (-1e-300, 0.0),
])
def test_subnormal_and_huge_negative_commands_are_applied_as_finite_limited_forces(
        patient_plant, ros_node, value, current):
    process, tape = patient_plant
    with ros_node.publish_at_rate('solenoid/force_command', Float64, 1000.0,
                                  lambda index: Float64(data=value), COMMAND_QOS):
        wait_for('commands counted', lambda: int(plant_status(
            tape, time.monotonic())[0]['commands_received']) > 50, 5.0)
        # From when the commands are counted: a current of 0 A is also what the watchdog
        # holds before the first command arrives.
        counted = time.monotonic()
        settled = tape.wait_first('current', current_near(current), counted, 'the current')
        values = plant_status(tape, settled.time)[0]
    assert values['rejected_non_finite'] == '0' and values['watchdog_active'] == 'false'
    assert int(values['limited']) == (int(values['commands_received'])
                                      if abs(value) > MODEL.solenoid_force_limit else 0)
    assert math.isfinite(float(values['applied_force_command [N]']))
    assert abs(float(values['applied_force_command [N]'])) <= MODEL.solenoid_force_limit
    assert process.poll() is None


def test_a_burst_of_10000_commands_leaves_the_plant_at_rate_counting_every_one_it_saw(
        patient_plant, ros_node, machine):
    process, tape = patient_plant
    force = 10.0
    bad = [math.nan, math.inf, -math.inf, 1e12, -1e12, 5e-324, 3e300, -7.0]
    sensors = Tape(ros_node, SENSOR_TAPE)
    sensors.wait_matched()
    with ros_node.publish_at_rate('solenoid/force_command', Float64, 1000.0,
                                  lambda index: Float64(data=force), COMMAND_QOS):
        tape.wait_first('current', current_near(force * AMPERE_PER_NEWTON), time.monotonic(),
                        'the current before the burst')
        before = plant_status(tape, time.monotonic())[0]
        burst = ros_node.node.create_publisher(Float64, 'solenoid/force_command', COMMAND_QOS)
        messages = [Float64(data=bad[index % len(bad)]) for index in range(10000)]
        burst_start = time.monotonic()
        for message in messages:
            burst.publish(message)
        burst_end = time.monotonic()
        print(f'burst of 10000 commands published in {1e3 * (burst_end - burst_start):.1f} ms')
        recovered = tape.wait_first('current', current_near(force * AMPERE_PER_NEWTON),
                                    burst_end, 'the current after the burst')
        # The burst holds this process's GIL: the 1 kHz sender pauses for as long.
        reaction('burst of 10000 commands -> current of the valid sender again',
                 recovered.time - burst_end, machine.limit(0.0, BURST_MARGIN))
        settled = plant_status(tape, recovered.time)[0]
        after = plant_status(tape, recovered.time + 1.0)[0]
    received = int(after['commands_received']) - int(before['commands_received'])
    rejected = int(after['rejected_non_finite']) - int(before['rejected_non_finite'])
    limited = int(after['limited']) - int(before['limited'])
    assert 0 < rejected <= 3 * 10000 // len(bad)
    assert limited <= 3 * 10000 // len(bad) + received - rejected
    assert received <= 10000 + 1000 * (time.monotonic() - burst_start) + 100
    # The plant's own rate in the second after the current came back: the sensor periods of
    # its wall time but those it missed (its achieved_rate covers one diagnostics period,
    # 100 ms).  Not during the burst: the plant then shares the CPUs with the process that
    # publishes it and takes each command in a callback of its own, which on one core starves
    # it (497 Hz over the whole episode seen there, 736 Hz on two quiet cores).  Half the rate,
    # as the 1 kHz sender and the tapes of this process share them too.
    wall = float(after['wall_time [s]']) - float(settled['wall_time [s]'])
    missed = int(after['sensor_period_overruns']) - int(settled['sensor_period_overruns'])
    rate = (wall * SENSOR_RATE - missed) / wall
    print(f'plant rate in the second after the burst: {rate:.0f} Hz')
    assert machine.rate_floor(SENSOR_RATE, 0.5) <= rate <= SENSOR_RATE, rate
    for key in SENSOR_TAPE:
        wait_for(f'501 {key} readings since the burst',
                 lambda key=key: len(sensors.since(key, burst_start)) > 500, 30.0)
        readings = sensors.since(key, burst_start)
        for item in readings:
            value = (item.msg.position[0] if hasattr(item.msg, 'position')
                     else item.msg.fluid_pressure)
            assert math.isfinite(value), (key, value)
    assert process.poll() is None


def test_two_senders_at_once_last_one_received_wins_and_both_are_counted(patient_plant,
                                                                          ros_node):
    process, tape = patient_plant
    forces = (12.0, -12.0)
    start = time.monotonic()
    first = ros_node.publish_at_rate('solenoid/force_command', Float64, 500.0,
                                     lambda index: Float64(data=forces[0]), COMMAND_QOS)
    second = ros_node.publish_at_rate('solenoid/force_command', Float64, 500.0,
                                      lambda index: Float64(data=forces[1]), COMMAND_QOS)
    with first, second:
        wait_for('0.5 s of two senders', lambda: time.monotonic() > start + 0.5, 2.0)
        values = plant_status(tape, time.monotonic())[0]
    currents = [item.msg.data for item in tape.since('current', start + 0.1)
                if item.time < start + 0.5]
    bound = abs(forces[0]) * AMPERE_PER_NEWTON + CURRENT_NOISE
    assert all(math.isfinite(current) and abs(current) <= bound for current in currents)
    assert values['watchdog_active'] == 'false'
    # Each sender's command was applied in turn (the last received wins), and what was
    # received was counted: how many arrive is the machine's (best-effort commands).
    signs = {math.copysign(1.0, current) for current in currents if abs(current) > bound / 2}
    assert signs == {1.0, -1.0}, currents
    assert 0 < int(values['commands_received']) <= first.count + second.count
    with ros_node.publish_at_rate('solenoid/force_command', Float64, 1000.0,
                                  lambda index: Float64(data=forces[1]), COMMAND_QOS):
        alone = time.monotonic()
        tape.wait_first('current', current_near(forces[1] * AMPERE_PER_NEWTON), alone,
                        'the current of the one sender left')
    assert process.poll() is None
