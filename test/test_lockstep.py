"""Lockstep: the plant's handshake, the core control loop on a fake clock, and trials over DDS.

A lockstep trial is the sampled closed loop itself: every command and tracking error in its
bag equals, bit for bit, the offline simulation of the same parameter file (the report's
offline twin), whatever the machine's speed or load; only the wall time changes.
"""

import itertools
import json
import math
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import pytest
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64, Float64MultiArray
import yaml

from hydro_backstepping.core.control_loop import (
    STATUS_FIELDS,
    ControlLoop,
    OverrunWatch,
    control_ratio,
    seconds,
)
from hydro_backstepping.core.sensor_table import CYLINDER_POSITION, ROD_PRESSURE, STAMPED_SENSORS
from hydro_backstepping.core.sensor_watch import HOLDING, RUNNING, WAITING
from hydro_backstepping.nodes.controller_reporting import LoopMonitor
from hydro_backstepping.nodes.diagnostics import decode_values, status_node
from hydro_backstepping.nodes.ros_parameters import rig_clock
from hydro_backstepping.nodes.status import decode
from hydro_backstepping.nodes.topics import DIAGNOSTICS
from hydro_backstepping.sim.lockstep import IGNORE, RESEND, RESUME, RUN_FREE, TAKE, WAIT, Lockstep
from hydro_backstepping.sim.sensors import SensorOptions
from hydro_backstepping.sim.simulation import Scenario
from hydro_backstepping.tools.installed_files import config_file
from hydro_backstepping.tools.report import read_bag
from hydro_backstepping.tools.twin import offline_twin

from support.nodes import UDP_LOOPBACK_ENV
from support.polling import wait_for
from support.ros_harness import NodeProcess, TestNode
from support.trials import assert_complete

PERIOD_NS = 1_000_000


# The plant's handshake ----------------------------------------------------------------------

def test_a_control_tick_waits_for_the_answer_stamped_with_it():
    lock = Lockstep(PERIOD_NS, control_every=1, timeout=2.0, resend_after=0.5)
    lock.published(wall=0.0)
    assert lock.awaiting and lock.poll(0.1) == WAIT
    assert lock.answer(PERIOD_NS) == IGNORE  # another tick's answer
    assert lock.answer(0) == TAKE
    assert lock.answer(0) == IGNORE  # the same answer again
    lock.advanced()
    assert (lock.tick, lock.time_ns, lock.awaiting) == (1, PERIOD_NS, False)
    assert (lock.answers, lock.ignored_answers) == (1, 2)


@pytest.mark.parametrize('control_every', [1, 3])
def test_with_an_end_tick_the_plant_publishes_exactly_that_many_ticks_and_then_waits(
        control_every):
    """Ticks 0 .. end - 1 go out; at the end the plant neither waits, resends nor runs free."""
    lock = Lockstep(PERIOD_NS, control_every, timeout=2.0, resend_after=0.5, end_tick=7)
    published = []
    while not lock.finished:
        lock.published(wall=0.0)
        published.append(lock.tick)
        if lock.awaiting:
            assert lock.answer(lock.time_ns) == TAKE
        lock.advanced()
    assert published == list(range(7))
    assert lock.answers == len(range(0, 7, control_every))
    assert [lock.poll(wall) for wall in (0.6, 3.0, 100.0)] == [WAIT] * 3
    assert not lock.free_running and lock.resends == 0
    with pytest.raises(ValueError, match='end_tick must be >= 1'):
        Lockstep(PERIOD_NS, 1, timeout=2.0, resend_after=0.5, end_tick=0)


def test_the_plant_runs_no_further_than_the_window_ahead_of_the_recorder():
    """Each answered tick advances only while the next is within the window of the recorder."""
    lock = Lockstep(PERIOD_NS, 1, timeout=2.0, resend_after=0.5, recorder_window=3)

    def publish_while_allowed():
        while True:
            lock.published(wall=0.0)
            published.append(lock.tick)
            assert lock.answer(lock.time_ns) == TAKE
            if lock.recorder_behind():
                return
            lock.advanced()

    published = []
    publish_while_allowed()
    assert published == [0, 1, 2]  # nothing confirmed yet: ticks 0 .. window - 1
    assert [lock.poll(wall) for wall in (0.6, 3.0, 100.0)] == [WAIT] * 3  # no resend, no free run
    lock.recorded(PERIOD_NS)  # tick 1 taken: ticks up to 4 may go out
    lock.recorded(0)  # an older confirmation changes nothing
    assert (lock.confirmed, lock.recorder_behind()) == (1, False)
    lock.advanced()
    publish_while_allowed()
    assert published == [0, 1, 2, 3, 4]


