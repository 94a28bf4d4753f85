"""Signals to the nodes mid-trial and a controller restart, over real DDS in separate processes.

Adds to test_plant_node / test_controller_node (SIGINT of an idle node), test_recorder (SIGTERM
and SIGKILL of the recorder) and test_trial (Ctrl-C of the whole trial): SIGINT and SIGTERM to
each node while the loop runs and the recorder records, what the other node does about it, the
controller killed and started again mid-trial, and the recorder paused.
"""

import math
import os
from pathlib import Path
import signal
import statistics
import time

import pytest
from rosbags.rosbag2 import Reader
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from hydro_backstepping.core.control_loop import COAST_LIMIT
from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.nodes.qos import QOS
from hydro_backstepping.nodes.status import decode
from hydro_backstepping.nodes.topics import SPOOL_POSITION, TRIAL_TOPICS
from hydro_backstepping.tools import report
from hydro_backstepping.tools.installed_files import config_file

from support.fault_support import (
    COMMAND_TIMEOUT,
    Tape,
    diagnostics_topic,
    plant_diagnostics,
    reaction,
    watchdog_limit,
    watchdog_reaction,
)
from support.listener import Listener
from support.nodes import UDP_LOOPBACK_ENV, recorder_summary
from support.polling import wait_for

# Each test runs a whole loop (recorder, plant, controller) by hand and times what happens.
pytestmark = [pytest.mark.slow, pytest.mark.timing]

MODEL = ModelParameters()
PARAMS = ('--ros-args', '--params-file', config_file())
STOP_MARGIN = 2.0  # [s] from the signal to the exit of a node
# [s] the recorder drains what its subscriptions hold first (the trial allows it 20 s)
RECORDER_STOP_MARGIN = 20.0
STALE_LIMIT = 5e-3  # [s] the controller's default
PERIOD = 1e-3  # [s] the default control period
HOLD_MARGIN = 0.05  # [s] beyond the stale limit: a period, deliveries, scheduling
# The trial's controller, the one the restart test kills, talks over UDP (UDP_LOOPBACK_ENV):
# killed while its topics used shared memory, it left a port lock that blocked the plant's
# publish() for 1-4.4 s (docs/install.md, UDP loopback); over UDP the plant's longest tick
# stayed within 33 ms.
LONGEST_TICK_MARGIN = 0.5  # [s] around a SIGKILL of the controller
MEDIAN_ERROR_LIMIT = 5e-3  # [m] after the restart, see the restart test
PAUSE = 0.3  # [s] the recorder stopped (SIGSTOP), as an overloaded machine can leave it


def wait_tracking(listener, seconds, timeout=40.0):
    """Wait until the controller has run the law for ``seconds`` of reference time."""
    listener.wait(f'{seconds} s of tracking', lambda: listener.statuses and decode(
        listener.statuses[-1].msg)['time'] > seconds, timeout)


@pytest.fixture
def trial(node_process, ros_node, tmp_path, machine):
    """Start recorder, plant and controller on the default configuration; wait for the law.

    All three at once: no test here counts what the bag holds of the first second, and each
    process takes about a second to start.
    """
    bag = tmp_path / 'bag'
    listener = Listener(ros_node)
    tape = Tape(ros_node, {'current': ('solenoid/current', Float64, QOS),
                           'diagnostics': diagnostics_topic()})
    recorder = node_process('hydro_backstepping.tools.recorder', '--output', bag, name='recorder')
    plant = node_process('hydro_backstepping.nodes.plant_node', *PARAMS, name='plant')
    controller = node_process('hydro_backstepping.nodes.controller_node', *PARAMS,
                              env=UDP_LOOPBACK_ENV, name='controller')
    wait_for('the recorder', lambda: 'matched' in recorder.stdout_path.read_text()
             or recorder.poll() is not None or ros_node.node.count_subscribers(
                 'controller/status') > 0, 30.0)
    wait_for('the coil current', lambda: tape['current'], 30.0)
    listener.wait_matched(30.0)
    wait_tracking(listener, 1.0)
    return {'recorder': recorder, 'plant': plant, 'controller': controller, 'bag': bag,
            'listener': listener, 'tape': tape, 'machine': machine}


