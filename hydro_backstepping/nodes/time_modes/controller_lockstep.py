"""The controller's driver in ``lockstep``: which control tick to answer, and when.

The plant is the rig's clock (:mod:`hydro_backstepping.sim.lockstep`): it publishes the samples
of a tick stamped with its simulated time and waits for the stamped command that answers it.
:class:`ControllerLockstepDriver` collects the samples of each tick and runs the control step
once the set is complete and the graph's subscribers have matched; the loop's time is the
stamps', and so is the node's clock (set to each complete tick, not taken from ``/clock``).
Each command goes out stamped with its tick on ``solenoid/force_command_stamped`` first (the
plant waits for it), then as the plain Float64.
"""

import time

from sensor_msgs.msg import JointState

from hydro_backstepping.core.control_loop import seconds
from hydro_backstepping.nodes import cdr, topics
from hydro_backstepping.nodes.executors import wait_for_acks
from hydro_backstepping.nodes.qos import LOCKSTEP_QOS, LOCKSTEP_READER_QOS
from hydro_backstepping.nodes.sensor_messages import TickAssembly
from hydro_backstepping.nodes.throttle import LOG_THROTTLE
from hydro_backstepping.nodes.time_modes.controller_driver import ControllerDriver
from hydro_backstepping.nodes.time_modes.lockstep_graph import (
    LOCKSTEP_POLL,
    MATCH_LIMIT,
    clock_off_topic,
    readers_matched,
    ros_time,
)


class ControllerLockstepDriver(ControllerDriver):
    """The controller's lockstep: one answer per control tick, from that tick's samples.

    The controller driver of :mod:`~hydro_backstepping.nodes.time_modes` for ``lockstep``;
    parameters as :class:`~.controller_driver.ControllerDriver`.

    A control tick is answered once the four stamped sensors (both positions, both pressures)
    have each delivered their sample of it, valid or not, and every subscriber the graph knows
    of the node's publishers has matched (so the first commands reach the recorder too).
    Samples of a tick that was answered already (the plant sends them again when the answer
    is late) make the node send the stamped answer again: the plant takes it once.  The coil
    current carries no stamp and is not part of the set (the law does not use it); it is
    received at the newest tick answered.
    """

    READER_QOS = LOCKSTEP_READER_QOS
    WRITER_QOS = LOCKSTEP_QOS  # the plant waits for every command: none is dropped
    JUDGES_RATE = False  # the plant waits for every command: no period is late

    # The sample of an answered tick, sent again, that sends the answer again: once a tick
    # (the encoder's, whose stamps time the law).
    RESEND_ON = topics.CYLINDER_POSITION.name

    def __init__(self, node, clock):
        super().__init__(node, clock)
        self._node = node
        self._stamped_publisher = node.create_lifecycle_publisher(
            JointState, topics.FORCE_COMMAND_STAMPED.name, LOCKSTEP_QOS)
        self._stamped = cdr.joint_state_template(['spool'], efforts=1)
        # Their subscribers must match before the first answer; the first is the stamped
        # command, which needs the plant (one subscriber at least).
        self._publishers = (self._stamped_publisher, self._command_publisher,
                            self._status_publisher)
        self._node_clock = clock_off_topic(node)  # set to each complete tick

    def new_run(self, loop, monitor):
        """Run ``loop`` from here on, logged by ``monitor``; no tick of it answered yet."""
        super().new_run(loop, monitor)
        self._stamped_command = self._stamped.pack(0, 0.0)  # the latest stamped answer
        self._ticks = TickAssembly()
        self._answered = None  # tick of the latest answer [ns]
        self._pending = None  # complete tick waiting for the subscribers to match [ns]
        self._off_grid = None  # the latest complete tick off this controller's grid [ns]
        self._ready = False
        self._ready_since = None
        self.newest = 0.0  # simulated time of the newest complete tick [s]
        self._last_sample = None  # steady time of the newest sample [s]

    def receive_time(self, stamp=None):
        """Return the receive time [s] of a sample: its ``stamp``, else the newest tick's."""
        return self.newest if stamp is None else stamp

    def final_zero(self):
        """Publish 0 N (not stamped: no tick), wait for it and for what a recorder lags.

        The plant takes stamped commands only, so it runs on without this controller once
        its lockstep timeout has passed.  What a lagging recorder has not acknowledged yet
        would go with the publishers' history.
        """
        super().final_zero()
        wait_for_acks((self._status_publisher, self._command_publisher))

    def silence(self):
        """Return the steady time [s] since the newest sample (0 before the first)."""
        return 0.0 if self._last_sample is None else time.monotonic() - self._last_sample

    def took(self, name, stamp_ns, reason):
        """Note that sensor ``name`` delivered its sample of tick ``stamp_ns`` [ns], valid or not.

        A sample that belongs to no tick (``stamp_ns`` None: it did not decode) changes
        nothing; the tick's set then waits for the plant's resend.
        """
        if stamp_ns is None:
            return
        self._last_sample = time.monotonic()
        if not self._ticks.complete(name, stamp_ns):
            return
        self._node_clock.set_ros_time_override(ros_time(stamp_ns))
        if stamp_ns % self._control_period_ns:
            self._warn_off_grid(stamp_ns)
            return
        if stamp_ns == self._answered:
            if name == self.RESEND_ON:
                self._stamped_publisher.publish(self._stamped_command)
            return
        if self._answered is not None and stamp_ns < self._answered:
            return
        self._pending = stamp_ns
        self._poll()

    def _warn_off_grid(self, stamp_ns):
        """Log an error for an off-grid tick sent twice: the plant waits, the rates disagree."""
        if stamp_ns == self._off_grid:
            self._node.get_logger().error(
                f'lockstep: the plant waits for a command at t = {seconds(stamp_ns):.6f} s, '
                f'which is not a tick of this controller ({1e9 / self._control_period_ns:g} '
                f'Hz): give both nodes the same sensor_rate and control_rate, in the shared '
                f'/** section', throttle_duration_sec=LOG_THROTTLE)
        self._off_grid = stamp_ns

    def _timer_period(self, clock):
        """Return LOCKSTEP_POLL: the timer answers a tick whose subscribers matched late."""
        return LOCKSTEP_POLL

    def _on_timer(self):
        self._poll()

    def _poll(self):
        """Answer the pending tick once the subscribers matched (steady timer and samples)."""
        if self._pending is None or not self._subscribers_matched():
            return
        stamp_ns, self._pending = self._pending, None
        self._answered = stamp_ns
        self.newest = seconds(stamp_ns)
        self._step(self.newest, stamp_ns)

    def _subscribers_matched(self):
        if self._ready:
            return True
        plant_reader = self._publishers[0]
        matched = all(readers_matched(self._node, publisher, int(publisher is plant_reader))
                      for publisher in self._publishers)
        now = time.monotonic()
        self._ready_since = self._ready_since or now
        # A reader whose QoS does not match never matches: do not wait for it for ever.
        self._ready = matched or now - self._ready_since > MATCH_LIMIT
        return self._ready

    def _answer(self, force, stamp_ns):
        """Publish the stamped command ``force`` [N] of tick ``stamp_ns``: the plant waits."""
        if stamp_ns is not None:
            self._stamped_command = self._stamped.pack(stamp_ns, force)
            self._stamped_publisher.publish(self._stamped_command)
