"""Node ``hydraulic_plant``: the simulated valve, cylinder and load the controller drives.

    ros2 run hydro_backstepping plant_node --ros-args --params-file config/default.yaml
    ros2 param set /hydraulic_plant command_timeout 0.05
    ros2 topic echo /diagnostics
    ros2 lifecycle set /hydraulic_plant deactivate   # holds 0 N, stands still (docs/nodes.md)

The node builds the true plant (:mod:`hydro_backstepping.sim.plant`), its sensors
(:mod:`hydro_backstepping.sim.sensors`) and the command gate
(:mod:`hydro_backstepping.sim.command_gate`) as a :class:`~.plant_rig.PlantRig`, and the driver
of its ``time_mode`` (:mod:`hydro_backstepping.nodes.time_modes`) advances it:

- ``wall``: every sensor period (``sensor_rate``, on the steady clock) the rig advances one
  period under the gated force command and publishes what the sensors read, stamped with the
  tick's time on its grid of periods.  A late tick advances by the elapsed whole periods and
  counts the periods it missed as overruns, so simulated time keeps up with the steady clock.
- ``lockstep``: the node is the rig's clock (:mod:`hydro_backstepping.sim.lockstep`).  It
  publishes ``/clock`` and samples stamped with simulated time, and advances a control tick
  only once the stamped command that answers it arrived on ``solenoid/force_command_stamped``;
  plain Float64 commands are not taken.  No answer within ``lockstep_timeout`` of wall time: it
  runs free under the watchdog until a controller answers again.  With ``lockstep_duration``
  it stops at that simulated time (a trial's exact length).
"""

import argparse
import sys
from typing import NamedTuple

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType

from hydro_backstepping.core.capability import transducer_range_problem
from hydro_backstepping.nodes import topics
from hydro_backstepping.nodes.diagnostics import diagnostics_message, status_name
from hydro_backstepping.nodes.executors import add_executor_argument, loop_executor, run_node
from hydro_backstepping.nodes.managed import ManagedNode
from hydro_backstepping.nodes.plant_reporting import HARDWARE_ID, TASK, PlantMonitor
from hydro_backstepping.nodes.plant_rig import PlantRig
from hydro_backstepping.nodes.qos import QOS
from hydro_backstepping.nodes.realtime import REALTIME_SPECS, RealtimeSettings
from hydro_backstepping.nodes.ros_parameters import (
    InvalidParameterError,
    ParameterGroup,
    ParameterSpec,
    declare,
    declare_clock_parameters,
    declare_model_parameters,
    non_ros_arguments,
    parameter_errors,
    plain,
    reject_unknown,
)
from hydro_backstepping.nodes.sensor_messages import (
    SENSOR_TOPICS,
    SensorMessages,
    declare_pressure_reference,
    declare_sensor_frames,
)
from hydro_backstepping.nodes.time_modes import drivers
from hydro_backstepping.sim.command_gate import CommandGate
from hydro_backstepping.sim.plant import (
    PistonFriction,
    PlantOptions,
    PlantState,
    PlantTruth,
)
from hydro_backstepping.sim.sensors import SensorOptions
from hydro_backstepping.sim.simulation import simulated_rig

USAGE = 'ros2 run hydro_backstepping plant_node --ros-args --params-file config/default.yaml'

NODE_SPECS = (
    ParameterSpec('diagnostics_rate', 10.0, 'Hz', (0.1, 100.0),
                  'Rate of the diagnostics topic.', True),
    ParameterSpec('command_timeout', 0.02, 's', (1.0e-3, 10.0),
                  'Watchdog: no valid force command for this long gives 0 N.'),
    ParameterSpec('initial_piston_position', 0.15, 'm', (0.0, 10.0),
                  'x at start, at rest with the valve centred; must lie in the stroke.', True),
    ParameterSpec('lockstep_timeout', 10.0, 's', (0.05, 3600.0),
                  'Lockstep: wall time without the awaited command after which the plant runs '
                  'free under the watchdog until a controller answers again.', True),
    ParameterSpec('lockstep_duration', 0.0, 's', (0.0, 1.0e9),
                  'Lockstep: simulated time at which the plant stops advancing (it publishes '
                  'duration x sensor_rate ticks, t = 0 to duration - one period, and holds); '
                  '0 runs until the node is stopped.', True),
    ParameterSpec('lockstep_recorder_window', 0.5, 's', (0.01, 4.0),
                  'Lockstep: how far in simulated time the plant may run ahead of the newest '
                  'tick a recorder confirmed on recorder/confirmed (within the 5 s its '
                  'publishers keep for repairs); it waits for a recorder that lags more.', True),
)
PRESSURE_RANGE = (-1.0e5, 1.0e8)