def read_bag(bag):
    """Message count per topic of a closed bag, read with rosbags."""
    with Reader(bag) as reader:
        return {connection.topic: connection.msgcount for connection in reader.connections}


def stop(trial, name, sig, margin=STOP_MARGIN):
    """Stop ``trial[name]`` with ``sig``; it must exit 0 within the margin, scaled."""
    process, limit = trial[name], trial['machine'].limit(0.0, margin)
    ended = process.terminate(sig, timeout=limit + 3.0)
    assert ended.returncode == 0 and not ended.killed, process.output()
    assert 'Traceback' not in process.stderr_path.read_text()
    reaction(f'{signal.Signals(sig).name} to {process.name} mid-trial -> exit 0',
             ended.elapsed, limit)


def stop_recorder_and_read(trial, sig):
    """Stop the recorder; return the message count per topic of its closed bag."""
    stop(trial, 'recorder', sig, RECORDER_STOP_MARGIN)
    counts = read_bag(trial['bag'])
    print(f'bag: {counts}')
    assert {topic.path() for topic in TRIAL_TOPICS} <= set(counts)
    # Not asserted: that every topic has messages.  A recorder that matches a node late (seen
    # when it was started first, as the trial starts it, and the nodes after it) at times
    # records none of that node's topics; test_trial checks completeness of a whole trial.
    return counts


@pytest.mark.timeout(120)
@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_controller_stopped_mid_trial_sends_0_n_and_the_plant_holds(trial, sig):
    listener, tape = trial['listener'], trial['tape']
    stop(trial, 'controller', sig)
    assert listener.commands[-1].msg.data == 0.0  # the last word is 0 N
    stopped = time.monotonic()
    dropped = tape.wait_first('current', lambda msg: abs(msg.data) < 0.01, stopped - 0.1,
                              'the coil current at 0 A')
    print(f'coil current at 0 A {1e3 * (dropped.time - listener.commands[-1].time):.1f} ms after '
          'the last command')
    stop(trial, 'plant', sig)
    stop_recorder_and_read(trial, sig)


@pytest.mark.timeout(120)
@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_plant_stopped_mid_trial_the_controller_holds_0_n_within_its_stale_and_coast_limits(
        trial, sig):
    listener = trial['listener']
    stop(trial, 'plant', sig)
    last_sample = max(item.time for item in trial['tape']['current'])
    held = listener.wait_for_state('holding: stale spool/position, stale cylinder/position, '
                                   'stale cylinder/piston_pressure, stale cylinder/rod_pressure')
    assert held[1]['problems'].startswith('spool/position stale: last sample')
    zero = next(item.time for item in listener.commands
                if item.time > last_sample and item.msg.data == 0.0)
    reaction('plant stops -> controller commands 0 N', zero - last_sample,
             trial['machine'].limit(STALE_LIMIT + COAST_LIMIT, HOLD_MARGIN))
    stop(trial, 'controller', sig)
    stop_recorder_and_read(trial, sig)


