"""The controller's side of lockstep: which control tick to answer, and when.

The plant is the rig's clock (:mod:`hydro_backstepping.sim.lockstep`): it publishes the samples
of a tick stamped with its simulated time and waits for the stamped command that answers it.
:class:`LockstepAnswers` collects the samples of each tick and runs the controller's step once
the set is complete and the graph's subscribers have matched.
"""

import time

from hydro_backstepping.core.control_loop import seconds
from hydro_backstepping.nodes import topics
from hydro_backstepping.nodes.executors import MATCH_LIMIT, readers_matched
from hydro_backstepping.nodes.sensor_messages import TickAssembly
from hydro_backstepping.nodes.throttle import LOG_THROTTLE


class LockstepAnswers:
    """The controller's side of lockstep: one answer per control tick, from that tick's samples.

    A control tick is answered once the four stamped sensors (both positions, both pressures)
    have each delivered their sample of it, valid or not, and every subscriber the graph knows
    of the node's publishers has matched (so the first commands reach the recorder too).
    Samples of a tick that was answered already (the plant sends them again when the answer
    is late) make the node send the stamped answer again: the plant takes it once.  The coil
    current carries no stamp and is not part of the set (the law does not use it).

    Parameters
    ----------
    node : rclpy.node.Node
        For the graph and the log.
    control_period_ns : int
        Control period [ns]: the ticks that are multiples of it are answered.
    answer : callable
        ``answer(time, stamp_ns)`` runs the control step of the tick and publishes it.
    resend : callable
        Publishes the latest stamped answer again.
    publishers : sequence of rclpy.publisher.Publisher
        The node's publishers whose subscribers must match before the first answer; the
        first is the stamped command, which needs the plant (one subscriber at least).
    """

    # The sample of an answered tick, sent again, that sends the answer again: once a tick
    # (the encoder's, whose stamps time the law).
    RESEND_ON = topics.CYLINDER_POSITION.name

    def __init__(self, node, control_period_ns, answer, resend, publishers):
        self._node = node
        self._control_period_ns = control_period_ns
        self._answer = answer
        self._resend = resend
        self._publishers = publishers
        self._ticks = TickAssembly()
        self._answered = None  # tick of the latest answer [ns]
        self._pending = None  # complete tick waiting for the subscribers to match [ns]
        self._off_grid = None  # the latest complete tick off this controller's grid [ns]
        self._ready = False
        self._ready_since = None
        self.newest = 0.0  # simulated time of the newest complete tick [s]
        self._last_sample = None  # steady time of the newest sample [s]

    def silence(self):
        """Return the steady time [s] since the newest sample (0 before the first)."""
        return 0.0 if self._last_sample is None else time.monotonic() - self._last_sample

    def received(self, name, stamp_ns):
        """Note that sensor ``name`` delivered its sample of tick ``stamp_ns`` [ns]."""
        self._last_sample = time.monotonic()
        if not self._ticks.complete(name, stamp_ns):
            return
        if stamp_ns % self._control_period_ns:
            self._warn_off_grid(stamp_ns)
            return
        if stamp_ns == self._answered:
            if name == self.RESEND_ON:
                self._resend()
            return
        if self._answered is not None and stamp_ns < self._answered:
            return
        self._pending = stamp_ns
        self.poll()

    def _warn_off_grid(self, stamp_ns):
        """Log an error for an off-grid tick sent twice: the plant waits, the rates disagree."""
        if stamp_ns == self._off_grid:
            self._node.get_logger().error(
                f'lockstep: the plant waits for a command at t = {seconds(stamp_ns):.6f} s, '
                f'which is not a tick of this controller ({1e9 / self._control_period_ns:g} '
                f'Hz): give both nodes the same sensor_rate and control_rate, in the shared '
                f'/** section', throttle_duration_sec=LOG_THROTTLE)
        self._off_grid = stamp_ns

    def poll(self):
        """Answer the pending tick once the subscribers matched (steady timer and samples)."""
        if self._pending is None or not self._subscribers_matched():
            return
        stamp_ns, self._pending = self._pending, None
        self._answered = stamp_ns
        self.newest = seconds(stamp_ns)
        self._answer(self.newest, stamp_ns)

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
