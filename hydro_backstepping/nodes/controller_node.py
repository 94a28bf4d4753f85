"""Controller node ``backstepping_controller``: sensors in, solenoid force out, at a fixed rate.

    ros2 run hydro_backstepping controller_node --ros-args --params-file config/default.yaml
    ros2 param set /backstepping_controller backstepping.k2 300.0
    ros2 param set /backstepping_controller law pid
    ros2 param set /backstepping_controller reference.amplitude 0.03
    ros2 lifecycle set /backstepping_controller deactivate   # one last 0 N, then nothing

A thin adapter over
:class:`~hydro_backstepping.core.tracking_controller.TrackingController`: it keeps the newest
sample of each sensor topic in a :class:`~hydro_backstepping.core.sensor_watch.SensorWatch`,
and hands each to the driver of its ``time_mode``
(:mod:`~hydro_backstepping.nodes.time_modes`), which runs one control step per period and
publishes the force command: in ``wall`` mode when the samples of a sensor tick are complete,
and on a steady-clock timer once none came for longer than the stale limit; in ``lockstep``
when the samples of a control tick are.
The reference clock starts once every sensor has been heard from.  Late (stale) samples keep
the last command for up to ``coast_limit``; a longer silence, or a missing or invalid sample,
commands 0 N, and the node says which sensor and why.  After a hold longer than
``restart_periods`` the controller restarts from the measured state on the running reference,
after a shorter one it resumes in place (:mod:`~hydro_backstepping.core.control_loop`).

Parameters (``ros2 param describe`` gives unit and range): the shared model (``/**``),
``law``, ``control_rate``, ``stale_periods``, ``backstepping.*``, ``pid.*``, ``reference.*`` and
``estimator.*``.  ``law``, ``backstepping.*``, ``pid.*`` and ``reference.*`` can be changed while
running: a change is validated by checking each changed value against its range or choices
and building the new gains or reference whole (the parameter groups of
:mod:`~hydro_backstepping.nodes.controller_parameters`); what was built is kept and swapped in
between two steps, or the change is rejected with the reason.  The model, ``control_rate``,
``stale_periods``, ``restart_periods`` and ``estimator.*`` are read-only.  Every reference
field is checked against its own range; only the active ``reference.kind`` is built (and must
fit the stroke), the others when the kind changes to theirs, and arrays that must agree in
length (a multisine's) change together in one ``set_parameters_atomically`` request.  Doubles
take doubles: ``300.0``, not ``300``.

Published: ``solenoid/force_command`` (Float64, N), ``controller/status`` (Float64MultiArray,
the fields of ``STATUS_FIELDS`` in ``layout.dim[0].label``, only on steps where the law ran) and
``diagnostics``.  Every topic is reliable, keep-last 10 (nodes/qos.py says why).
"""

import argparse
import sys

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.clock import Clock, ClockType
from std_msgs.msg import String

from hydro_backstepping.core.control_loop import seconds
from hydro_backstepping.core.sensor_table import FLOAT64, FLUID_PRESSURE, JOINT_STATE, SENSORS
from hydro_backstepping.nodes import cdr, controller_reporting, topics
from hydro_backstepping.nodes.controller_parameters import (
    controller_groups,
    law_spec,
    loop_from,
    runtime_config,
)
from hydro_backstepping.nodes.controller_reporting import LoopMonitor
from hydro_backstepping.nodes.diagnostics import OK, diagnostics_message, status_name
from hydro_backstepping.nodes.executors import add_executor_argument, loop_executor, run_node
from hydro_backstepping.nodes.managed import ManagedNode
from hydro_backstepping.nodes.qos import QOS, SETTINGS_QOS
from hydro_backstepping.nodes.realtime import REALTIME_SPECS, RealtimeSettings
from hydro_backstepping.nodes.ros_parameters import (
    InvalidParameterError,
    declare,
    declare_clock_parameters,
    declare_model_parameters,
    non_ros_arguments,
    plain,
    reject_unknown,
)
from hydro_backstepping.nodes.sensor_messages import (
    MESSAGE_CLASSES,
    declare_pressure_range,
    declare_pressure_reference,
    joint_reading,
)
from hydro_backstepping.nodes.settings_topic import settings_message
from hydro_backstepping.nodes.time_modes import drivers

DESCRIPTION = ('Backstepping controller node: sensor topics in, solenoid force command out at '
               'a fixed rate.')
USAGE = """\
examples:
  ros2 run hydro_backstepping controller_node --ros-args --params-file config/default.yaml
  ros2 param set /backstepping_controller backstepping.k2 300.0
  ros2 param set /backstepping_controller law pid
"""

DIAGNOSTICS_PERIOD = 0.2  # [s]


