"""Node ``hydraulic_plant``: the simulated valve, cylinder and load the controller drives.

    ros2 run hydro_backstepping plant_node --ros-args --params-file config/default.yaml
    ros2 param set /hydraulic_plant command_timeout 0.05
    ros2 topic echo /diagnostics
    ros2 lifecycle set /hydraulic_plant deactivate   # holds 0 N, stands still (docs/nodes.md)

``time_mode: wall``: every sensor period (``sensor_rate``, on the steady clock) the node
advances the true plant (:mod:`hydro_backstepping.sim.plant`) by one period under the gated force
command (:mod:`hydro_backstepping.sim.command_gate`) and publishes what the sensors read
(:mod:`hydro_backstepping.sim.sensors`), stamped with the tick's time on its grid of periods.
A late tick advances by the elapsed whole periods and counts the periods it missed as overruns,
so simulated time keeps up with the steady clock.

``time_mode: lockstep``: the node is the rig's clock (:mod:`hydro_backstepping.sim.lockstep`).  It
publishes ``/clock`` and samples stamped with simulated time, and advances a control tick only
once the stamped command that answers it arrived on ``solenoid/force_command_stamped``; plain
Float64 commands are not taken in lockstep.  No answer within ``lockstep_timeout`` of wall
time: it runs free under the watchdog until a controller answers again.  With
``lockstep_duration`` it stops at that simulated time (a trial's exact length).
"""

import argparse
import sys
from typing import NamedTuple

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from std_msgs.msg import Float64

from hydro_backstepping.core.capability import transducer_range_problem
from hydro_backstepping.core.model import ModelDomainError
from hydro_backstepping.nodes import cdr, topics
from hydro_backstepping.nodes.diagnostics import diagnostics_message, status_name
from hydro_backstepping.nodes.executors import (
    add_executor_argument,
    loop_executor,
    run_node,
    wait_for_acks,
)
from hydro_backstepping.nodes.managed import ManagedNode
from hydro_backstepping.nodes.plant_reporting import HARDWARE_ID, TASK, PlantMonitor
from hydro_backstepping.nodes.qos import COMMAND_QOS, LOCKSTEP_QOS, QOS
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
from hydro_backstepping.nodes.time_modes.lockstep_clock import LockstepClock
from hydro_backstepping.nodes.time_modes.tick_grid import TickGrid
from hydro_backstepping.sim.command_gate import CommandGate
from hydro_backstepping.sim.lockstep import Lockstep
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

LOCKSTEP_RESEND = 0.5  # [s] wall time before the samples of an unanswered tick go out again


def initial_pressure_specs(rest):
    """Parameters of the initial chamber pressures; defaults hold the load at rest."""
    doc = 'at start; the default holds the load at rest (PlantState.at_rest).'
    return (ParameterSpec('initial_piston_pressure', rest.piston_pressure, 'Pa', PRESSURE_RANGE,
                          f'PP {doc}', True),
            ParameterSpec('initial_rod_pressure', rest.rod_pressure, 'Pa', PRESSURE_RANGE,
                          f'PR {doc}', True))


