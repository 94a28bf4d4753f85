"""The plant's driver in ``lockstep``: the rig's clock, ticks out, stamped commands in.

:class:`~hydro_backstepping.sim.lockstep.Lockstep` says which tick waits for which command;
:class:`PlantLockstepDriver` runs it on ROS: it starts at t = 0 once a controller is there and
the sensor readers matched, publishes ``/clock`` with each tick (and sets the node's clock to
it), takes the stamped commands on ``solenoid/force_command_stamped``, resends an unanswered
tick and runs free on a steady-clock timer while no controller answers.  While a recorder
publishes ``recorder/confirmed``, the plant holds before any tick beyond the recorder's window,
and goes on when the recorder confirms more (or says it is done).  Plain Float64 commands are
not subscribed.
"""

import math
import time

from rclpy.clock import Clock, ClockType
from rclpy.time import Time
from rosgraph_msgs.msg import Clock as ClockMessage
from sensor_msgs.msg import JointState

from hydro_backstepping.core.control_loop import seconds
from hydro_backstepping.nodes import cdr, topics
from hydro_backstepping.nodes.diagnostics import OK, WARN
from hydro_backstepping.nodes.executors import wait_for_acks
from hydro_backstepping.nodes.plant_reporting import ModeReport
from hydro_backstepping.nodes.qos import CLOCK_QOS, LOCKSTEP_QOS, LOCKSTEP_READER_QOS
from hydro_backstepping.nodes.throttle import LOG_THROTTLE
from hydro_backstepping.nodes.time_modes.lockstep_graph import (
    LOCKSTEP_POLL,
    MATCH_LIMIT,
    clock_off_topic,
    readers_matched,
    ros_time,
)
from hydro_backstepping.sim.lockstep import RESEND, RESUME, RUN_FREE, TAKE, Lockstep

RESEND_AFTER = 0.5  # [s] wall time before the samples of an unanswered tick go out again
START_SETTLE = 0.5  # [s] a controller is there and every reader matched for this long: start
END_MESSAGE = 'lockstep: the end is reached'  # logged once when the plant reaches its end tick
# A recorder that ends publishes this as its last confirmation: it is no part of the lock any
# more.  One that vanishes without it (SIGKILL, or stopped past its participant lease) still is.
RECORDER_DONE_NS = (2**31 - 1) * 1_000_000_000
RECORDER_WAIT_WARNING = 5.0  # [s] of wall time held for the recorder before a warning (then
# every LOG_THROTTLE)
WAITING_MESSAGE = 'lockstep: waiting for a controller at t = 0'


def lockstep_of(clock, settings):
    """Return the :class:`Lockstep` of the rig's ``clock`` and the plant's node ``settings``."""
    period = clock.sensor_period
    return Lockstep(round(1e9 * period), clock.control_every, settings['lockstep_timeout'],
                    RESEND_AFTER, round(settings['lockstep_duration'] / period) or None,
                    max(1, round(settings['lockstep_recorder_window'] / period)))