def test_ticks_between_control_ticks_do_not_wait():
    lock = Lockstep(PERIOD_NS, control_every=2, timeout=2.0, resend_after=0.5)
    waits = []
    for _ in range(6):
        lock.published(wall=0.0)
        waits.append(lock.awaiting)
        lock.advanced()
    assert waits == [True, False] * 3


def test_an_unanswered_tick_is_sent_again_and_never_times_out_before_the_first_answer():
    lock = Lockstep(PERIOD_NS, control_every=1, timeout=2.0, resend_after=0.5)
    lock.published(wall=0.0)
    assert lock.poll(0.4) == WAIT
    assert lock.poll(0.6) == RESEND
    lock.published(wall=0.6)
    assert lock.poll(100.0) == RESEND  # paused at t = 0 until a controller answers
    assert (lock.timeouts, lock.resends, lock.free_running) == (0, 2, False)
    assert lock.answer(0) == TAKE
    lock.advanced()
    lock.published(wall=101.0)
    assert lock.poll(101.6) == RESEND  # a later tick too: a sample may have been lost
    lock.published(wall=101.6)
    assert lock.poll(103.1) == RUN_FREE  # 2 s after it was first published


def test_no_answer_within_the_timeout_runs_free_until_a_controller_answers():
    lock = Lockstep(PERIOD_NS, control_every=1, timeout=2.0, resend_after=0.5)
    lock.published(wall=0.0)
    assert lock.answer(0) == TAKE
    lock.advanced()
    lock.published(wall=1.0)
    lock.published(wall=2.0)  # a resend keeps the time the tick was first published
    assert lock.poll(3.1) == RUN_FREE
    assert (lock.timeouts, lock.free_running, lock.awaiting) == (1, True, False)
    lock.advanced()
    lock.published(wall=3.2)
    assert not lock.awaiting and lock.poll(3.3) == RUN_FREE
    assert lock.answer(0) == RESUME  # any answer ends the free run
    lock.published(wall=3.4)
    assert lock.awaiting and lock.answer(lock.time_ns) == TAKE


def test_after_a_pause_the_wait_for_the_awaited_tick_counts_from_the_resume():
    """A plant deactivated while it awaits a tick does not run free the moment it resumes."""
    lock = Lockstep(PERIOD_NS, control_every=1, timeout=2.0, resend_after=0.5)
    lock.published(wall=0.0)
    assert lock.answer(0) == TAKE
    lock.advanced()
    lock.published(wall=1.0)  # tick 1 awaits its command; the node is paused here
    lock.resumed(wall=60.0)
    lock.published(wall=60.0)  # sent again at the resume
    assert lock.poll(60.4) == WAIT
    assert lock.poll(60.6) == RESEND
    assert lock.poll(62.1) == RUN_FREE  # 2 s after the resume, not at once
    assert lock.timeouts == 1


def test_the_control_period_is_a_whole_number_of_sensor_periods():
    assert control_ratio(1e-3, 1e-3) == 1
    assert control_ratio(2e-3, 1e-3) == 2
    for control, sensor in ((1.5e-3, 1e-3), (0.5e-3, 1e-3)):
        with pytest.raises(ValueError, match='whole multiple'):
            control_ratio(control, sensor)


def test_stamp_seconds_are_the_floats_a_ros_stamp_gives():
    for nanoseconds in (0, 1, 999_999_999, 1_000_000_000, 12_345_678_901):
        sec, nanosec = divmod(nanoseconds, 1_000_000_000)
        assert seconds(nanoseconds) == sec + 1e-9 * nanosec


# The control loop on a fake clock ------------------------------------------------------------

def feed(loop, now, measurement, skip=(), delays=None, stamp=None):
    """Give the loop one sample of every stamped sensor at ``now`` [s], except ``skip``'s topics.

    Each is stamped ``stamp`` [s] (by default ``now``: one clock) and received its ``delays``
    [s] after ``now`` (in the order of STAMPED_SENSORS; by default none).
    """
    delays = (0.0,) * len(STAMPED_SENSORS) if delays is None else delays
    for sensor, delay in zip(STAMPED_SENSORS, delays, strict=True):
        if sensor.topic not in skip:
            loop.sample(sensor.topic, now + delay, now if stamp is None else stamp,
                        getattr(measurement, sensor.measurement))


@pytest.fixture
def rig():
    controller, plant, sensors = Scenario().build()
    return ControlLoop.around(controller), plant, sensors


def test_the_loop_waits_for_every_sensor_then_runs_the_law(rig):
    loop, plant, sensors = rig
    measurement = sensors.measure(plant.state)
    feed(loop, 0.0, measurement, skip=(ROD_PRESSURE.topic,))
    output = loop.step(0.0)
    assert (output.force, output.status, output.verdict.state) == (0.0, None, WAITING)
    assert output.verdict.problems == ((ROD_PRESSURE.topic, 'no sample received yet'),)
    feed(loop, 1e-3, measurement)
    output = loop.step(1e-3)
    assert output.verdict.state == RUNNING and output.status is not None
    assert output.status[0] == 0.0  # the reference clock starts at the first running step
    assert (loop.ticks, loop.steps) == (2, 1)


