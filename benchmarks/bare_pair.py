"""The floor of a DDS loop in rclpy: bare plant, controller and recorder, the package's traffic.

    python -m benchmarks.bare_pair --role plant|controller|recorder --rate 1000 --duration 10

The ``plant`` role publishes the five sensor messages of the package's plant each period on a
steady-clock timer (two ``JointState``, two ``FluidPressure``, one ``Float64``) and takes the
force command; the ``controller`` role takes the five and publishes a ``Float64`` command and a
28-double ``Float64MultiArray`` status each period on its own timer; the ``recorder`` role takes
all seven serialized (``raw``), as the trial's recorder does, so that each message has the
readers it has in a trial.  Nothing else: no physics, no law, no bookkeeping, no bag.  All spin
in the ``EventsExecutor``, with the package's QoS (reliable, keep-last 10) and the recorder's.
At the end each prints one JSON line: the periods its timer ran (the recorder: the encoder
messages it took) and the CPU time (user + system) it took over the measured window, so the
real-time benchmark can set the package's CPU per period beside this floor.
"""

import argparse
import json
import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Float64, Float64MultiArray

from hydro_backstepping.core.control_loop import STATUS_FIELDS
from hydro_backstepping.nodes import topics
from hydro_backstepping.nodes.executors import plain_executor, ros_context, spin_until
from hydro_backstepping.nodes.qos import QOS, SENSOR_READER_QOS
from hydro_backstepping.tools.recorder import reader_qos

SENSORS = ((topics.SPOOL_POSITION, JointState), (topics.CYLINDER_POSITION, JointState),
           (topics.PISTON_PRESSURE, FluidPressure), (topics.ROD_PRESSURE, FluidPressure),
           (topics.SOLENOID_CURRENT, Float64))
WARM_UP = 1.0  # [s] before the measured window
ROLES = ('plant', 'controller', 'recorder')


class BarePair(Node):
    """One side of the bare loop; counts its timer's periods."""

    def __init__(self, role, rate):
        super().__init__(f'bare_{role}')
        self.periods = 0
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        if role == 'plant':
            self._sensor_out = [(self.create_publisher(kind, topic.name, QOS), kind())
                                for topic, kind in SENSORS]
            self.create_subscription(Float64, topics.FORCE_COMMAND.name, self._take, QOS)
            self.create_timer(1.0 / rate, self._publish_sensors, clock=steady)
        elif role == 'recorder':
            for topic, kind in SENSORS + ((topics.FORCE_COMMAND, Float64),
                                          (topics.CONTROLLER_STATUS, Float64MultiArray)):
                self.create_subscription(
                    kind, topic.name,
                    self._count if topic == topics.CYLINDER_POSITION else self._take,
                    reader_qos(), raw=True)
        else:
            for topic, kind in SENSORS:
                self.create_subscription(kind, topic.name, self._take, SENSOR_READER_QOS)
            self._command = self.create_publisher(Float64, topics.FORCE_COMMAND.name, QOS)
            self._status = self.create_publisher(Float64MultiArray,
                                                 topics.CONTROLLER_STATUS.name, QOS)
            self.create_timer(1.0 / rate, self._publish_command, clock=steady)

    def _take(self, message):
        pass

    def _count(self, message):
        self.periods += 1

    def _publish_sensors(self):
        self.periods += 1
        stamp = self.get_clock().now().to_msg()
        for publisher, message in self._sensor_out:
            if isinstance(message, JointState):
                message.header.stamp = stamp
                message.name, message.position = ['joint'], [float(self.periods)]
            elif isinstance(message, FluidPressure):
                message.header.stamp = stamp
                message.fluid_pressure = float(self.periods)
            else:
                message.data = float(self.periods)
            publisher.publish(message)

    def _publish_command(self):
        self.periods += 1
        self._command.publish(Float64(data=float(self.periods)))
        self._status.publish(Float64MultiArray(data=[float(self.periods)] * len(STATUS_FIELDS)))


def main(argv=None):
    """Run one role for ``--duration`` s after a warm-up; print periods and CPU seconds."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--role', choices=ROLES, required=True)
    parser.add_argument('--rate', type=float, default=1000.0)
    parser.add_argument('--duration', type=float, default=10.0)
    options = parser.parse_args(argv)
    with ros_context() as stop:
        node = BarePair(options.role, options.rate)
        executor = plain_executor(node)
        end_warm_up = time.monotonic() + WARM_UP
        spin_until(executor, stop, lambda: time.monotonic() >= end_warm_up)
        periods, cpu, started = node.periods, time.process_time(), time.monotonic()
        spin_until(executor, stop, lambda: time.monotonic() >= started + options.duration)
        print(json.dumps({'role': options.role, 'periods': node.periods - periods,
                          'cpu_seconds': time.process_time() - cpu,
                          'seconds': time.monotonic() - started}), flush=True)
        executor.remove_node(node)
        node.destroy_node()


if __name__ == '__main__':
    main()
