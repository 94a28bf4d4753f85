"""What the fault tests share: a tape of topics with receive times, reaction times, diagnostics.

Every reaction time is measured on the test side's steady clock (``time.monotonic()``) between
two receipts, so it includes the DDS delivery to this process; each test prints it as
``reaction <case>: <ms> ms (limit <ms> ms)``, which ``pytest -rP`` shows, and asserts it
against the node's own time (a timeout, a stale limit) plus a margin for deliveries and
scheduling scaled to this machine (``support.timing``, the ``machine`` fixture).
"""

import bisect
import itertools
import math
import time

from diagnostic_msgs.msg import DiagnosticArray

from hydro_backstepping.nodes.diagnostics import decode_values, find_status
from hydro_backstepping.nodes.topics import DIAGNOSTICS, PLANT_NODE

from support.polling import wait_for
from support.ros_harness import Received

DIAGNOSTICS_QOS = 10
COMMAND_TIMEOUT = 0.02  # [s] the plant's default watchdog
# Command received -> current seen: the watchdog time, then one sensor period, the current lag
# and the delivery to a busy test process, which the margin covers on a quiet machine.
WATCHDOG_MARGIN = 0.08  # [s]


def watchdog_limit(machine):
    """Bound of the plant's watchdog reaction as the test side sees it, on ``machine``."""
    return machine.limit(COMMAND_TIMEOUT, WATCHDOG_MARGIN)


class Tape:
    """Keep every message of some topics with its receive time, from subscriptions made now.

    Parameters
    ----------
    test_node : ros_harness.TestNode
    topics : dict of str to (str, type, qos)
        Key -> (topic, message type, QoS); ``tape[key]`` is the list of ``Received``.
    """

    def __init__(self, test_node, topics):
        self._received = {key: [] for key in topics}
        self._subscriptions = [
            test_node.node.create_subscription(
                msg_type, topic, lambda msg, store=self._received[key]: store.append(
                    Received(time.monotonic(), msg)), qos)
            for key, (topic, msg_type, qos) in topics.items()]

    def __getitem__(self, key):
        return self._received[key]

    def since(self, key, start):
        """Messages of ``key`` received at or after ``start`` [s]."""
        items = self._received[key]
        return items[bisect.bisect_left(items, start, key=lambda item: item.time):]

    def wait_matched(self, timeout=20.0):
        """Wait until every subscription has matched a publisher."""
        wait_for('every taped topic to match', lambda: all(
            subscription.get_publisher_count() > 0 for subscription in self._subscriptions),
            timeout)

    def wait_first(self, key, condition, start, what, timeout=5.0):
        """Wait for the first message of ``key`` since ``start`` that satisfies ``condition``.

        Returns
        -------
        Received
        """
        found = []

        def seen():
            found[:] = [item for item in self.since(key, start) if condition(item.msg)][:1]
            return bool(found)

        wait_for(what, seen, timeout)
        return found[0]


def status_values(msg, name):
    """Key/values and level of the status ``name`` in a DiagnosticArray, or None."""
    status = find_status(msg, name)
    return None if status is None else (decode_values(status), status.level)


def plant_diagnostics(items):
    """Key/values of the plant's status in each taped DiagnosticArray of ``items``."""
    return [values for item in items
            for values, _ in [status_values(item.msg, PLANT_NODE) or ({}, None)]
            if 'longest_tick [s]' in values]


def plant_status(tape, since, condition=lambda values: True, what='plant diagnostics',
                 timeout=10.0):
    """Key/values and level of the first plant status received after ``since`` [s] that passes.

    ``tape`` holds ``diagnostics_topic()``, subscribed before.  A subscription made for each
    reading has to be discovered by the plant first, every time: beside a 1 kHz stream of
    commands on a loaded machine, one got a single status in 5 s (a lost discovery message
    waits for the next heartbeat, 3 s in Fast DDS).
    """
    def passes(msg):
        found = status_values(msg, PLANT_NODE)
        return bool(found) and condition(found[0])

    return status_values(tape.wait_first('diagnostics', passes, since, what, timeout).msg,
                         PLANT_NODE)


def diagnostics_topic():
    """Tape entry of the diagnostics topic."""
    return (DIAGNOSTICS.name, DiagnosticArray, DIAGNOSTICS_QOS)


def reaction(case, seconds, limit):
    """Print the measured reaction time of ``case`` and check it against ``limit`` [s]."""
    print(f'reaction {case}: {1e3 * seconds:.1f} ms (limit {1e3 * limit:.0f} ms)')
    assert math.isfinite(seconds) and 0.0 <= seconds < limit, (
        f'{case}: reacted after {1e3 * seconds:.1f} ms, limit {1e3 * limit:.0f} ms')
    return seconds


def watchdog_reaction(tape, killed, case, limit, command_timeout, period=1e-3):
    """Check the time from ``killed`` (a sender's SIGKILL) to the plant's coil current at 0 A.

    Returns the first 0 A receipt.  The time is measured on this process's tape when the
    plant's current kept arriving here.  On a loaded machine this process at times got
    nothing for about a second after a participant was killed: then the receipt times say
    nothing of the plant, and the plant's own counters bound its reaction in its own time
    instead: the watchdog timeout, plus a period, plus its longest tick.  The periods its timer
    overran meanwhile are reported, not counted: they are the machine's load (587 once, beside
    three test workers on 2 cores), where a plant whose publish() blocked on the dead
    participant's shared-memory port (docs/install.md, UDP loopback) shows in its longest
    tick and fails the bound.  The tape needs the keys ``current`` (std_msgs/Float64) and
    ``diagnostics``.
    """
    dropped = tape.wait_first('current', lambda msg: abs(msg.data) < 0.01, killed,
                              'the coil current at 0 A')
    receipts = [killed] + [item.time for item in tape.since('current', killed)
                           if item.time <= dropped.time]
    gap = max(later - earlier for earlier, later in itertools.pairwise(receipts))
    if gap <= limit:
        reaction(case, dropped.time - killed, limit)
        return dropped
    print(f'{case}: nothing received for {1e3 * gap:.0f} ms; timed by the plant instead')
    before = plant_diagnostics(item for item in tape['diagnostics'] if item.time < killed)
    wait_for('plant diagnostics after the gap',
             lambda: plant_diagnostics(tape.since('diagnostics', dropped.time)), 5.0)
    after = plant_diagnostics(tape.since('diagnostics', killed))
    overrun = (int(after[-1]['sensor_period_overruns'])
               - int(before[-1]['sensor_period_overruns']))
    longest = max(float(values['longest_tick [s]']) for values in after)
    reaction(f'{case} (by the plant: {overrun} periods overrun, longest tick '
             f'{1e3 * longest:.1f} ms)', command_timeout + period + longest, limit)
    return dropped
