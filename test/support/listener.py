"""What the controller node publishes, kept with receive times; statuses by the package codec."""

import bisect
import time

from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray

from hydro_backstepping.nodes.diagnostics import decode_values, find_status
from hydro_backstepping.nodes.qos import QOS
from hydro_backstepping.nodes.status import decode

from support.polling import wait_for
from support.ros_harness import Received

NOMINAL_RATE = 1000.0  # [Hz] the control rate of the tests' configuration
STALL_FACTOR = 4.0  # a wait on the loop's progress lasts at most this many times its timeout


class Listener:
    """Keep everything the controller publishes, with receive times (time.monotonic())."""

    def __init__(self, test_node, piston=False):
        self.commands, self.statuses, self.diagnostics, self.pistons = [], [], [], []
        self._subscriptions = []
        node = test_node.node
        topics = [('solenoid/force_command', Float64, self.commands),
                  ('controller/status', Float64MultiArray, self.statuses),
                  ('diagnostics', DiagnosticArray, self.diagnostics)]
        if piston:  # also the piston position sensor
            topics.append(('cylinder/position', JointState, self.pistons))
        for topic, msg_type, store in topics:
            self._subscriptions.append(node.create_subscription(
                msg_type, topic, lambda msg, store=store: store.append(
                    Received(time.monotonic(), msg)), QOS))

    def wait_matched(self, timeout=15.0):
        """Wait until command, status and diagnostics subscriptions match the controller."""
        self.wait('the controller to match the subscriptions', lambda: all(
            subscription.get_publisher_count() > 0 for subscription in self._subscriptions[:3]),
            timeout)

    def wait(self, what, condition, timeout=10.0):
        """Wait for ``condition``; TimeoutError with the last diagnostics after ``timeout`` s."""
        return wait_for(what, condition, timeout, period=0.01,
                        seen=lambda: f'last diagnostics: {self.last_diagnostics()}')

    def commands_since(self, start):
        """Return the force commands received at or after ``start`` [s]."""
        first = bisect.bisect_left(self.commands, start, key=lambda item: item.time)
        return [item.msg.data for item in self.commands[first:]]

    def next_commands(self, start, count, timeout=10.0):
        """Wait until ``count`` commands came since ``start``; return all that came since."""
        self.wait(f'{count} commands', lambda: len(self.commands_since(start)) >= count,
                  timeout)
        return self.commands_since(start)

    def statuses_since(self, start):
        """Return the statuses received at or after ``start`` [s], decoded."""
        first = bisect.bisect_left(self.statuses, start, key=lambda item: item.time)
        return [decode(item.msg) for item in self.statuses[first:]]

    def last_diagnostics(self):
        """Message and values of the newest backstepping_controller diagnostic status."""
        for item in reversed(self.diagnostics):
            status = find_status(item.msg, 'backstepping_controller')
            if status is not None:
                return status.message, decode_values(status)
        return None, {}

    def wait_for_state(self, state, timeout=5.0, rate=NOMINAL_RATE):
        """Wait for diagnostics saying ``state`` exactly; return (message, values).

        ``timeout`` [s] counts the loop's progress, not wall time: the wait fails once the
        controller has sent ``timeout x rate`` commands (one a control period, 0 N while it
        holds) since it began, so a loop that the machine slows down gets the periods it
        needs (a restart after bad samples waits for a number of good periods).  A loop that
        stalls fails it after STALL_FACTOR x ``timeout`` of wall time.
        """
        first, budget = len(self.commands), round(timeout * rate)

        def reached():
            if self.last_diagnostics()[0] == state:
                return True
            assert len(self.commands) - first < budget, (
                f'{budget} control periods without diagnostics state {state!r}; last '
                f'diagnostics: {self.last_diagnostics()}')
            return False
        self.wait(f'diagnostics state {state!r}', reached, STALL_FACTOR * timeout)
        return self.last_diagnostics()