@pytest.mark.timeout(120)
def test_controller_killed_and_restarted_mid_trial_resumes_with_a_bounded_transient(
        trial, node_process):
    listener, tape = trial['listener'], trial['tape']
    trial['controller'].kill()  # SIGKILL: no last 0 N
    killed = time.monotonic()
    watchdog_reaction(tape, killed, 'controller SIGKILL -> plant watchdog, coil current 0 A',
                      watchdog_limit(trial['machine']), COMMAND_TIMEOUT)
    # A second of the plant without a controller: a lock the killed one died holding would
    # stall the plant's publish() now (docs/install.md, "Topics over UDP loopback"), and the plant
    # reports its longest tick once the stall is over.
    wait_for('plant diagnostics a second after the kill', lambda: plant_diagnostics(
        tape.since('diagnostics', killed + 1.0)), 10.0)
    longest = max(float(values['longest_tick [s]'])
                  for values in plant_diagnostics(tape.since('diagnostics', killed)))
    print(f'plant: longest tick {1e3 * longest:.1f} ms in the second after the kill')
    assert longest < trial['machine'].limit(0.0, LONGEST_TICK_MARGIN)
    restarted = time.monotonic()
    # Over shared memory, the default: UDP costs the loop its timing (docs/install.md).
    node_process('hydro_backstepping.nodes.controller_node', *PARAMS, name='controller-2')
    listener.wait('the restarted controller', lambda: listener.statuses_since(restarted), 30.0)
    first = listener.statuses[-1]
    # A fresh start: the reference clock from zero (this process may discover the new
    # controller's status publisher a while after the controller starts).
    assert decode(first.msg)['time'] < first.time - restarted
    # Two seconds of control after the first second of reference time.  A plant that the
    # killed node's shared-memory lock stalled (below) holds the loop meanwhile, and the
    # reference time runs on through a hold: count the statuses, not the reference time.
    listener.wait('2 s of control after the first second', lambda: sum(
        status['time'] > 1.0 for status in listener.statuses_since(restarted)) >= 2000, 60.0)
    statuses = listener.statuses_since(restarted)
    errors = [abs(status['tracking_error']) for status in statuses]
    forces = [status['force'] for status in statuses]
    assert all(math.isfinite(value) for value in errors + forces)
    assert max(map(abs, forces)) <= MODEL.solenoid_force_limit
    assert max(errors) < MODEL.cylinder_length  # finite, and the piston inside the cylinder
    late = [abs(status['tracking_error']) for status in statuses if status['time'] > 1.0]
    rms = math.sqrt(sum(error ** 2 for error in late) / len(late))
    print(f'restart transient: max |e| {1e3 * max(errors):.2f} mm; after 1 s of reference '
          f'time median |e| {1e3 * statistics.median(late):.3f} mm, RMS {1e3 * rms:.3f} mm')
    # Tracking again, judged by the median (0.2-3.2 mm measured): on this 2-core machine the
    # loop misses its stale limit now and then and holds 0 N for a few periods, and those
    # moments (errors up to 47 mm) set the RMS (0.2-22 mm measured).  A loop that does not
    # close (the reference alone, 50 mm amplitude) has a median |e| of about 35 mm.  Only
    # where the restarted loop kept its timing by its own statuses (a sensor-to-command latency
    # p99 under the three periods at which the law loses stability offline): beside two CPU
    # hogs it did not (16.7 mm), and then the controller must say so.
    # A hold (0 N: sensors late beyond the coast limit) is the loop losing its timing too
    # (seen: sensors 334 ms late, 46 % of the periods late, a median |e| of 50 mm with the
    # latency p99 at 2.2 ms); the short late gaps of a busy 2-core machine are coasted.
    latencies = sorted(status['sensor_latency'] for status in statuses if status['time'] > 1.0)
    latency = latencies[int(0.99 * (len(latencies) - 1))]
    seen = len(listener.diagnostics)
    listener.wait('diagnostics after the statuses', lambda: len(listener.diagnostics) > seen)
    values = listener.last_diagnostics()[1]  # the restarted controller's newest
    print(f'restarted loop: sensor-to-command latency p99 {1e3 * latency:.2f} ms, '
          f'{values["holds"]} holds, {values["restarts"]} restarts')
    if latency < 3.0 * PERIOD and values['holds'] == '0':
        # The piston held where the first controller left it, within the stroke of the sine
        # (a loop that lost its timing was seen to swing 127 mm off).
        assert max(errors) < 0.1
        assert statistics.median(late) < MEDIAN_ERROR_LIMIT
    else:  # the controller says so
        assert int(values['late_periods']) > 0 or int(values['holds']) > 0, values
    # Only reported: the restarted controller joins over shared memory beside the recorder and
    # this process, and one run beside two CPU hogs saw the plant's tick stall 2.0 s then, with
    # no process killed (the kill's own second, above, had passed).
    longest = max(float(values['longest_tick [s]'])
                  for values in plant_diagnostics(tape.since('diagnostics', restarted)))
    print(f'plant: longest tick {1e3 * longest:.1f} ms from the restart to 3 s after it')


