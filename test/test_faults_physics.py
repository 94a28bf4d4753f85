"""Physics limits over real DDS: an end stop held, a load beyond the cylinder, a fast reference.

Adds to test_faults_parameters (a reference outside the stroke is refused at start and at
runtime): commands that drive the piston into an end stop and hold it there, then stop; and
two whole trials (recorder, plant, controller) whose load the cylinder cannot hold or whose
reference the valve cannot follow.  Nothing recorded may be non-finite, the controller says
which condition failed, and the report flags the trial.
"""

from dataclasses import fields, is_dataclass
import json
import math
import time

import numpy as np
import pytest
from rosbags.rosbag2 import Reader
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Float64
import yaml

from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.core.tracking_controller import FAULT_CONDITION_27, FAULT_NAMES
from hydro_backstepping.nodes.sensor_messages import PressureReference
from hydro_backstepping.tools.installed_files import config_file
from hydro_backstepping.tools.report import TYPESTORE

from support.fault_support import Tape, reaction
from support.nodes import start_plant, start_talker
from support.polling import wait_for
from support.ros_harness import NodeProcess

MODEL = ModelParameters()
GAUGE = PressureReference().gauge  # the default ambient_pressure, as the plant runs
STROKE_LOW, STROKE_HIGH = MODEL.stroke_limits
STOP_DEPTH = 1e-5  # [m] end stop compression at full supply (8 um) and an encoder count
HOLD_OFFSET = 5e-4  # [m] how far the piston may come off the stop as the spool centres
# [m/s] the piston speed the whole of PS - PT across the piston seal allows with a closed valve
LEAKAGE_CREEP = (MODEL.internal_leakage * (MODEL.supply_pressure - MODEL.tank_pressure)
                 / MODEL.rod_side_area)
TRIAL_SECONDS = 3.0
# The end-stop test's watchdog: a 1 kHz Python sender on a loaded machine pauses for more than
# the default 20 ms now and then, and each trip lets the piston off the stop it is pushed into.
END_STOP_COMMAND_TIMEOUT = 0.2  # [s]


def floats(value):
    """Every floating-point number in a deserialised message, depth first."""
    if isinstance(value, float):
        yield value
    elif isinstance(value, np.ndarray) and value.dtype.kind == 'f':
        yield from value.tolist()
    elif isinstance(value, list):
        for item in value:
            yield from floats(item)
    elif is_dataclass(value):
        for field in fields(value):
            yield from floats(getattr(value, field.name))



def non_finite_messages(bag):
    """Per topic: (messages read, messages holding a non-finite number)."""
    counts = {}
    with Reader(bag) as reader:
        for connection, _, raw in reader.messages():
            message = TYPESTORE.deserialize_cdr(raw, connection.msgtype)
            read, bad = counts.get(connection.topic, (0, 0))
            counts[connection.topic] = (read + 1, bad + (not all(map(math.isfinite,
                                                                     floats(message)))))
    return counts


@pytest.mark.timeout(90)
@pytest.mark.parametrize('force, stop', [(MODEL.solenoid_force_limit, STROKE_HIGH),
                                         (-MODEL.solenoid_force_limit, STROKE_LOW)],
                         ids=['extend', 'retract'])
