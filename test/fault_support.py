"""What the fault tests share: a tape of topics with receive times, reaction times, diagnostics.

Every reaction time is measured on the test side's steady clock (``time.monotonic()``) between
two receipts, so it includes the DDS delivery to this process; each test prints it as
``reaction <case>: <ms> ms (limit <ms> ms)``, which ``pytest -rP`` shows, and asserts it
against the documented limit with a margin for a loaded 2-core machine.
"""

import bisect
import math
import time

from diagnostic_msgs.msg import DiagnosticArray
from ros_harness import Received

DIAGNOSTICS_QOS = 10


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


def wait_for(what, condition, timeout):
    """Poll ``condition`` every 5 ms; TimeoutError naming ``what`` after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise TimeoutError(f'waited {timeout} s for {what}')
        time.sleep(0.005)


def status_values(msg, name):
    """Key/values and level of the status ``name`` in a DiagnosticArray, or None."""
    for status in msg.status:
        if status.name == name:
            return {value.key: value.value for value in status.values}, status.level
    return None


def diagnostics_topic():
    """Tape entry of the diagnostics topic."""
    return ('diagnostics', DiagnosticArray, DIAGNOSTICS_QOS)


def reaction(case, seconds, limit):
    """Print the measured reaction time of ``case`` and check it against ``limit`` [s]."""
    print(f'reaction {case}: {1e3 * seconds:.1f} ms (limit {1e3 * limit:.0f} ms)')
    assert math.isfinite(seconds) and 0.0 <= seconds < limit, (
        f'{case}: reacted after {1e3 * seconds:.1f} ms, limit {1e3 * limit:.0f} ms')
    return seconds
