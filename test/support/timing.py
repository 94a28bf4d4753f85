"""Bounds for the ``timing`` tests, derived from the machine the tests run on.

Once per test session, on the first ``timing`` test that asks (the ``machine`` fixture),
``measure`` starts ``support.timing_probe`` as its own process and takes two figures with
the machine as it is at that moment (loaded by whatever else runs):

- ``timer_rate``: the rate a bare rclpy 1 kHz steady-clock timer reaches there [Hz];
- ``round_trip``: the test node -> probe -> test node round trip of a Float64 over DDS,
  ``ROUND_TRIPS`` of them one after the other: p50, p99 and max [s].

From them, ``slowdown`` says how much slower than the machine the stated margins were written
for this one is: 1 when a round trip's p99 is at most ``DELIVERY_MARGIN / DELIVERY_SCALE``
(4 ms), its median at most ``ROUND_TRIP_MEDIAN`` and the bare timer holds 1 kHz, and in
proportion beyond.  The median is the cost of a message through rclpy and DDS in a Python
process, which bounds the rate a node reaches: on a host slow all the time it grows where the
p99 need not (1.4 ms against 0.7, p99 3.4 ms, and the plant at 490 Hz on a quiet machine).
A timing test then states what its node must do (a watchdog timeout, a stale limit, a rate)
and a margin for the deliveries and the scheduling a quiet 2-core machine adds, and ``limit``
(reactions) or ``rate_floor`` (rates) scales that margin by ``slowdown``.  What a node does in
its own time stays exact; only the allowance for the machine grows.  Each test prints its
figure and its limit (``pytest -rP`` shows them) and the session header line gives the
measurement.
"""

from dataclasses import dataclass
import statistics
import threading
import time

from std_msgs.msg import Float64

from support.polling import wait_for
from support.timing_probe import PING, PONG, TIMER_RATE

ROUND_TRIPS = 200
DELIVERY_MARGIN = 0.04  # [s] allowed for one delivery to a busy test process, quiet machine
DELIVERY_SCALE = 10.0  # one delivery may take this many round-trip p99s on a loaded machine
ROUND_TRIP_MEDIAN = 0.7e-3  # [s] the round trip's median on the quiet 2-core machine of the
# stated margins


@dataclass(frozen=True)
class MachineTiming:
    """What ``measure`` found: the bare timer's rate [Hz] and round-trip percentiles [s]."""

    timer_rate: float
    round_trip_p50: float
    round_trip_p99: float
    round_trip_max: float

    @property
    def slowdown(self):
        """How many times the stated margins this machine needs now (at least 1)."""
        return max(1.0, DELIVERY_SCALE * self.round_trip_p99 / DELIVERY_MARGIN,
                   self.round_trip_p50 / ROUND_TRIP_MEDIAN, TIMER_RATE / self.timer_rate)

    def limit(self, nominal, margin):
        """Bound of a reaction: ``nominal`` [s], the node's own time, plus ``margin`` scaled."""
        return nominal + margin * self.slowdown

    def rate_floor(self, rate, share):
        """Lowest rate [Hz] to accept of a node running at ``rate``: ``share`` of it, scaled."""
        return share * rate / self.slowdown

    def __str__(self):
        return (f'bare 1 kHz timer {self.timer_rate:.0f} Hz, DDS round trip p50/p99/max '
                f'{1e3 * self.round_trip_p50:.2f}/{1e3 * self.round_trip_p99:.2f}/'
                f'{1e3 * self.round_trip_max:.2f} ms: margins x{self.slowdown:.2f}')


def measure(probe, test_node, count=ROUND_TRIPS, timeout=30.0):
    """Measure with the started ``probe`` process (a ``NodeProcess``) and ``test_node``."""
    wait_for('the timer rate of the timing probe', lambda: 'timer_rate' in (
        probe.stdout_path.read_text()), timeout, period=0.05, seen=probe.output)
    timer_rate = float(probe.stdout_path.read_text().split('timer_rate')[1].split()[0])
    arrived = {}
    event = threading.Event()

    def on_pong(msg):
        arrived[int(msg.data)] = time.monotonic()
        event.set()

    node = test_node.node
    subscription = node.create_subscription(Float64, PONG, on_pong, 10)
    publisher = node.create_publisher(Float64, PING, 10)
    try:
        wait_for('the timing probe to match both ways', lambda: publisher.get_subscription_count()
                 > 0 and subscription.get_publisher_count() > 0, timeout, seen=probe.output)
        warm_up = 10
        trips = []
        for index in range(count + warm_up):
            event.clear()
            sent = time.monotonic()
            publisher.publish(Float64(data=float(index)))
            while index not in arrived:
                if not event.wait(timeout):
                    raise TimeoutError(f'no pong {index} from the timing probe in {timeout} s')
                event.clear()
            if index >= warm_up:
                trips.append(arrived[index] - sent)
            time.sleep(0.002)
    finally:
        node.destroy_publisher(publisher)
        node.destroy_subscription(subscription)
    trips.sort()
    return MachineTiming(timer_rate, statistics.median(trips),
                         trips[min(len(trips) - 1, int(0.99 * len(trips)))], trips[-1])