def test_a_piston_held_in_its_end_stop_stays_there_finite_and_holds_when_commands_stop(
        node_process, ros_node, tmp_path, machine, force, stop):
    start_plant(node_process, ros_node, tmp_path, command_timeout=END_STOP_COMMAND_TIMEOUT)
    tape = Tape(ros_node, {'x': ('cylinder/position', JointState, 10),
                           'pp': ('cylinder/piston_pressure', FluidPressure, 10),
                           'pr': ('cylinder/rod_pressure', FluidPressure, 10),
                           'current': ('solenoid/current', Float64, 10)})
    tape.wait_matched()
    started = time.monotonic()
    talker = start_talker(node_process, force)
    arrived = tape.wait_first('x', lambda msg: abs(msg.position[0] - stop) < STOP_DEPTH,
                              started, f'the piston at its end stop {stop:g} m', timeout=10.0)
    # From the sender's start: its discovery takes most of it.
    reaction(f'{force:+g} N held -> piston in the end stop', arrived.time - started,
             machine.limit(0.0, 10.0))
    wait_for('1 s against the stop', lambda: tape['x'][-1].time > arrived.time + 1.0, 10.0)
    pushed = [item.msg.position[0] for item in tape.since('x', arrived.time)]
    assert max(abs(x - stop) for x in pushed) < STOP_DEPTH, (min(pushed), max(pushed))
    for key in ('x', 'pp', 'pr'):
        values = [item.msg.position[0] if key == 'x' else item.msg.fluid_pressure
                  for item in tape[key]]
        assert all(map(math.isfinite, values)), key
    # Held against the stop with the valve open: one chamber at supply, the other at tank.
    high_side = 'pp' if force > 0.0 else 'pr'
    held = [GAUGE(item.msg.fluid_pressure) for item in tape.since(high_side, arrived.time + 0.5)]
    assert held and max(abs(pressure - MODEL.supply_pressure) for pressure in held) \
        < 0.02 * MODEL.supply_pressure, (min(held), max(held))  # absolute on the wire

    talker.kill()
    # How soon the watchdog answers a killed sender is timed in test_faults_commands; here what
    # counts is what the piston does once the current is 0 A.
    centred = tape.wait_first('current', lambda msg: abs(msg.data) < 0.01, time.monotonic(),
                              'the coil current at 0 A').time
    wait_for('1 s of hold', lambda: tape['x'][-1].time > centred + 1.0, 10.0)
    # The spool rings through centre as its spring returns it (damping ratio 0.32): the other
    # edge opens for a few ms and lets the piston off the stop (7 and 87 um offline, up to
    # 223 um here); then the centred valve holds it, creeping no faster than the seal leaks.
    hold = [item.msg.position[0] for item in tape.since('x', centred)]
    assert max(abs(x - stop) for x in hold) < HOLD_OFFSET
    still = tape.since('x', centred + 0.5)
    creep = abs(still[-1].msg.position[0] - still[0].msg.position[0]) / (
        still[-1].time - still[0].time)
    print(f'creep after the hold: {1e6 * creep:.1f} um/s')
    assert creep < LEAKAGE_CREEP


def merge(values, changes):
    """Update nested parameter ``values`` in place with nested ``changes``."""
    for name, change in changes.items():
        if isinstance(change, dict):
            merge(values[name], change)
        else:
            values[name] = change


def run_trial(tmp_path, plant_section=None, controller_section=None, model_section=None):
    """Run a trial with changes to the default configuration; return its report and folder."""
    document = yaml.safe_load(config_file().read_text())
    for section, changes in (('/**', model_section), ('hydraulic_plant', plant_section),
                             ('backstepping_controller', controller_section)):
        merge(document[section]['ros__parameters'], changes or {})
    params = tmp_path / 'params.yaml'
    params.write_text(yaml.safe_dump(document, sort_keys=False))
    output = tmp_path / 'trial'
    process = NodeProcess('hydro_backstepping.tools.trial', '--duration', TRIAL_SECONDS,
                          '--params-file', params, '--output', output, '--no-plots',
                          log_dir=tmp_path, name='trial').start()
    try:
        returncode = process.process.wait(180.0)
    finally:
        process.terminate()
    assert returncode == 0, process.output()
    report = json.loads((output / 'report.json').read_text())
    print('\n'.join(f'FLAG: {flag}' for flag in report['flags']))
    counts = non_finite_messages(output / 'bag')
    print(f'messages read, non-finite: {counts}')
    assert all(read for read, _ in counts.values()) and not any(
        bad for _, bad in counts.values()), counts
    logs = '\n'.join(path.read_text(errors='replace') for path in output.rglob('*.log'))
    return report, process.output() + logs


@pytest.mark.dds
@pytest.mark.slow
@pytest.mark.timeout(240)
def test_a_load_beyond_the_cylinder_is_warned_of_flagged_as_27_and_nothing_is_non_finite(
        tmp_path):
    load = 9000.0  # the cylinder holds at most PS AP = 8175 N
    report, output = run_trial(tmp_path, model_section={'load_force': load})
    assert output.count('beyond what the cylinder can hold') >= 2  # the plant and controller
    flags = '\n'.join(report['flags'])
    assert 'condition (27) violated' in flags
    assert f'steps: {FAULT_NAMES[FAULT_CONDITION_27]}' in flags
    assert report['conditions']['fault_steps'][FAULT_NAMES[FAULT_CONDITION_27]] > 1000


@pytest.mark.dds
@pytest.mark.slow
@pytest.mark.timeout(240)
def test_a_reference_faster_than_the_valve_is_warned_of_and_flagged_at_the_force_limit(
        tmp_path):
    report, output = run_trial(tmp_path, controller_section={'reference': {'frequency': 2.0}})
    assert 'of what the valve can give' in output  # the controller's line at start
    assert any(flag.startswith('the law asked for more than the solenoid force limit')
               for flag in report['flags'])
    assert any(flag.startswith('beyond the rig: the reference asks for')
               for flag in report['flags'])
    assert report['conditions']['force_limited_fraction'] > 0.05