class ControllerNode(ManagedNode):
    """Sensor topics in, ``solenoid/force_command`` out once per control period.

    The driver of the time mode (:mod:`~hydro_backstepping.nodes.time_modes`) runs the
    periods: in ``wall`` mode the complete samples of a sensor tick, and a steady-clock timer
    once none came for longer than the stale limit; in ``lockstep`` the complete set of samples
    of a control tick (each stamped with the tick's simulated time), and the command also goes
    out stamped with that tick on ``solenoid/force_command_stamped``.

    A managed node (:mod:`~hydro_backstepping.nodes.managed`): configuring builds the law and
    the publishers; active, it commands; deactivating sends one 0 N and then nothing (the
    plant's watchdog holds 0 N from there, and another controller may take the valve), and
    the next activation starts afresh from the measured state, as at a first start.
    """

    def __init__(self):
        super().__init__(topics.CONTROLLER_NODE)
        self.realtime = RealtimeSettings.from_values(declare(self, REALTIME_SPECS))
        if self.autostart:
            self.start()

    def configure(self):
        """Check the parameters, build the law and loop, make the publishers and timers."""
        self.model = declare_model_parameters(self)
        self.clock = declare_clock_parameters(self)
        self.period = self.clock.control_period
        self._gauge = declare_pressure_reference(self).gauge
        self._pressure_range = declare_pressure_range(self)
        law = declare(self, (law_spec(self.model, self.period),))['law']
        self.groups = controller_groups(self.model, self.period, law)
        built = [group.declare(self) for group in self.groups]
        reject_unknown(self)
        self._build_loop(built)
        self._pending = None  # the RuntimeConfig of the change validated last
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)

        # Subscriptions first: a plant in lockstep starts once it sees the command publisher,
        # and by then it has seen these readers too.
        driver = drivers(self.clock.time_mode).controller
        self._subscribe_sensors(driver.READER_QOS)
        self._driver = driver(self, self.clock)
        self._diagnostics_publisher = self.create_publisher(
            DiagnosticArray, topics.DIAGNOSTICS.name, QOS)
        self._settings_publisher = self.create_publisher(
            String, topics.CONTROLLER_SETTINGS.name, SETTINGS_QOS)
        self._new_run()
        self.create_timer(DIAGNOSTICS_PERIOD, self._publish_diagnostics,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._publish_settings()
        self.monitor.warn_beyond_physics(self.controller.reference, self.controller.law,
                                         self._pressure_range)
        self.get_logger().info(
            f'{self.controller.law} law at {1.0 / self.period:g} Hz ({self.clock.time_mode}), '
            f'stale after {1e3 * self.watch.stale_limit:g} ms, last command kept for '
            f'{1e3 * self.loop.coast_limit:g} ms')

    def _subscribe_sensors(self, reader_qos):
        """Subscribe to every sensor of the sensor table with ``reader_qos``."""
        # Taken as bytes and decoded by nodes.cdr: about a fifth of the CPU of rclpy's messages.
        for sensor in SENSORS:
            self.create_subscription(MESSAGE_CLASSES[sensor.message], sensor.topic,
                                     self._sensor_callback(sensor), reader_qos, raw=True)

    def _sensor_callback(self, sensor):
        """Return the subscription callback of ``sensor``: the reader of its message type."""
        name = sensor.topic
        readers = {JOINT_STATE: lambda data: self._on_joint_state(name, sensor.joint, data),
                   FLUID_PRESSURE: lambda data: self._on_fluid_pressure(name, data),
                   FLOAT64: lambda data: self._on_float64(name, data)}
        return readers[sensor.message]

    def _build_loop(self, built):
        """Build the control loop from the groups' values ``built`` (what they made)."""
        self.loop = loop_from(self.model, self.period, *built,
                              statistics_window=max(1, round(1.0 / self.period)))
        self.controller, self.watch = self.loop.controller, self.loop.watch

    def _new_run(self):
        """Make the monitor of a run of the loop built last, and start the driver's run."""
        self.monitor = LoopMonitor(self.loop, self.get_logger(), self.model, self.clock,
                                   self._driver.silence, self._driver.JUDGES_RATE)
        self._driver.new_run(self.loop, self.monitor)

    def activate(self):
        """Start the loop: it runs once every sensor has been heard from."""
        self._driver.start()
        required = [channel.name for channel in self.watch.channels.values() if channel.required]
        self.get_logger().info(f'waiting for {", ".join(required)}')

    def deactivate(self):
        """Send 0 N once, stop the loop; the next activation starts from the measured state."""
        self._driver.stop()
        self._driver.final_zero()
        self._build_loop([group.build(group.current()) for group in self.groups])
        self._new_run()

    def cleanup(self):
        """Drop the law and the loop; the parameters stay declared, with their values."""
        self.remove_on_set_parameters_callback(self._validate_parameters)
        self.remove_post_set_parameters_callback(self._apply_parameters)

    # Parameters ------------------------------------------------------------------------------

    def _validate_parameters(self, parameters):
        """Accept a change only if the law, gains and reference it gives can be built whole.

        What it builds is kept, and applied as it is once the change is set.
        """
        changes = {parameter.name: parameter.value for parameter in parameters}
        try:
            self._pending = runtime_config(
                self.model, *(group.candidate(changes) for group in self.groups.runtime))
        except InvalidParameterError as error:
            return SetParametersResult(successful=False,
                                       reason=f'{_assignments(parameters)} rejected: {error}')
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters):
        """Swap the validated law, gains and reference in whole, between two control steps."""
        config, self._pending = self._pending, None
        self.controller.configure(*config)
        self.get_logger().info(f'applied {_assignments(parameters)}')
        self._publish_settings([parameter.name for parameter in parameters])
        self.monitor.warn_beyond_physics(config.reference, config.law, self._pressure_range)

    def _publish_settings(self, changed=()):
        """Publish every parameter's value on the latched settings topic (settings.py)."""
        self._settings_publisher.publish(settings_message(
            {name: parameter.value
             for name, parameter in self.get_parameters_by_prefix('').items()},
            self.controller.reference_time, changed))

    # Sensors ---------------------------------------------------------------------------------

    def _on_joint_state(self, name, joint, data):
        if not self.active:
            return
        msg = self._decoded(name, cdr.joint_state, data)
        if msg is None:
            return
        stamp = seconds(msg.stamp_ns)
        try:
            position, velocity = joint_reading(msg, joint)
        except ValueError as error:
            reason = self.loop.reject(name, str(error))
        else:
            reason = self.loop.sample(name, self._driver.receive_time(stamp), stamp, position,
                                      velocity)
        self._took(name, msg.stamp_ns, reason)

    def _on_fluid_pressure(self, name, data):
        if not self.active:
            return
        msg = self._decoded(name, cdr.fluid_pressure, data)
        if msg is None:
            return
        stamp = seconds(msg.stamp_ns)
        self._took(name, msg.stamp_ns, self.loop.sample(
            name, self._driver.receive_time(stamp), stamp, self._gauge(msg.fluid_pressure)))

    def _decoded(self, name, decode, data):
        """Return ``decode(data)``; None after rejecting a sample of ``name`` it cannot decode.

        Such a sample is no message of its type, and belongs to no tick.
        """
        try:
            return decode(data)
        except ValueError as error:
            self._took(name, None, self.loop.reject(name, str(error)))
            return None

    def _took(self, name, stamp_ns, reason):
        """Log an invalid sample (``reason``); tell the driver, which may run a period.

        ``stamp_ns`` [ns] is the tick the sample belongs to, None for a sample of no tick.
        """
        self.monitor.warn_invalid(name, reason)
        self._driver.took(name, stamp_ns, reason)

    def _on_float64(self, name, data):
        if not self.active:
            return
        # Float64 has no header: stamped on receipt (the driver's time of it).
        now = self._driver.receive_time()
        value = self._decoded(name, cdr.float64, data)
        if value is None:
            return
        self.monitor.warn_invalid(name, self.loop.sample(name, now, now, value))

    # Diagnostics and the final command -------------------------------------------------------

    def _publish_diagnostics(self):
        level, message, values = self.monitor.diagnostics()
        if not self.active:
            level, message = OK, controller_reporting.INACTIVE_MESSAGE
        self._diagnostics_publisher.publish(diagnostics_message(
            status_name(self, controller_reporting.TASK), controller_reporting.HARDWARE_ID,
            level, message, values, self.get_clock().now().to_msg()))

    def publish_final_zero(self):
        """Publish 0 N and wait (bounded) until the subscribers acknowledged it."""
        self._driver.final_zero()


def _assignments(parameters):
    """Return ``name = value, ...`` of a parameter change."""
    return ', '.join(f'{parameter.name} = {plain(parameter.value)!r}'
                     for parameter in parameters)


def main(args=None):
    """Run the controller node until SIGINT or SIGTERM; return the exit code."""
    args = sys.argv if args is None else args
    parser = argparse.ArgumentParser(
        prog='controller_node', description=DESCRIPTION, epilog=USAGE,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    add_executor_argument(parser)
    options = parser.parse_args(non_ros_arguments(topics.CONTROLLER_NODE, args)[1:])
    return run_node(topics.CONTROLLER_NODE, ControllerNode, args,
                    lambda node: loop_executor(options.executor, node), _final_zero)


def _final_zero(node, executor):
    """After the spin: the final 0 N, while the context still runs and the node commands."""
    if rclpy.ok() and node.active:
        node.publish_final_zero()


if __name__ == '__main__':
    sys.exit(main())