class PlantGroups(NamedTuple):
    """The plant's parameter groups, in declaration order."""

    plant: ParameterGroup  # PlantOptions
    truth: ParameterGroup  # PlantTruth
    friction: ParameterGroup  # PistonFriction
    sensors: ParameterGroup  # SensorOptions: runtime but the seed
    node: ParameterGroup  # NODE_SPECS: command_timeout runtime


def plant_groups():
    """Return new PlantGroups (a node binds its own)."""
    return PlantGroups(
        ParameterGroup.of(PlantOptions, read_only=True),
        ParameterGroup.of(PlantTruth, 'truth', read_only=True),
        ParameterGroup.of(PistonFriction, 'friction', read_only=True),
        ParameterGroup.of(SensorOptions, read_only=True,
                          runtime=set(SensorOptions.__dataclass_fields__) - {'seed'}),
        ParameterGroup(NODE_SPECS))


def initial_pressure_specs(rest):
    """Parameters of the initial chamber pressures; defaults hold the load at rest."""
    doc = 'at start; the default holds the load at rest (PlantState.at_rest).'
    return (ParameterSpec('initial_piston_pressure', rest.piston_pressure, 'Pa', PRESSURE_RANGE,
                          f'PP {doc}', True),
            ParameterSpec('initial_rod_pressure', rest.rod_pressure, 'Pa', PRESSURE_RANGE,
                          f'PR {doc}', True))


