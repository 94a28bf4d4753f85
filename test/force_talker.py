"""A node publishing a constant solenoid force command at a fixed rate, as a controller would.

Usage: python -m force_talker --value 20.0 [--rate 1000] [--topic solenoid/force_command]
"""

import argparse

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from std_msgs.msg import Float64

from hydro_backstepping.controller_node import QOS


def main(args=None):
    """Publish ``--value`` [N] at ``--rate`` [Hz] until SIGINT; SIGKILL is what the tests use."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--value', type=float, required=True, help='[N]')
    parser.add_argument('--rate', type=float, default=1000.0, help='[Hz]')
    parser.add_argument('--topic', default='solenoid/force_command')
    options = parser.parse_args(args)
    rclpy.init()
    try:
        node = Node('force_talker')
        publisher = node.create_publisher(Float64, options.topic, QOS)
        message = Float64(data=options.value)
        node.create_timer(1.0 / options.rate, lambda: publisher.publish(message))
        executor = EventsExecutor()
        executor.add_node(node)
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
