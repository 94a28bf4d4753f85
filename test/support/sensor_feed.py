"""A node publishing the controller's stamped sensor topics at a fixed rate, with faults on demand.

    python -m support.sensor_feed [--rate 1000]

Each topic carries a constant value: the default model at rest at x = 0.15 m, spool centred,
the chamber pressures that hold the load.  Parameters per sensor, by its name in the sensor
table (``spool_position``, ``cylinder_position``, ``piston_pressure``, ``rod_pressure``),
changeable while running:

- ``<sensor>.value``: the value sent [m, or gauge Pa: a pressure goes out absolute, over the
  default ``ambient_pressure``];
- ``<sensor>.fault``: ``none``, ``silent`` (send nothing), ``nan``, ``out_of_range`` (1e9),
  ``backwards`` (each stamp 1 ms before the previous one), ``no_joint`` (JointState
  without the expected joint name) or ``truncated`` (the first 10 bytes of the serialized
  message: not a message of its type).
"""

import argparse
import time

from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.serialization import serialize_message
from sensor_msgs.msg import FluidPressure, JointState

from hydro_backstepping.core.backstepping import holding_pressures
from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.core.sensor_table import STAMPED_SENSORS
from hydro_backstepping.nodes.executors import run_node
from hydro_backstepping.nodes.qos import QOS
from hydro_backstepping.nodes.sensor_messages import PressureReference

ABSOLUTE = PressureReference().absolute
FAULTS = ('none', 'silent', 'nan', 'out_of_range', 'backwards', 'no_joint', 'truncated')
PISTON_PRESSURE, ROD_PRESSURE = holding_pressures(ModelParameters())
AT_REST = {'spool_position': 0.0, 'cylinder_position': 0.15, 'piston_pressure': PISTON_PRESSURE,
           'rod_pressure': ROD_PRESSURE}
# sensor name -> (topic, joint or None for FluidPressure, value at rest)
FED = {sensor.name: (sensor.topic, sensor.joint, AT_REST[sensor.name])
       for sensor in STAMPED_SENSORS}


class SensorFeed(Node):
    """Publishes every sensor at ``rate`` [Hz] from its parameters."""

    def __init__(self, rate):
        super().__init__('sensor_feed')
        self._sensor_publishers = {}
        self._settings = {}
        self._backwards_stamp = {}
        for sensor, (topic, joint, value) in FED.items():
            self._settings[f'{sensor}.value'] = self.declare_parameter(
                f'{sensor}.value', value).value
            self._settings[f'{sensor}.fault'] = self.declare_parameter(
                f'{sensor}.fault', 'none').value
            self._sensor_publishers[sensor] = self.create_publisher(
                FluidPressure if joint is None else JointState, topic, QOS)
        self.add_on_set_parameters_callback(self._check)
        self.add_post_set_parameters_callback(self._apply)
        self.create_timer(1.0 / rate, self._publish, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _check(self, parameters):
        for parameter in parameters:
            if parameter.name.endswith('.fault') and parameter.value not in FAULTS:
                return SetParametersResult(
                    successful=False, reason=f'fault must be one of {", ".join(FAULTS)}')
        return SetParametersResult(successful=True)

    def _apply(self, parameters):
        self._settings.update((parameter.name, parameter.value) for parameter in parameters)

    def _publish(self):
        now = time.time()
        for sensor, (_, joint, _) in FED.items():
            fault = self._settings[f'{sensor}.fault']
            if fault == 'silent':
                continue
            value = self._settings[f'{sensor}.value']
            stamp = now
            if fault == 'nan':
                value = float('nan')
            elif fault == 'out_of_range':
                value = 1e9
            if fault == 'backwards':
                stamp = self._backwards_stamp.get(sensor, now) - 1e-3
                self._backwards_stamp[sensor] = stamp
            else:
                self._backwards_stamp.pop(sensor, None)
            if joint is None:
                msg = FluidPressure(fluid_pressure=ABSOLUTE(value))
            else:
                name = 'other' if fault == 'no_joint' else joint
                msg = JointState(name=[name], position=[value])
            seconds = int(stamp)
            msg.header.stamp.sec = seconds
            msg.header.stamp.nanosec = int((stamp - seconds) * 1e9)
            if fault == 'truncated':
                msg = bytes(serialize_message(msg))[:10]
            self._sensor_publishers[sensor].publish(msg)


def main(args=None):
    """Publish until SIGINT or SIGTERM."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--rate', type=float, default=1000.0, help='[Hz]')
    options = parser.parse_args(args)
    run_node('sensor_feed', lambda: SensorFeed(options.rate))


if __name__ == '__main__':
    main()