class PlantNode(ManagedNode):
    """Simulated hardware driver: physics on a steady-clock timer, sensors, command gate.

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
        self._lockstep = None
        if self.autostart:
            self.start()

    def configure(self):
        """Check the parameters, build the rig and its publishers, subscriptions, timers."""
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
            self._plant, self._sensors = simulated_rig(
                model, options, sensor_options, rest.piston_position,
                {'piston_pressure': pressures['initial_piston_pressure'],
                 'rod_pressure': pressures['initial_rod_pressure']}, truth, friction)
        self._matched = options.matched
        self._gate = CommandGate(model.solenoid_force_limit, settings['command_timeout'])

        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._period = clock.sensor_period
        self._period_ns = round(1e9 * self._period)
        self._fault = None
        self._force = 0.0
        started_ns = self._steady.now().nanoseconds
        self._ticks = 0

        self._create_endpoints(clock, settings, frames, pressure_reference)
        self._monitor = PlantMonitor(self.get_logger(), self._gate, self._lockstep, self._period,
                                     self._matched, started_ns)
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
            f'{1.0 / self._period:g} Hz ({clock.time_mode}) from x = '
            f'{rest.piston_position:g} m; watchdog {1e3 * self._gate.timeout:g} ms')

    def _create_endpoints(self, clock, settings, frames, pressure_reference):
        """Create the sensor and diagnostics publishers and what drives the ticks.

        Wall: the force command's subscription and the tick timer; lockstep: the LockstepClock.
        """
        sensor_qos = LOCKSTEP_QOS if clock.lockstep else QOS
        self._sensor_publishers = tuple(
            self.create_lifecycle_publisher(msg_type, topic.name, sensor_qos)
            for topic, msg_type in SENSOR_TOPICS)
        self._samples = SensorMessages(self._sensor_publishers, frames, pressure_reference)
        self._diagnostics = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS.name, QOS)
        self._lockstep = self._grid = None
        if clock.lockstep:
            self._lockstep = LockstepClock(
                self, Lockstep(self._period_ns, clock.control_every,
                               settings['lockstep_timeout'], LOCKSTEP_RESEND,
                               round(settings['lockstep_duration'] / self._period) or None,
                               max(1, round(settings['lockstep_recorder_window']
                                            / self._period))),
                self._steady, self._period, self._sensor_publishers, self._lockstep_period,
                self._publish_samples, self._receive)
        else:
            self.create_subscription(Float64, topics.FORCE_COMMAND.name, self._on_command,
                                     COMMAND_QOS, raw=True)
            self._tick_timer = self.create_timer(self._period, self._tick, clock=self._steady)
            self._tick_timer.cancel()  # runs while active

    def activate(self):
        """Run the simulation: the wall timer on a new grid, or the lockstep clock."""
        if self._lockstep is not None:
            self._lockstep.resume()
            if not self._lockstep.started:
                self.get_logger().info('lockstep: waiting for a controller at t = 0')
            return
        self._tick_timer.reset()
        # Tick k is due at the grid's origin + k periods, and stamped with that time.
        self._grid = TickGrid.of_timer(self._tick_timer, self._steady, self.get_clock(),
                                       self._period_ns)

    def deactivate(self):
        """Stop the simulation where it is; the valve force is 0 N until activated again."""
        if self._lockstep is not None:
            self._lockstep.pause()
        else:
            self._tick_timer.cancel()
        self._force = 0.0

    def cleanup(self):
        """Drop the rig; the parameters stay declared, with their current values."""
        self.remove_on_set_parameters_callback(self._validate_change)
        self.remove_post_set_parameters_callback(self._apply_change)
        self._lockstep = None

    def _on_command(self, data):
        if not self.active:
            return
        now = self._steady.now().nanoseconds * 1e-9
        try:
            force = cdr.float64(data)
        except ValueError as error:
            self._monitor.malformed(str(error))
            return
        self._receive(force, now)

    def _receive(self, force, now):
        """Hand a command [N] that arrived at ``now`` [s] to the gate; log what it did."""
        self._monitor.received(force, self._gate.receive(force, now))

    # Wall clock ------------------------------------------------------------------------------

    def _tick(self):
        now_ns = self._steady.now().nanoseconds
        periods = self._grid.periods(now_ns)
        if not periods:
            return
        self._ticks += 1
        if not self._advance(now_ns * 1e-9, periods * self._period):
            return
        # The samples are of the state at the tick's time on the grid, and stamped with it, as
        # a driver stamps the instant it sampled: however late the timer fired.
        self._samples.publish(self._sensors.measure(self._plant.state),
                              self._grid.stamp_ns(),
                              self._sensors.options)
        self._monitor.tick_took((self._steady.now().nanoseconds - now_ns) * 1e-9)

    def _advance(self, now, duration):
        """Integrate ``duration`` [s] under the gate's command at ``now`` [s].

        Return False, and from then on the sensor topics stop, after a model fault.
        """
        self._force = self._gate.command(now)
        self._monitor.watchdog()
        if self._fault is not None:
            return False
        try:
            self._plant.advance(self._force, duration)
        except ModelDomainError as error:
            self._fault = str(error)
            self.get_logger().error(f'{self._fault}; sensor topics stop')
            return False
        return True

    def _lockstep_period(self, now):
        """Lockstep: integrate one sensor period at ``now`` [s]; False after a model fault."""
        advanced = self._advance(now, self._period)
        self._ticks += advanced
        return advanced

    def _publish_samples(self, stamp_ns, resend=False):
        """Lockstep: publish the current tick's samples (``resend``: those sent last, again)."""
        if resend:
            self._samples.publish_again()
        else:
            self._samples.publish(self._sensors.measure(self._plant.state), stamp_ns,
                                  self._sensors.options)
    def _publish_diagnostics(self):
        self._diagnostics.publish(diagnostics_message(
            status_name(self, TASK), HARDWARE_ID, *self._monitor.diagnostics(
                self._steady.now().nanoseconds, self._plant, self._force, self._fault,
                self._grid.overruns if self._grid is not None else 0, self._ticks,
                self.active),
            self.get_clock().now().to_msg()))

    def flush(self):
        """Lockstep: wait (bounded) until every reader took the samples published so far.

        A recorder may lag the loop; what it has not acknowledged when the node ends would go
        with the publishers' history.
        """
        if self._lockstep is not None:
            wait_for_acks(self._sensor_publishers)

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
        self._gate.timeout = settings['command_timeout']
        if sensor_options != self._sensors.options:
            self._sensors.reconfigure(sensor_options)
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
