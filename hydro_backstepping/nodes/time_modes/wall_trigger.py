"""The controller's side of ``wall`` mode: a control step as soon as a sensor tick is complete.

The plant stamps the samples of one tick alike, with the tick's time.  A control timer of its
own would step at a phase of its own, another in every trial: the delay from sample to command
was then anything up to a period, and a step that fell just before the plant's next tick sent a
command that came after it, a period late, now and then (measured in docs/nodes.md,
"Controller").  :class:`WallTrigger` steps the loop when the last of the four stamped samples
of a tick comes in instead.  A steady timer at the control period keeps the loop's decisions
going when the samples do not come: it steps once no complete tick came for longer than the
stale limit, or than ``TIMER_AFTER`` where that is shorter, so that late or missing samples
still reach the loop's coast and hold, and the commands go on meanwhile.
"""

from hydro_backstepping.nodes.sensor_messages import TickAssembly

# [s] at the longest without a complete tick before the timer steps: half the plant's default
# command watchdog (command_timeout, 20 ms), so that samples that stop do not stop the
# commands and trip it.  Where the stale limit is longer (20 periods at 500 Hz is 40 ms) the
# timer's steps run the law on the newest samples, predicted over their age, until they are
# stale; waiting for the stale limit alone let a gap in the samples trip the watchdog
# (docs/benchmarks/history.md, "Real-time loop").
TIMER_AFTER = 0.01


class WallTrigger:
    """Which event runs a wall-mode control step: a complete tick, else the timer.

    Parameters
    ----------
    control_period_ns, sensor_period_ns : int
        [ns]; with a control period of N sensor periods a complete tick steps when it is at
        least N - 1/2 sensor periods after the tick stepped on last (or stamped before it: a
        plant that started again).
    stale_limit : float
        [s] without a complete tick after which the timer steps (``TIMER_AFTER`` where that is
        shorter).
    """

    def __init__(self, control_period_ns, sensor_period_ns, stale_limit):
        self._ticks = TickAssembly()
        self._interval_ns = control_period_ns - sensor_period_ns // 2
        self._timer_after = min(stale_limit, TIMER_AFTER)
        self._stepped_ns = None  # stamp of the tick stepped on last [ns]
        self._stepped_at = None  # steady time of that step [s]

    def sample(self, name, stamp_ns, now):
        """Note that sensor ``name`` delivered a sample stamped ``stamp_ns`` [ns], valid or not.

        Returns
        -------
        bool
            Whether to step now, at steady time ``now`` [s]: the four samples of a new tick
            are in.
        """
        if not self._ticks.complete(name, stamp_ns):
            return False
        stepped = self._stepped_ns
        if stepped is not None and 0 <= stamp_ns - stepped < self._interval_ns:
            return False
        self._stepped_ns, self._stepped_at = stamp_ns, now
        return True

    def timer(self, now):
        """Return whether the timer steps at steady time ``now`` [s].

        It does before the first complete tick, and while none came for longer than the stale
        limit or ``TIMER_AFTER``: each of those steps finds the samples stale, or runs the law
        on the newest ones.
        """
        return self._stepped_at is None or now - self._stepped_at > self._timer_after