def run_periods(loop, plant, sensors, first, last, skip=()):
    """Run periods ``first`` to ``last - 1`` of the closed loop; return the last output."""
    for k in range(first, last):
        feed(loop, k * loop.period, sensors.measure(plant.state), skip)
        output = loop.step(k * loop.period)
        plant.advance(output.force, loop.period)
    return output


def test_late_samples_keep_the_last_command_then_a_loss_holds_zero_newtons():
    controller, plant, sensors = Scenario().build()
    loop = ControlLoop.around(controller, stale_periods=5, coast_limit=0.0105)
    period = loop.period
    running = run_periods(loop, plant, sensors, 0, 500)
    assert running.verdict.state == RUNNING and running.force != 0.0
    # The encoder stops: its last sample is at 499 periods, fresh for 5 periods.
    last = run_periods(loop, plant, sensors, 500, 504, skip=(CYLINDER_POSITION.topic,))
    assert last.verdict.state == RUNNING
    outputs = [run_periods(loop, plant, sensors, k, k + 1, skip=(CYLINDER_POSITION.topic,))
               for k in range(504, 520)]
    # The law runs until the 5-period stale limit (504 is on it, either side by rounding),
    # then the last command is kept for the 10.5 ms coast limit, then 0 N.
    laws = list(itertools.takewhile(lambda output: output.status is not None, outputs))
    coasting = list(itertools.takewhile(lambda output: output.force != 0.0,
                                        outputs[len(laws):]))
    held = outputs[len(laws) + len(coasting):]
    assert len(laws) <= 1 and len(coasting) == loop.coasts == 11
    for output in coasting:
        assert output.verdict.state == HOLDING and output.verdict.late
        assert output.status is None and output.force == (laws or [last])[-1].force
    assert held and all(output.force == 0.0 for output in held)
    assert held[-1].verdict.problems[0][1].startswith('stale')
    assert loop.watch.hold_events == 1
    # The default resume restarts from the measured state; the reference time runs on.
    position = plant.state.piston_position
    output = run_periods(loop, plant, sensors, 520, 521)
    assert output.verdict.restart and loop.restarts == 1
    assert output.status[STATUS_FIELDS.index('time')] == pytest.approx(520 * period)
    # The estimator starts again from the measurement (a 1 um encoder).
    assert output.status[STATUS_FIELDS.index('estimated_position')] == pytest.approx(
        position, abs=1e-5)


def test_an_invalid_sample_holds_zero_newtons_at_once_and_a_short_hold_resumes_in_place():
    controller, plant, sensors = Scenario().build()
    loop = ControlLoop.around(controller, restart_periods=200)
    period = loop.period
    run_periods(loop, plant, sensors, 0, 300)
    loop.sample(CYLINDER_POSITION.topic, 300 * period, 300 * period, float('nan'))
    output = loop.step(300 * period)
    assert output.force == 0.0 and not output.verdict.late and loop.coasts == 0
    assert output.verdict.problems[0][1].startswith('invalid: value nan')
    output = run_periods(loop, plant, sensors, 301, 302)
    assert output.verdict.state == RUNNING and not output.verdict.restart
    assert output.status[STATUS_FIELDS.index('time')] == pytest.approx(301 * period)


def test_a_long_hold_restarts_on_the_running_reference_never_from_its_start(rig):
    loop, plant, sensors = rig
    period = loop.period
    run_periods(loop, plant, sensors, 0, 1000)
    loop.sample(CYLINDER_POSITION.topic, 1000 * period, 1000 * period, float('nan'))
    assert loop.step(1000 * period).force == 0.0
    output = run_periods(loop, plant, sensors, 1400, 1401)
    assert output.verdict.restart and loop.restarts == 1
    reference_time = output.status[STATUS_FIELDS.index('time')]
    assert reference_time == pytest.approx(1400 * period)
    reference = Scenario().reference  # the rig's
    assert output.status[STATUS_FIELDS.index('reference_position')] == pytest.approx(
        reference.sample(reference_time)[0])
    assert abs(reference.sample(reference_time)[0] - reference.sample(0.0)[0]) > 0.04


