"""A bare rclpy node that measures this machine for the timing tests: a timer, then an echo.

    python -m support.timing_probe [--timer-seconds 1.0]

First a 1 kHz steady-clock timer runs alone for ``--timer-seconds`` and the node prints
``timer_rate <Hz>``, the rate it reached; then it sends back every ``timing/ping``
(std_msgs/Float64) on ``timing/pong`` until SIGINT or SIGTERM.  The EventsExecutor, as the
package's nodes use it.
"""

import argparse
import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import Float64

from hydro_backstepping.nodes.executors import run_node

PING, PONG = 'timing/ping', 'timing/pong'
TIMER_RATE = 1000.0  # [Hz]


class TimingProbe(Node):
    """Counts its 1 kHz timer for a while, then echoes pings."""

    def __init__(self, timer_seconds):
        super().__init__('timing_probe')
        self._ticks = 0
        self._timer_seconds = timer_seconds
        self._started = None
        self._pong = self.create_publisher(Float64, PONG, 10)
        self.create_subscription(Float64, PING, self._pong.publish, 10)
        self._timer = self.create_timer(1.0 / TIMER_RATE, self._tick,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _tick(self):
        now = time.monotonic()
        if self._started is None:
            self._started = now
            return
        self._ticks += 1
        if now - self._started >= self._timer_seconds:
            self._timer.cancel()
            print(f'timer_rate {self._ticks / (now - self._started):.1f}', flush=True)


def main(args=None):
    """Measure the timer, then echo until SIGINT or SIGTERM."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--timer-seconds', type=float, default=1.0, help='[s]')
    options = parser.parse_args(args)
    run_node('timing_probe', lambda: TimingProbe(options.timer_seconds))


if __name__ == '__main__':
    main()
