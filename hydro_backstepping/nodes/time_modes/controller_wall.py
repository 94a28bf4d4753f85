"""The controller's driver in ``wall`` mode: a step per complete sensor tick, else the timer.

Samples are received on this host's steady clock and stamped by the plant in ROS time, the
state's age at a step taken in it.  :class:`~.wall_trigger.WallTrigger` says which event steps:
the last of the four stamped samples of a tick, or a steady-clock timer at the control period
once none came for a while.  An invalid sample steps at once while the law runs: its tick may
never be complete (a stamp that went backwards, a sample that did not decode), and the hold
must not wait for the timer's stale limit.
"""

import time

from hydro_backstepping.core.control_loop import seconds
from hydro_backstepping.core.sensor_watch import RUNNING
from hydro_backstepping.nodes.qos import QOS, SENSOR_READER_QOS
from hydro_backstepping.nodes.time_modes.controller_driver import ControllerDriver
from hydro_backstepping.nodes.time_modes.wall_trigger import WallTrigger


class ControllerWallDriver(ControllerDriver):
    """The controller's wall mode: samples and a steady timer step the loop.

    The controller driver of :mod:`~hydro_backstepping.nodes.time_modes` for ``wall``;
    parameters as :class:`~.controller_driver.ControllerDriver`.
    """

    READER_QOS = SENSOR_READER_QOS  # the newest sample, not a queue of old ones
    WRITER_QOS = QOS

    def __init__(self, node, clock):
        super().__init__(node, clock)
        self._ros_clock = node.get_clock()
        self._sensor_period_ns = round(1e9 * clock.sensor_period)
        self._trigger = None  # the run's: new_run()

    def new_run(self, loop, monitor):
        """Run ``loop`` from here on, logged by ``monitor``, with a new trigger."""
        super().new_run(loop, monitor)
        self._trigger = WallTrigger(self._control_period_ns, self._sensor_period_ns,
                                    loop.watch.stale_limit)

    def receive_time(self, stamp=None):
        """Return the receive time [s] of a sample: now, on this host's steady clock."""
        return time.monotonic()

    def took(self, name, stamp_ns, reason):
        """Step if sensor ``name``'s sample of tick ``stamp_ns`` [ns] completes a new tick.

        Else, while the law runs, at once on an invalid sample (``reason`` not None; with
        ``stamp_ns`` None, one that belongs to no tick).
        """
        now = time.monotonic()
        if stamp_ns is not None and self._trigger.sample(name, stamp_ns, now):
            self._step(now)
        elif reason is not None and self._loop.watch.state == RUNNING:
            self._step(time.monotonic())

    def silence(self):
        """Return 0: in wall mode the stale limit, not the plant's silence, is reported."""
        return 0.0

    def _timer_period(self, clock):
        """Return the control period: the timer steps when no complete tick came for a while."""
        return clock.control_period

    def _on_timer(self):
        now = time.monotonic()
        if self._trigger.timer(now):
            self._step(now)

    def _state_time(self):
        """Return ROS time [s]: the samples are stamped in it, and their age is taken in it."""
        return seconds(self._ros_clock.now().nanoseconds)
