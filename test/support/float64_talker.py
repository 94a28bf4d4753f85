"""A node publishing std_msgs/Float64 at a fixed rate: its count 0, 1, 2, ... or one value.

Usage: python -m support.float64_talker --topic harness/float64 --rate 100 [--ignore-sigterm]
       python -m support.float64_talker --topic solenoid/force_command --rate 1000 --value 20
"""

import argparse
import signal

from rclpy.node import Node
from std_msgs.msg import Float64

from hydro_backstepping.nodes.executors import STOP_SIGNALS, run_node

# Reliable, keep last 1000: 10 s at 100 Hz, 1 s at 1 kHz.  A reader starved for longer than
# its writer's history (10 samples: 100 ms at 100 Hz, seen beside two CPU hogs) loses samples.
HISTORY = 1000


class Float64Talker(Node):
    """Publishes ``value``, or its message count, as Float64 on ``topic`` at ``rate`` [Hz]."""

    def __init__(self, topic, rate, value=None):
        super().__init__('float64_talker')
        self.count = 0
        self.value = value
        self.publisher = self.create_publisher(Float64, topic, HISTORY)
        self.timer = self.create_timer(1.0 / rate, self.publish_count)

    def publish_count(self):
        """Publish the value, or the number of messages sent before this one."""
        self.publisher.publish(Float64(data=float(self.count if self.value is None
                                                  else self.value)))
        self.count += 1


def main(args=None):
    """Parse the arguments and publish until SIGINT (or SIGTERM, unless it is ignored)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--topic', default='harness/float64')
    parser.add_argument('--rate', type=float, default=100.0, help='[Hz]')
    parser.add_argument('--value', type=float, help='publish this value instead of the count')
    parser.add_argument('--ignore-sigterm', action='store_true',
                        help='ignore SIGTERM, as a hung node would')
    options = parser.parse_args(args)
    if options.ignore_sigterm:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)

    def talker():
        node = Float64Talker(options.topic, options.rate, options.value)
        print(f'publishing {options.topic} at {options.rate:g} Hz', flush=True)
        return node

    run_node('float64_talker', talker, signals=(signal.SIGINT,) if options.ignore_sigterm
             else STOP_SIGNALS)


if __name__ == '__main__':
    main()