def _tracking_on_old_samples(predict_delay, seed=0, duration=3.0):
    """RMS and max tracking error [m] after 1 s of a loop as one core runs it.

    The plant ticks every millisecond; the loop steps 2 or 3 ms apart (about 400 Hz, at its
    1 kHz control period) on the newest sample that has come, 2 to 4 ms old, in order.
    """
    controller, plant, sensors = Scenario().build()
    loop = ControlLoop.around(controller, stale_periods=20, predict_delay=predict_delay)
    rng = np.random.default_rng(seed)
    measurements, errors, force, used, next_step = [], [], 0.0, 0, 10
    start = None  # the reference's time 0: the stamp of the first sample the law ran on
    for tick in range(round(duration * 1e9 / PERIOD_NS)):
        now = seconds(tick * PERIOD_NS)
        measurements.append(sensors.measure(plant.state))
        if tick == next_step:
            next_step += int(rng.integers(2, 4))
            used = max(used, tick - int(rng.integers(2, 5)))
            stamp = seconds(used * PERIOD_NS)
            start = stamp if start is None else start
            feed(loop, now, measurements[used], stamp=stamp)
            force = loop.step(now).force
        if now > 1.0:
            errors.append(controller.reference.sample(now - start)[0] - plant.state[0])
        plant.advance(force, 1e-3)
    return math.sqrt(np.mean(np.square(errors))), np.max(np.abs(errors))


def test_a_loop_on_old_samples_tracks_when_it_predicts_over_their_age():
    """Samples 2-4 ms old at about 400 Hz: predicted over their age, the law tracks.

    That is a loop on one core over DDS.  On the sample's state the law runs about 3 ms behind
    the plant, past the 2 ms of delay it bears (``BacksteppingGains.from_rates``), and loses
    the sine by millimetres; on the state the model predicts for the step, under the commands
    sent since the sample, it tracks as a loop on fresh samples does (7 um at 1 kHz).
    """
    predicted_rms, predicted_max = _tracking_on_old_samples(True)
    unpredicted_rms, unpredicted_max = _tracking_on_old_samples(False)
    assert predicted_rms < 30e-6 and predicted_max < 0.1e-3, (predicted_rms, predicted_max)
    assert unpredicted_rms > 0.5e-3 and unpredicted_max > 3e-3, (unpredicted_rms,
                                                                 unpredicted_max)


def test_unpredicted_the_command_does_not_depend_on_when_the_samples_came_or_the_loop_steps():
    """Neither the loop's phase nor the samples' delivery delays change a command.

    On the wall clock the control timer and the plant's are not in phase, and DDS delivers each
    sample after a delay of its own.  Without ``predict_delay`` the law runs at the encoder
    sample's stamp, so that the reference and the state belong to one instant: a loop that takes
    its samples up to 0.8 periods late and steps 0.9 periods after the tick commands what one
    stepping on the tick does, to the bit.  Run at the step's time on the sample's state, the
    reference led the state by up to 0.9 ms, about 0.14 mm at the default sine's peak velocity;
    run at the receipt, by the delivery delay, another every tick.
    """
    delays = np.random.default_rng(0).uniform(0.0, 0.8 * PERIOD_NS * 1e-9,
                                              (2000, len(STAMPED_SENSORS)))
    commands = {}
    for late in (False, True):
        controller, plant, sensors = Scenario().build()
        loop = ControlLoop.around(controller, predict_delay=False)
        commands[late] = []
        for tick in range(2000):
            now = seconds(tick * PERIOD_NS)
            feed(loop, now, sensors.measure(plant.state), delays=delays[tick] * late)
            force = loop.step(now + 0.9 * loop.period * late).force
            commands[late].append(force)
            plant.advance(force, loop.period)
    assert commands[False] == commands[True]


def test_the_sensor_latency_is_the_age_of_the_encoder_sample_in_the_stamps_clock(rig):
    """In wall mode the stamps are ROS time and the loop's time steady: the age is in the first.

    Not the time since the receipt, which a step on the last sample of a tick makes about 0.
    """
    loop, plant, sensors = rig
    latency = STATUS_FIELDS.index('sensor_latency')
    stamp, steady = 1_797_000_000.25, 50.0  # the first tick's ROS time, its steady receipt [s]
    for tick, age in enumerate((4.5e-4, 2e-4)):
        feed(loop, steady + tick * 1e-3, sensors.measure(plant.state), stamp=stamp + tick * 1e-3)
        output = loop.step(steady + tick * 1e-3 + 1e-5, stamp_now=stamp + tick * 1e-3 + age)
        assert output.status[latency] == pytest.approx(age, abs=1e-6)


class WarningLog:
    """A logger that keeps its warnings (``info`` dropped)."""

    def __init__(self):
        self.warnings = []

    def warning(self, line):
        self.warnings.append(line)

    def info(self, line):
        pass


