"""Gate between the force commands that arrive and the one the solenoid gets.

What a valve driver does with its set-point input, as a plain object so it is testable
without ROS:

- non-finite commands (NaN, +-Inf) are rejected and counted; the previous command stays;
- finite commands beyond +-F_max are limited to +-F_max and counted;
- a watchdog sets the command to 0 N when no valid command arrived within ``timeout``:
  with no force the spring centres the spool, the metering edges close and the cylinder
  holds.  It releases with the next valid command.  Before the first command it is engaged.
"""

from dataclasses import dataclass
import math


@dataclass
class CommandCounters:
    """How many commands arrived, and what the gate did about them."""

    received: int = 0  # every command, valid or not
    rejected_non_finite: int = 0
    limited: int = 0
    watchdog_trips: int = 0  # times the watchdog engaged after valid commands


class CommandGate:
    """Hold the latest valid force command, limited; zero it when commands stop.

    Parameters
    ----------
    force_limit : float
        F_max [N], the largest force the solenoid makes.
    timeout : float
        Watchdog time [s]: no valid command for longer than this gives 0 N.
    """

    ACCEPTED, LIMITED, REJECTED = 'accepted', 'limited', 'rejected'

    def __init__(self, force_limit, timeout):
        if not force_limit > 0.0:
            raise ValueError(f'force_limit must be positive, got {force_limit!r} N')
        self._force_limit = force_limit
        self.timeout = timeout
        self.counters = CommandCounters()
        self._command = 0.0
        self._last_valid = None  # steady time [s] of the latest valid command
        self._watchdog_active = True

    @property
    def timeout(self):
        """Watchdog timeout [s]."""
        return self._timeout

    @timeout.setter
    def timeout(self, value):
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f'timeout must be a positive time in s, got {value!r}')
        self._timeout = value

    @property
    def watchdog_active(self):
        """True while the watchdog holds the command at 0 N (as of the last call)."""
        return self._watchdog_active

    @property
    def latest(self):
        """The latest valid command after limiting [N], whether or not it is stale."""
        return self._command

    def receive(self, force, now):
        """Take a command u [N] that arrived at steady time ``now`` [s].

        Returns
        -------
        str
            ``ACCEPTED``, ``LIMITED`` (used at +-F_max) or ``REJECTED`` (not finite, ignored).
        """
        self.counters.received += 1
        if not math.isfinite(force):
            self.counters.rejected_non_finite += 1
            return self.REJECTED
        outcome = self.ACCEPTED
        if abs(force) > self._force_limit:
            self.counters.limited += 1
            force = math.copysign(self._force_limit, force)
            outcome = self.LIMITED
        self._command = force
        self._last_valid = now
        self._watchdog_active = False
        return outcome

    def command(self, now):
        """Return the force [N] to apply at steady time ``now`` [s], running the watchdog."""
        stale = self._last_valid is None or now - self._last_valid > self._timeout
        if stale and not self._watchdog_active:
            self.counters.watchdog_trips += 1
        self._watchdog_active = stale
        return 0.0 if stale else self._command
