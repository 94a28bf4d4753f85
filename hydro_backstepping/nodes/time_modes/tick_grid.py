"""The plant's side of ``wall`` mode: which sensor periods a call of its steady timer simulates.

An rcl timer fires on a grid: the time it was made plus whole periods, however late a call
came.  Tick k of the plant is due at the grid's k-th point, and its samples are stamped with
that time.  A call may come more than a period late (the periods between are overruns, and are
simulated in one step), or, from rclpy's EventsExecutor on a loaded machine, twice for one grid
point (how often: docs/nodes.md, "Simulated hardware").  Such a call simulates nothing: taken
for the next tick, it would put the plant a period ahead of the clock and stamp its samples a
period in the future, until an overrun caught up.
"""


class TickGrid:
    """The periods of the timer's grid simulated so far.

    Parameters
    ----------
    origin_ns, period_ns : int
        Steady time of the grid's point 0 and its period [ns].
    stamp_offset_ns : int
        ROS time minus steady time [ns]: how the grid's points are stamped.
    """

    def __init__(self, origin_ns, period_ns, stamp_offset_ns=0):
        self._origin_ns, self._period_ns = origin_ns, period_ns
        self._stamp_offset_ns = stamp_offset_ns
        self.done = None  # grid point of the latest tick; None before the first
        self.overruns = 0  # periods the calls came too late for

    @classmethod
    def of_timer(cls, timer, steady_clock, clock, period_ns):
        """Return the grid of the rcl ``timer`` of ``period_ns`` on ``steady_clock``, made now.

        Its point 0 is the timer's next call less a period; it is stamped in ``clock``'s time
        (the node's ROS clock).
        """
        origin_ns = steady_clock.now().nanoseconds + timer.time_until_next_call() - period_ns
        return cls(origin_ns, period_ns,
                   clock.now().nanoseconds - steady_clock.now().nanoseconds)

    def stamp_ns(self):
        """ROS time [ns] of the latest tick's grid point: the stamp of its samples."""
        return self._origin_ns + self._stamp_offset_ns + self.done * self._period_ns

    def periods(self, now_ns):
        """Return how many periods a call at steady time ``now_ns`` [ns] simulates, and count them.

        The first call simulates one (the executor may start spinning late); a call before the
        next grid point is due, none.
        """
        due = (now_ns - self._origin_ns) // self._period_ns
        if self.done is None:
            self.done = due - 1
        periods = due - self.done
        if periods < 1:
            return 0
        self.overruns += periods - 1
        self.done = due
        return periods