def test_a_step_of_the_sensors_clock_restarts_the_estimator_and_the_reference_runs_on():
    """A driver's clock set forward 3 h while the samples keep coming, once a period.

    Told 3 h passed since its last sample, the estimator's observers failed to design for the
    interval (a singular matrix) and the loop raised.
    """
    controller, plant, sensors = Scenario().build()
    loop = ControlLoop.around(controller)
    logger = WarningLog()
    monitor = LoopMonitor(loop, logger, controller.model, rig_clock(
        {'time_mode': 'wall', 'sensor_rate': 1000.0, 'control_rate': 1000.0}))
    jump = 3 * 3600.0
    times, errors = [], []
    for tick in range(3000):
        now = seconds(tick * PERIOD_NS)
        feed(loop, now, sensors.measure(plant.state),
             stamp=now + (jump if tick >= 1500 else 0.0))
        output = loop.step(now)
        monitor.stepped(now, output)
        times.append(output.status[STATUS_FIELDS.index('time')])
        errors.append(output.status[STATUS_FIELDS.index('reference_position')]
                      - plant.state.piston_position)
        plant.advance(output.force, loop.period)
    assert loop.clock_steps == 1 and loop.restarts == 0
    assert monitor.diagnostics()[2]['clock_steps'] == 1
    (warning,) = [line for line in logger.warnings if 'stamps jumped' in line]
    assert 'jumped 10800.000 s ahead' in warning
    assert loop.last_clock_step == pytest.approx(jump, abs=1e-6)
    assert np.diff(times) == pytest.approx(1e-3, abs=1e-6)  # no jump of the reference
    assert np.abs(errors[1600:]).max() < 0.1e-3


@pytest.mark.parametrize('intervals', [(4,), (1, 2), (2, 3, 4, 5, 6)],
                         ids=['every-4-ms', '1-2-ms', '2-6-ms'])