class PlantNode(ManagedNode):
    """Simulated hardware driver: the rig, advanced by the driver of the time mode.

    A managed node (:mod:`~hydro_backstepping.nodes.managed`): configuring builds the plant,
    its sensors and publishers; active, it simulates and publishes; inactive, the simulation
    stands still with the valve force at 0 N, commands are ignored and only the diagnostics
    go on (they say so).

    Raises
    ------
    InvalidParameterError
        When a start-up parameter is out of range, of the wrong type or inconsistent (from
        the constructor with ``autostart``, else from configure, which then fails).
    """

    def __init__(self):
        super().__init__(topics.PLANT_NODE)
        self.realtime = RealtimeSettings.from_values(declare(self, REALTIME_SPECS))
        self._driver = self._rig = None  # built by configure
        if self.autostart:
            self.start()

    def configure(self):
        """Check the parameters, build the rig, its publishers and the time mode's driver."""
        model = declare_model_parameters(self)
        clock = declare_clock_parameters(self)
        pressure_reference = declare_pressure_reference(self)
        self._groups = plant_groups()
        options, truth, friction, sensor_options, settings = (
            group.declare(self) for group in self._groups)
        frames = declare_sensor_frames(self)
        with parameter_errors():
            rest = PlantState.at_rest(truth.apply(model), settings['initial_piston_position'])
        pressures = ParameterGroup(initial_pressure_specs(rest)).declare(self)
        reject_unknown(self)
        with parameter_errors():
            plant, sensors = simulated_rig(
                model, options, sensor_options, rest.piston_position,
                {'piston_pressure': pressures['initial_piston_pressure'],
                 'rod_pressure': pressures['initial_rod_pressure']}, truth, friction)
        self._matched = options.matched
        gate = CommandGate(model.solenoid_force_limit, settings['command_timeout'])
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._monitor = PlantMonitor(self.get_logger(), gate, clock.sensor_period,
                                     self._matched, self._steady.now().nanoseconds)
        driver = drivers(clock.time_mode).plant
        sensor_publishers = tuple(
            self.create_lifecycle_publisher(msg_type, topic.name, driver.SENSOR_QOS)
            for topic, msg_type in SENSOR_TOPICS)
        self._rig = PlantRig(plant, sensors, gate,
                             SensorMessages(sensor_publishers, frames, pressure_reference),
                             self._monitor, self.get_logger())
        self._driver = driver(self, self._rig, clock, settings, sensor_publishers)
        self._diagnostics = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS.name, QOS)
        self.create_timer(1.0 / settings['diagnostics_rate'], self._publish_diagnostics,
                          clock=self._steady)
        self._pending = None  # (SensorOptions, node settings) of the change validated last
        self.add_on_set_parameters_callback(self._validate_change)
        self.add_post_set_parameters_callback(self._apply_change)
        for problem in (model.unholdable_load(rest.piston_position),
                        transducer_range_problem(model, sensor_options.pressure_range_low,
                                                 sensor_options.pressure_range_high)):
            if problem:
                self.get_logger().warning(problem)
        self.get_logger().info(
            f'simulating the {"matched model" if self._matched else "true plant"} at '
            f'{1.0 / clock.sensor_period:g} Hz ({clock.time_mode}) from x = '
            f'{rest.piston_position:g} m; watchdog {1e3 * gate.timeout:g} ms')

    def activate(self):
        """Run the simulation: the time mode's driver ticks."""
        self._driver.start()

    def deactivate(self):
        """Stop the simulation where it is; the valve force is 0 N until activated again."""
        self._driver.pause()
        self._rig.stand_still()

    def cleanup(self):
        """Drop the rig; the parameters stay declared, with their current values."""
        self.remove_on_set_parameters_callback(self._validate_change)
        self.remove_post_set_parameters_callback(self._apply_change)
        self._driver = self._rig = None

    def _publish_diagnostics(self):
        rig = self._rig
        self._diagnostics.publish(diagnostics_message(
            status_name(self, TASK), HARDWARE_ID, *self._monitor.diagnostics(
                self._steady.now().nanoseconds, rig.plant, rig.force, rig.fault,
                self._driver.report(), self.active),
            self.get_clock().now().to_msg()))

    def flush(self):
        """Wait (bounded) until every reader took what the driver needs it to (lockstep).

        A recorder may lag the loop; what it has not acknowledged when the node ends would go
        with the publishers' history.
        """
        if self._driver is not None:
            self._driver.flush()

    def _validate_change(self, parameters):
        """Check a runtime change: the sensors and the watchdog are built whole, and kept."""
        changes = {parameter.name: parameter.value for parameter in parameters}
        if 'use_sim_time' in changes:
            return SetParametersResult(
                successful=False,
                reason='use_sim_time is set at start: time_mode decides the clock (the plant is '
                       'the clock in lockstep); restart the node to change it')
        if self._matched and any(name in self._groups.sensors for name in changes):
            return SetParametersResult(
                successful=False,
                reason='the sensors are ideal in matched mode; restart with matched: false '
                       'to use sensor noise, resolution, bias and range')
        try:
            self._pending = (self._groups.sensors.candidate(changes),
                             self._groups.node.candidate(changes))
        except InvalidParameterError as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _apply_change(self, parameters):
        (sensor_options, settings), self._pending = self._pending, None
        self._rig.gate.timeout = settings['command_timeout']
        if sensor_options != self._rig.sensors.options:
            self._rig.sensors.reconfigure(sensor_options)
        self.get_logger().info('parameters changed: ' + ', '.join(
            f'{parameter.name} = {plain(parameter.value)!r}' for parameter in parameters))


def parse_arguments(argv):
    """Parse the non-ROS command line arguments; exit 0 after printing ``--help``."""
    parser = argparse.ArgumentParser(
        prog='plant_node', usage=USAGE,
        description='Simulated proportional valve, cylinder and load (node hydraulic_plant): '
                    'publishes spool/position, cylinder/position, cylinder/piston_pressure, '
                    'cylinder/rod_pressure, solenoid/current and diagnostics; subscribes '
                    'solenoid/force_command.',
        epilog='Parameters: the shared model section (/**) and the hydraulic_plant section '
               'of config/default.yaml; `ros2 param describe /hydraulic_plant <name>` shows '
               'the unit and allowed range of each.')
    add_executor_argument(parser)
    return parser.parse_args(non_ros_arguments(topics.PLANT_NODE, argv)[1:])


def main(args=None):
    """Run the plant node until SIGINT or SIGTERM; return the exit code (2: bad parameters).

    The tick in progress completes and the node is destroyed before the context shuts down,
    so nothing publishes into a context that is already gone.
    """
    argv = sys.argv if args is None else args
    options = parse_arguments(argv)
    return run_node(topics.PLANT_NODE, PlantNode, argv,
                    lambda node: loop_executor(options.executor, node), _flush)


def _flush(node, executor):
    """After the spin: no more ticks, then every reader takes what was published."""
    executor.remove_node(node)
    node.flush()


if __name__ == '__main__':
    sys.exit(main())