class PlantLockstepDriver:
    """The plant's lockstep: ticks advanced as the stamped commands answer them.

    The plant driver of :mod:`~hydro_backstepping.nodes.time_modes` for ``lockstep``.

    Parameters
    ----------
    node : rclpy.node.Node
        Where the driver makes its publisher, subscriptions and timers, asks the graph and
        logs (rclpy's API only).
    rig : PlantRig
        What it advances, samples and commands.
    clock : RigClock
        The rig's clocks: sensor period and control period.
    settings : dict
        The plant's node settings: ``lockstep_timeout``, ``lockstep_duration`` and
        ``lockstep_recorder_window``.
    sensor_publishers : sequence of rclpy.publisher.Publisher
        Their readers must match before t = 0.
    """

    SENSOR_QOS = LOCKSTEP_QOS  # the sensor writers: every sample kept for repairs

    def __init__(self, node, rig, clock, settings, sensor_publishers):
        self._node, self._rig, self.lock = node, rig, lockstep_of(clock, settings)
        self._period = clock.sensor_period
        self._sensor_publishers = sensor_publishers
        self._ticks = 0  # sensor periods simulated
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._clock_publisher = node.create_publisher(ClockMessage, topics.CLOCK.name,
                                                      CLOCK_QOS)
        self._node_clock = clock_off_topic(node)
        self.started = False
        self._waiting_since = None  # steady time a command publisher appeared [s]
        self._matched_since = None  # steady time since every sensor reader matched [s]
        self._stamped_commands = node.create_subscription(
            JointState, topics.FORCE_COMMAND_STAMPED.name, self._on_stamped_command,
            LOCKSTEP_READER_QOS, raw=True)
        self._held_since = None  # steady time [s] the plant began to wait for the recorder
        self._confirmations = node.create_subscription(
            ClockMessage, topics.RECORDER_CONFIRMED.name, self._on_confirmed, CLOCK_QOS)
        self.running = False  # the node is active: see start() and pause()
        self._poll_timer = node.create_timer(LOCKSTEP_POLL, self._poll, clock=steady)
        self._poll_timer.cancel()
        self._free_run_timer = node.create_timer(self._period, self._free_run_tick,
                                                 clock=steady)
        self._free_run_timer.cancel()  # runs only while no controller answers

    def start(self):
        """Run (the node is activated): wait for t = 0, or go on from the tick it stood at.

        A tick that awaits its command goes out again, and its wait for the answer starts
        anew.
        """
        self.running = True
        self._poll_timer.reset()
        if not self.started:
            self._node.get_logger().info(WAITING_MESSAGE)
        elif self.lock.awaiting:
            self.lock.resumed(time.monotonic())
            self._publish_tick(resend=True)

    def pause(self):
        """Stand still (the node is deactivated): no tick, no resend, commands ignored."""
        self.running = False
        self._poll_timer.cancel()
        self._free_run_timer.cancel()

    def flush(self):
        """Wait (bounded) until every reader took the samples published so far.

        A recorder may lag the loop; what it has not acknowledged when the node ends would go
        with the publishers' history.
        """
        wait_for_acks(self._sensor_publishers)

    def report(self):
        """Return the ModeReport: the ticks simulated, the protocol's state and counts."""
        lock = self.lock
        status = None
        if not self.started:
            status = OK, WAITING_MESSAGE
        elif lock.free_running:
            status = WARN, (f'lockstep: no command within {lock.timeout:g} s, running free '
                            f'under the watchdog')
        return ModeReport(self._ticks, 0, status, {
            'lockstep_answers': lock.answers,
            'lockstep_ignored_answers': lock.ignored_answers,
            'lockstep_resends': lock.resends,
            'lockstep_timeouts': lock.timeouts,
            'lockstep_free_running': lock.free_running})

    def _on_stamped_command(self, data):
        """Take, ignore or resume on a stamped command (sim.lockstep judges it); paused: none."""
        if not self.running:
            return
        try:
            msg = cdr.joint_state(data)
        except ValueError as error:
            self._node.get_logger().warning(f'{error}: stamped command ignored',
                                            throttle_duration_sec=LOG_THROTTLE)
            return
        lock = self.lock
        verdict = lock.answer(msg.stamp_ns)
        if verdict == TAKE or verdict == RESUME:
            force = msg.effort[0] if msg.effort else math.nan
            self._rig.receive(force, seconds(lock.time_ns))
        if verdict == TAKE:
            self._advance_lockstep()
        elif verdict == RESUME:
            self._node.get_logger().info(
                f'a controller answers at t = {seconds(lock.time_ns):.3f} s: lockstep resumes')
            if lock.is_control_tick():
                self._publish_tick(resend=True)
            else:
                self._advance_lockstep()

    def _on_confirmed(self, msg):
        """Note the tick a recorder confirmed; go on if the plant waited for it."""
        self.lock.recorded(Time.from_msg(msg.clock).nanoseconds)
        if self.running and self._held_since is not None and not self.lock.recorder_behind():
            self._held_since = None
            self._advance_lockstep()

    def _held_for_recorder(self):
        """Whether the next tick must wait for a recorder: one is part of the lock, and behind.

        Part of the lock from when it is matched or has confirmed a tick, until it says it is
        done (``RECORDER_DONE_NS``): a recorder stopped longer than its participant lease is no
        longer matched, yet it holds samples the plant must not run past.
        """
        lock = self.lock
        if not lock.recorder_behind() or (
                lock.confirmed < 0 and self._confirmations.get_publisher_count() == 0):
            self._held_since = None
            return False
        self._held_since = self._held_since or time.monotonic()
        return True

    def _advance_lockstep(self):
        """Integrate and publish sensor ticks until one waits for its command or the recorder."""
        lock = self.lock
        while not self._held_for_recorder() and self._advance_one():
            if lock.finished:
                self._finish()
                return
            self._publish_tick()
            if lock.awaiting or lock.free_running:
                return

    def _advance_one(self):
        """Integrate one sensor period at the current tick; False after a model fault."""
        if not self._rig.advance(seconds(self.lock.time_ns), self._period):
            return False
        self._ticks += 1
        self.lock.advanced()
        return True

    def _publish_tick(self, resend=False):
        """Publish the samples of the current tick (measured once) and ``/clock``."""
        lock = self.lock
        if resend:
            self._rig.publish_again()
        else:
            self._rig.publish(lock.time_ns)
        self._clock_publisher.publish(cdr.clock_bytes(lock.time_ns))
        self._node_clock.set_ros_time_override(ros_time(lock.time_ns))
        lock.published(time.monotonic())

    def _poll(self):
        """Steady-clock check: start at t = 0, resend an unanswered tick, or begin to run free."""
        lock = self.lock
        if not self.started:
            if self._ready_to_start():
                self.started = True
                self._publish_tick()
            return
        if self._held_since is not None:
            self._poll_recorder()
            return
        action = lock.poll(time.monotonic())
        if action == RESEND:
            self._publish_tick(resend=True)
        elif action == RUN_FREE and self._free_run_timer.is_canceled():
            self._node.get_logger().warning(
                f'lockstep: no command for t = {seconds(lock.time_ns):.3f} s within '
                f'{lock.timeout:g} s: running free under the watchdog until a controller '
                f'answers (timeout {lock.timeouts})', throttle_duration_sec=LOG_THROTTLE)
            self._free_run_timer.reset()

    def _poll_recorder(self):
        """While held for the recorder: go on once it is done; warn when it takes long."""
        if not self._held_for_recorder():
            self._advance_lockstep()
            return
        waited = time.monotonic() - self._held_since
        if waited > RECORDER_WAIT_WARNING:
            lock = self.lock
            self._node.get_logger().warning(
                f'lockstep: waiting {waited:.0f} s for the recorder, which confirmed t = '
                f'{seconds(max(lock.confirmed, 0) * lock.sensor_period_ns):.3f} s; the plant '
                f'holds at t = {seconds(lock.time_ns):.3f} s', throttle_duration_sec=LOG_THROTTLE)

    def _free_run_tick(self):
        """One sensor period on the steady clock while no controller answers."""
        if not self.lock.free_running:
            self._free_run_timer.cancel()
        elif self._held_for_recorder():
            return
        elif self._advance_one():
            if self.lock.finished:
                self._free_run_timer.cancel()
                self._finish()
            else:
                self._publish_tick()

    def _finish(self):
        """Log that the end tick is reached (once: nothing is published or advanced from here)."""
        lock = self.lock
        self._node.get_logger().info(
            f'{END_MESSAGE}: t = {seconds(lock.time_ns):.6f} s after {lock.tick} sensor ticks, '
            f'{lock.answers} commands taken; the plant holds')

    def _ready_to_start(self):
        """Whether a controller is there and every sensor reader the graph knows has matched.

        Both for START_SETTLE: a participant that joined a moment ago may not have shown all
        its readers yet.  A reader that never matches (an incompatible QoS) is waited for
        MATCH_LIMIT at most.
        """
        if self._stamped_commands.get_publisher_count() == 0:
            self._waiting_since = None
            return False
        now = time.monotonic()
        self._waiting_since = self._waiting_since or now
        if not all(readers_matched(self._node, publisher)
                   for publisher in self._sensor_publishers):
            self._matched_since = None
            return now - self._waiting_since > MATCH_LIMIT
        self._matched_since = self._matched_since or now
        return now - self._matched_since > START_SETTLE