def test_a_loop_stepped_late_still_tracks(intervals):
    """Plant and sensors at 1 kHz, the 1 kHz loop stepped every few ms, as on a loaded machine.

    The estimator takes the interval from the encoder's stamps.  Told one period instead, the
    piston ran 124 mm off (into a stop) at 4 ms and at 2-6 ms, and 0.2 mm off at 1-2 ms.
    """
    controller, plant, sensors = Scenario().build()
    loop = ControlLoop.around(controller)
    gaps = np.random.default_rng(0).choice(intervals, 3000)
    steps = set(np.cumsum(gaps) - gaps[0])
    force, errors = 0.0, []
    for tick in range(3000):
        now = seconds(tick * PERIOD_NS)
        feed(loop, now, sensors.measure(plant.state))
        if tick in steps:
            output = loop.step(now)
            force = output.force
            errors.append(output.status[STATUS_FIELDS.index('reference_position')]
                          - plant.state.piston_position)
        plant.advance(force, loop.period)
    assert loop.restarts == loop.coasts == 0
    assert np.abs(errors[len(errors) // 3:]).max() < 0.1e-3  # 0.03-0.08 mm measured


def test_late_periods_are_counted_in_the_clock_of_the_caller(rig):
    loop, plant, sensors = rig
    measurement = sensors.measure(plant.state)
    for now in (0.0, 1e-3, 2e-3, 4e-3):
        feed(loop, now, measurement)
        loop.step(now)
    assert loop.late_periods == 1


# Lockstep trials over DDS ---------------------------------------------------------------------

def busy_loops(count, seconds_limit=600):
    """Start ``count`` bounded CPU hogs; the caller terminates them."""
    code = (f'import time\nend = time.monotonic() + {seconds_limit}\n'
            f'while time.monotonic() < end: pass')
    return [subprocess.Popen([sys.executable, '-c', code]) for _ in range(count)]


TRIAL_SECONDS = 2  # [s] simulated: compared step by step, not settled (test_trial.py settles)


def run_trial(folder, name, *arguments):
    """Run a lockstep trial of TRIAL_SECONDS; return its report and its bag's record."""
    output = folder / name
    process = NodeProcess('hydro_backstepping.tools.trial', '--duration', TRIAL_SECONDS,
                          '--output', output, '--no-plots',
                          *arguments, log_dir=folder, name=name).start()
    try:
        assert process.process.wait(600.0) == 0, process.output()
    finally:
        process.terminate()
    return json.loads((output / 'report.json').read_text()), read_bag(output / 'bag')


@pytest.fixture(scope='module')
def lockstep_trials(tmp_path_factory):
    """Run the default law beside two CPU hogs and again without, and the PID law."""
    folder = tmp_path_factory.mktemp('lockstep')
    hogs = busy_loops(2)
    try:
        loaded = run_trial(folder, 'loaded')
    finally:
        for hog in hogs:
            hog.kill()
    return {'backstepping-beside-two-cpu-hogs': loaded,
            'backstepping': run_trial(folder, 'quiet'),
            'pid': run_trial(folder, 'pid', '--law', 'pid')}


# What the machine's speed decides: wall-clock measurements, and the diagnostics (wall rate).
MACHINE_SECTIONS = ('timing', 'plant', 'controller', 'real_time_factor', 'bag')


@pytest.mark.dds
@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_two_lockstep_trials_of_one_configuration_are_the_same_run(lockstep_trials):
    """Beside two CPU hogs or not: the same steps, statuses and report, bit for bit."""
    (loaded, loaded_record), (quiet, quiet_record) = (
        lockstep_trials['backstepping-beside-two-cpu-hogs'], lockstep_trials['backstepping'])
    assert loaded['offline_twin']['steps'] == quiet['offline_twin']['steps'] \
        == 1000 * TRIAL_SECONDS
    assert set(loaded_record.status) == set(quiet_record.status)
    for name, column in loaded_record.status.items():
        if name not in ('compute_time', 'sensor_latency'):  # measured on the wall clock
            assert np.array_equal(column, quiet_record.status[name], equal_nan=True), name
    # A tick sent again (the plant's samples, the controller's stamped answer: when an answer
    # is late on the wall clock) is in the bag twice, so how many messages a topic holds is the
    # machine's; which ticks it holds ('ticks'), and that its stamps match, are not.
    for report in loaded, quiet:
        report['messages'] = {topic: counts.get('unmatched_stamps')
                              for topic, counts in report['messages'].items()}
    assert {key: value for key, value in loaded.items() if key not in MACHINE_SECTIONS} == \
        {key: value for key, value in quiet.items() if key not in MACHINE_SECTIONS}


@pytest.mark.dds
@pytest.mark.slow
@pytest.mark.timeout(1800)
@pytest.mark.parametrize('which', ['backstepping-beside-two-cpu-hogs', 'backstepping', 'pid'])
def test_a_lockstep_trial_equals_its_offline_twin_bit_for_bit(lockstep_trials, which):
    """The twin is offline: two CPU hogs beside the trial change nothing but the wall time."""
    report, record = lockstep_trials[which]
    assert report['time_mode'] == 'lockstep'
    twin = report['offline_twin']
    assert twin['steps'] == 1000 * TRIAL_SECONDS
    assert twin['max_force_difference'] == 0.0
    assert twin['max_error_difference'] == 0.0
    assert_complete(record, 1000 * TRIAL_SECONDS)
    # The report compares force and tracking error; the Lyapunov function too, step by step.
    params = (Path(report['bag']).parent / 'params.yaml').read_text()
    trajectory = offline_twin(params, record.status)['trajectory']
    steps = np.rint(record.status['time'] / 1e-3).astype(int)
    assert np.array_equal(trajectory.status[steps, STATUS_FIELDS.index('lyapunov')],
                          record.status['lyapunov'])
    assert report['real_time_factor'] > 0.0
    assert report['plots'] == []  # --no-plots
    assert not list(Path(report['bag']).parent.glob('*.png'))


# Faults in lockstep over DDS ------------------------------------------------------------------

def lockstep_parameters(folder, **plant):
    """Write the default configuration in lockstep, plant parameters overridden; its path."""
    document = yaml.safe_load(config_file().read_text())
    document['/**']['ros__parameters']['time_mode'] = 'lockstep'
    document['hydraulic_plant']['ros__parameters'].update(plant)
    path = folder / 'lockstep.yaml'
    path.write_text(yaml.safe_dump(document))
    return path


def start_node(node_process, module, params, name, *ros_args, env=None):
    return node_process(module, '--ros-args', '--params-file', params, *ros_args, name=name,
                        env=env)


class Diagnostics:
    """The newest diagnostics values of each node under ``namespace``, as a test node gets them.

    Every rig publishes on the one ``/diagnostics``; the status names tell the rigs apart.
    """

    def __init__(self, test_node, namespace='/'):
        self.latest = {}
        self._namespace = namespace.rstrip('/')
        test_node.node.create_subscription(DiagnosticArray, DIAGNOSTICS.name, self._on_message,
                                           10)

    def _on_message(self, msg):
        for status in msg.status:
            if status.name.split(': ', 1)[0].rsplit('/', 1)[0] == self._namespace:
                self.latest[status_node(status.name)] = decode_values(status)

    def value(self, node, key, default=None):
        return self.latest.get(node, {}).get(key, default)

    def wait(self, what, condition, timeout=60.0):
        wait_for(what, condition, timeout, seen=lambda: self.latest)


@pytest.mark.timeout(300)
def test_lockstep_runs_free_when_the_controller_dies_and_resumes_with_a_new_one(
        node_process, tmp_path):
    """SIGKILL of the controller: the plant runs free under the watchdog, then locks again.

    A plain Float64 publisher of 60 N beside the controller all along is not taken in
    lockstep: the plant's answers come from the stamped topic only.
    """
    params = lockstep_parameters(tmp_path, lockstep_timeout=0.5)
    plant = start_node(node_process, 'hydro_backstepping.nodes.plant_node', params, 'plant')
    controller = start_node(node_process, 'hydro_backstepping.nodes.controller_node', params,
                            'controller')
    with TestNode('lockstep_watcher') as test_node:
        diagnostics = Diagnostics(test_node)
        with test_node.publish_at_rate('solenoid/force_command', Float64, 100.0,
                                       lambda _: Float64(data=60.0)):
            diagnostics.wait('1000 lockstep answers', lambda: int(diagnostics.value(
                'hydraulic_plant', 'lockstep_answers', 0)) >= 1000)
            assert diagnostics.value('hydraulic_plant', 'watchdog_trips') == '0'
            status = test_node.collect('controller/status', Float64MultiArray, count=50,
                                       timeout=30.0)
            errors = [abs(decode(item.msg)['tracking_error']) for item in status]
            assert max(errors) < 1e-4, max(errors)  # 60 N from the plain topic would show
            controller.kill()
            diagnostics.wait('the plant running free', lambda: diagnostics.value(
                'hydraulic_plant', 'lockstep_free_running') == 'true')
            assert int(diagnostics.value('hydraulic_plant', 'lockstep_timeouts')) == 1
            diagnostics.wait('the watchdog', lambda: diagnostics.value(
                'hydraulic_plant', 'watchdog_active') == 'true')
            answers = int(diagnostics.value('hydraulic_plant', 'lockstep_answers'))
            # Over UDP: over shared memory Fast DDS 2.14 may give the new process the killed
            # one's port and delete the segment the plant still writes into, and then the
            # new controller never hears the plant (eProsima/Fast-DDS#5053, #4728).
            start_node(node_process, 'hydro_backstepping.nodes.controller_node', params,
                       'controller 2', env=UDP_LOOPBACK_ENV)
            diagnostics.wait('lockstep with the new controller', lambda: int(diagnostics.value(
                'hydraulic_plant', 'lockstep_answers')) > answers + 500
                and diagnostics.value('hydraulic_plant', 'lockstep_free_running') == 'false')
    assert plant.terminate().returncode == 0, plant.output()


@pytest.mark.timeout(300)
def test_two_rigs_in_one_domain_each_keep_their_own_clock(node_process, tmp_path):
    """Two lockstep rigs under their own namespaces and remapped clocks: no crosstalk."""
    params = lockstep_parameters(tmp_path)
    rigs = ('rig1', 'rig2')
    processes = [start_node(node_process, f'hydro_backstepping.nodes.{module}', params,
                            f'{rig} {module}', '-r', f'__ns:=/{rig}',
                            '-r', f'/clock:=/{rig}/clock')
                 for rig in rigs for module in ('controller_node', 'plant_node')]
    with TestNode('rigs_watcher') as test_node:
        watchers = {rig: Diagnostics(test_node, f'/{rig}') for rig in rigs}
        for rig, diagnostics in watchers.items():
            diagnostics.wait(f'{rig} running', lambda d=diagnostics: int(d.value(
                'hydraulic_plant', 'lockstep_answers', 0)) >= 1000)
        clocks = {rig: test_node.collect(f'/{rig}/clock', Clock, count=20, timeout=30.0)
                  for rig in rigs}
        assert test_node.node.count_publishers('/clock') == 0
    for rig, diagnostics in watchers.items():
        assert diagnostics.value('hydraulic_plant', 'lockstep_ignored_answers') == '0', rig
        assert diagnostics.value('hydraulic_plant', 'watchdog_trips') == '0', rig
        stamps = [item.msg.clock.sec * 1_000_000_000 + item.msg.clock.nanosec
                  for item in clocks[rig]]
        assert all(b - a > 0 for a, b in zip(stamps, stamps[1:], strict=False)), (rig, stamps)
    for process in processes:
        assert process.terminate().returncode == 0, process.output()


def running_trial(node_process, output, duration):
    """Start a lockstep trial over UDP; return it and its recorder's pid once it runs."""
    trial = node_process('hydro_backstepping.tools.trial', '--duration', duration, '--output',
                         output, '--no-plots', name='trial', env=UDP_LOOPBACK_ENV)
    wait_for('the first progress line', lambda: ' simulated in ' in trial.stdout_path.read_text()
             or trial.poll() is not None, 240.0)
    assert trial.poll() is None, trial.output()
    return trial, int(re.search(r'started recorder \(pid (\d+)\)',
                                trial.stdout_path.read_text()).group(1))


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_a_starved_recorder_still_records_every_sample(node_process, tmp_path):
    """The recorder stopped (SIGSTOP) for 1 s, three times, in a lockstep trial: nothing lost.

    Its publishers keep 5 s of samples for repairs and the plant waits for the controller
    only, so the loop runs on and the recorder catches up when it runs again.
    """
    output = tmp_path / 'run'
    # Over UDP: stopped over shared memory, the recorder could stop its peers' publish() on its
    # port's lock for longer than the lockstep timeout (docs/faults.md).
    trial, recorder = running_trial(node_process, output, 8)
    for _ in range(3):
        os.kill(recorder, signal.SIGSTOP)
        time.sleep(1.0)
        os.kill(recorder, signal.SIGCONT)
        time.sleep(0.5)
    assert trial.process.wait(300.0) == 0, trial.output()
    report = json.loads((output / 'report.json').read_text())
    assert report['offline_twin']['max_force_difference'] == 0.0
    assert_complete(read_bag(output / 'bag'), 8000)


RECORDER_STOP = 30.0  # [s] longer than the publishers' 5 s of simulated history takes to
# overflow at any rate this machine runs the loop at (the samples lost before the recorder
# was part of the lock)
WINDOW_SLACK = 0.5  # [s] simulated: what the recorder may lag at the moment it is stopped


def simulated_times(text):
    """Return the simulated times [s] of the trial's progress lines."""
    return [float(value) for value in re.findall(r'^\s*([\d.]+) s simulated in', text, re.M)]


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_a_recorder_stopped_for_30_s_stalls_the_plant_and_loses_nothing(node_process, tmp_path):
    """SIGSTOP of the recorder for RECORDER_STOP: the plant holds within its window, resumes.

    The loop runs at most ``lockstep_recorder_window`` (0.5 s) of simulated time beyond what
    the recorder confirmed before it stopped; every tick is in the bag, the twin is exact, the
    recorder reports nothing lost and the trial passes.
    """
    output = tmp_path / 'run'
    trial, recorder = running_trial(node_process, output, 6)
    os.kill(recorder, signal.SIGSTOP)
    try:
        at_stop = simulated_times(trial.stdout_path.read_text())[-1]
        time.sleep(RECORDER_STOP)
        during = simulated_times(trial.stdout_path.read_text())[-1]
    finally:
        os.kill(recorder, signal.SIGCONT)
    assert during - at_stop <= 0.5 + WINDOW_SLACK + 1.0, (at_stop, during)  # + a progress line
    assert trial.process.wait(600.0) == 0, trial.output()
    report = json.loads((output / 'report.json').read_text())
    assert report['offline_twin']['max_force_difference'] == 0.0
    assert_complete(read_bag(output / 'bag'), 6000)
    summary = json.loads((output / 'logs' / 'recorder.log').read_text().strip().splitlines()[-1])
    assert not {topic: lost for topic, lost in summary['lost'].items()
                if topic != '/diagnostics'}, summary['lost']
    assert 'waiting' in (output / 'logs' / 'plant.log').read_text()


# Wall mode: a machine that cannot hold the rate says so --------------------------------------

def test_a_sustained_overrun_is_told_in_one_line_with_the_rate_achieved():
    watch = OverrunWatch(period=1e-3, window=1.0, late_share=0.05)
    assert watch.update(0.0, ticks=0, late_periods=0) is None
    assert watch.update(1.0, ticks=990, late_periods=10) is None  # 1 % late: holds
    assert watch.update(1.5, ticks=1490, late_periods=10) is None  # the window is not over
    message = watch.update(2.0, ticks=1600, late_periods=60)  # 610 periods in 1 s
    assert message.startswith('this machine does not hold 1000 Hz in wall mode: 610 Hz '
                              'achieved, 39 % of the periods late or missed')
    assert 'lockstep' in message and 'control_rate <= 610 Hz' in message
    assert watch.overloaded
    assert watch.update(3.0, ticks=2600, late_periods=60) is None and not watch.overloaded


# What a user trying another rig runs into ------------------------------------------------------

def test_transducers_that_cannot_read_the_supply_pressure_are_warned_of():
    """Offline as the plant and the controller warn: the range of the sensors misses PS."""
    assert Scenario().problems() == []
    problems = Scenario(sensors=SensorOptions(pressure_range_high=7.0e6)).problems()
    assert len(problems) == 1
    assert problems[0].startswith('the pressure transducers read [0, 7e+06] Pa, not the whole '
                                  'span [PT, PS] = [0, 7.171e+06] Pa')


@pytest.mark.timeout(300)
def test_a_piston_far_from_the_reference_start_is_warned_of(node_process, tmp_path):
    """The plant 100 mm from x_d(0): the controller says so at its first step (in lockstep)."""
    params = lockstep_parameters(tmp_path, initial_piston_position=0.25)
    start_node(node_process, 'hydro_backstepping.nodes.plant_node', params, 'plant')
    controller = start_node(node_process, 'hydro_backstepping.nodes.controller_node', params,
                            'controller')
    wait_for('the warning', lambda: 'the piston starts' in controller.output()
             or controller.poll() is not None, 120.0, seen=controller.output)
    assert 'the piston starts 100.0 mm from the reference start x_d(0) = 0.15 m' in \
        controller.output()