def nanoseconds(stamp):
    return stamp.sec * 1_000_000_000 + stamp.nanosec


@pytest.mark.timeout(120)
def test_a_recorder_paused_mid_trial_loses_only_what_it_reports_or_stalls_the_plant_safely(
        trial, ros_node):
    """A recorder not scheduled for longer than about 70 ms loses samples (recorder module).

    Paused PAUSE, it loses what overflows its shared-memory port.  This process takes the
    spool position too: of its samples, those between the bag's first and last are in the bag
    but for some that the recorder reported lost.  Or, stopped while it held that port's lock,
    it makes the plant's publish() wait: then nothing is lost, the plant publishes nothing for
    the pause and the controller holds 0 N for stale sensors (2 of 23 pauses here), or, its
    own publish() waiting on the recorder's port too, commands nothing for the pause.  Either
    way the loop runs on after the pause.
    """
    recorder, listener = trial['recorder'], trial['listener']
    tape = Tape(ros_node, {'spool': (SPOOL_POSITION.name, JointState, QOS)})
    tape.wait_matched()
    wait_for('1000 spool samples', lambda: len(tape['spool']) > 1000, 10.0)
    paused = time.monotonic()
    os.killpg(recorder.pid, signal.SIGSTOP)
    time.sleep(PAUSE)
    os.killpg(recorder.pid, signal.SIGCONT)
    statuses = len(listener.statuses)
    listener.wait('1 s of control after the pause',
                  lambda: len(listener.statuses) > statuses + 1000, 20.0)
    assert trial['plant'].poll() is None and trial['controller'].poll() is None
    stop(trial, 'recorder', signal.SIGINT, RECORDER_STOP_MARGIN)
    lost = recorder_summary(recorder)['lost']
    recorded = report.read_bag(trial['bag']).signals[SPOOL_POSITION.name].stamp.tolist()
    seen = [nanoseconds(item.msg.header.stamp) for item in tape['spool']]
    missing = len({stamp for stamp in seen if recorded[0] <= stamp <= recorded[-1]}
                  - set(recorded))
    reported = lost.get(SPOOL_POSITION.path(), 0)
    gap = max(later - earlier for earlier, later in zip(recorded, recorded[1:], strict=False))
    print(f'recorder paused {PAUSE} s: {missing} spool samples missing from the bag, '
          f'{reported} reported lost; longest gap in the bag {gap / 1e9:.3f} s')
    if missing == reported == 0:  # the bag's gap is the plant's silence
        received = [item.time for item in listener.commands if item.time >= paused]
        silence = max(later - earlier for earlier, later in zip(received, received[1:],
                                                                strict=False))
        print(f'the controller held 0 N: {0.0 in listener.commands_since(paused)}; its longest '
              f'silence {silence:.3f} s')
        assert gap / 1e9 > PAUSE / 2
        assert 0.0 in listener.commands_since(paused) or silence > COAST_LIMIT
    else:
        assert 0 < missing <= reported


def udp_datagrams_received():
    """Return the UDP datagrams this machine has received (/proc/net/snmp, InDatagrams)."""
    header, values = [line.split() for line in Path('/proc/net/snmp').read_text().splitlines()
                      if line.startswith('Udp:')][:2]
    return int(values[header.index('InDatagrams')])


@pytest.mark.timeout(120)
def test_the_controller_with_the_loopback_profile_takes_the_sensors_over_udp(trial):
    """Over shared memory this machine receives about one UDP datagram a second (discovery).

    With the profile, each sensor sample to the controller is a datagram: 5 topics at 1 kHz.
    """
    before = udp_datagrams_received()
    time.sleep(1.0)
    datagrams = udp_datagrams_received() - before
    print(f'{datagrams} UDP datagrams received in 1 s of the trial')
    assert datagrams > trial['machine'].rate_floor(5000.0, 0.4)  # [1/s] 5 topics at 1 kHz
