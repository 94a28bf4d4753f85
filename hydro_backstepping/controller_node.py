"""Controller node ``backstepping_controller``: sensors in, solenoid force out, at a fixed rate.

    ros2 run hydro_backstepping controller_node --ros-args --params-file config/default.yaml
    ros2 param set /backstepping_controller backstepping.k2 300.0
    ros2 param set /backstepping_controller law pid
    ros2 param set /backstepping_controller reference.amplitude 0.03

A thin adapter over :class:`~hydro_backstepping.controller.TrackingController`: it keeps the
newest sample of each sensor topic in a :class:`~hydro_backstepping.sensor_watch.SensorWatch`,
and a steady-clock timer runs one control step per period and publishes the force command.
The reference clock starts once every sensor has been heard from.  While a sensor is missing,
stale or invalid the node commands 0 N and says which sensor and why; after a hold longer than
``restart_periods`` the controller restarts from the measured state, after a shorter one it
resumes in place (:mod:`~hydro_backstepping.sensor_watch` says why).

Parameters (``ros2 param describe`` gives unit and range): the shared model (``/**``),
``law``, ``control_rate``, ``stale_periods``, ``backstepping.*``, ``pid.*``, ``reference.*`` and
``estimator.*``.  ``law``, ``backstepping.*``, ``pid.*`` and ``reference.*`` can be changed while
running: a change is validated by building the new gains or reference whole, applied by
swapping it in between two steps, or rejected with the reason.  The model, ``control_rate``,
``stale_periods``, ``restart_periods`` and ``estimator.*`` are read-only.  Only the fields of
the active ``reference.kind`` are checked; the others are checked when the kind changes to
theirs, and arrays that must agree in length (a multisine's) change together in one
``set_parameters_atomically`` request.  Doubles take doubles: ``300.0``, not ``300``.

Published: ``solenoid/force_command`` (Float64, N), ``controller/status`` (Float64MultiArray,
the fields of ``STATUS_FIELDS`` in ``layout.dim[0].label``, only on steps where the law ran) and
``diagnostics``.  Every topic is reliable, keep-last 10 (what loses nothing at 1 kHz here).
"""

import argparse
import math
import signal
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Float64, Float64MultiArray, MultiArrayDimension

from hydro_backstepping import topics
from hydro_backstepping.backstepping import (
    DEFAULT_ALPHA,
    DEFAULT_COUPLING,
    DEFAULT_RATES,
    BacksteppingGains,
)
from hydro_backstepping.controller import FAULT_NAMES, LAWS, ControllerStatus, TrackingController
from hydro_backstepping.estimation import EstimatorOptions
from hydro_backstepping.executors import EXECUTORS, add_executor_argument
from hydro_backstepping.extensions import ExtensionGains
from hydro_backstepping.pid import PidGains
from hydro_backstepping.reference import (
    REFERENCE_KINDS,
    make_reference,
    within_stroke,
    within_valve_speed,
)
from hydro_backstepping.ros_parameters import (
    InvalidParameterError,
    ParameterSpec,
    build,
    declare,
    declare_model_parameters,
    non_ros_arguments,
    reject_unknown,
    specs_from,
    startup_failure,
)
from hydro_backstepping.sensor_watch import RUNNING, WAITING, SensorWatch, sensor_channels
from hydro_backstepping.sensors import Measurement

NODE_NAME = 'backstepping_controller'
DESCRIPTION = ('Backstepping controller node: sensor topics in, solenoid force command out at '
               'a fixed rate.')
USAGE = """\
examples:
  ros2 run hydro_backstepping controller_node --ros-args --params-file config/default.yaml
  ros2 param set /backstepping_controller backstepping.k2 300.0
  ros2 param set /backstepping_controller law pid
"""

# Fields of controller/status: ControllerStatus, then the node's timing of the step [s]:
# period = time since the previous tick, compute_time = from the tick to the command published
# (sensor check, estimator, law), sensor_latency = from the receipt of the newest of the four
# samples used to the command published.
TIMING_FIELDS = ('period', 'compute_time', 'sensor_latency')
STATUS_FIELDS = ControllerStatus._fields + TIMING_FIELDS

# Reliable, keep-last 10, as the plant's sensor topics.  Four topics at 1 kHz between two
# processes here lost nothing at depth 10, reliable or best effort, and 0.4-7 % at depths 1
# and 5 (the reader's history overwritten before the executor took the samples).  A reliable
# writer also serves best-effort readers (the plant's command subscription) and lets the bag
# recorder lose nothing.
QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                 reliability=ReliabilityPolicy.RELIABLE)
DIAGNOSTICS_PERIOD = 0.2  # [s]
FINAL_COMMAND_WAIT = 0.5  # [s] for the subscribers to acknowledge the final 0 N
LOG_THROTTLE = 1.0  # [s] between repeated warnings of one kind

LOOP_SPECS = (
    ParameterSpec('law', LAWS[0], '', None, f'Control law: one of {", ".join(LAWS)}.'),
    ParameterSpec('control_rate', 1000.0, 'Hz', (10.0, 1e4),
                  'Rate of the control loop and the force command.', read_only=True),
    ParameterSpec('stale_periods', 5, '', (1, 1000),
                  'A sensor sample older than this many control periods is stale: the loop '
                  'holds 0 N.', read_only=True),
    ParameterSpec('restart_periods', 200, '', (0, 1000000),
                  'A hold longer than this many control periods ends in a controller restart '
                  '(reference clock from zero, estimator from the measurement); a shorter one '
                  'resumes in place.', read_only=True),
)



def backstepping_specs(load_mass):
    """Parameters of the weighted law: rates, k1 as a damping and the coupling rates."""
    rate = (1e-3, 1e5)
    coupling = (1.0, 1e5)
    return (
        ParameterSpec('backstepping.alpha', DEFAULT_ALPHA, '1/s', rate,
                      'alpha of (29): r = e-dot + alpha e.'),
        ParameterSpec('backstepping.k1', DEFAULT_RATES[0] * load_mass, 'N*s/m', (1e-3, 1e9),
                      'k1 of (35): the filtered error r decays at k1 / mL.'),
        ParameterSpec('backstepping.k2', DEFAULT_RATES[1], '1/s', rate,
                      'k2 of (39): rate of the force error eta_f.'),
        ParameterSpec('backstepping.k3', DEFAULT_RATES[2], '1/s', rate,
                      'k3 of (51): rate of the spool-function error eta_z.'),
        ParameterSpec('backstepping.k4', DEFAULT_RATES[3], '1/s', rate,
                      'k4 of (56): rate of the spool-velocity error eta_1.'),
        ParameterSpec('backstepping.coupling_force', DEFAULT_COUPLING[0], 'rad/s', coupling,
                      'w1: weight c_f = 1 / (mL w1^2) of eta_f in V (weighted law only).'),
        ParameterSpec('backstepping.coupling_spool', DEFAULT_COUPLING[1], 'rad/s', coupling,
                      'w2: weight c_z = c_f / w2^2 of eta_z in V (weighted law only).'),
        ParameterSpec('backstepping.coupling_velocity', DEFAULT_COUPLING[2], 'rad/s', coupling,
                      'w3: weight c_1 = c_z (beta_e zeta0)^2 / w3^2 of eta_1 in V '
                      '(weighted law only).'),
    )


# Unit and meaning of every reference field, by the kinds that use it.
REFERENCE_FIELDS = {
    'amplitude': ('m', 'sine: half the peak-to-peak motion, >= 0.'),
    'frequency': ('Hz', 'sine: frequency, > 0.'),
    'offset': ('m', 'sine, multisine: centre of the motion.'),
    'phase': ('rad', 'sine: phase at t = 0.'),
    'ramp_time': ('s', 'sine, multisine: duration of the amplitude ramp-in, >= 0.'),
    'amplitudes': ('m', 'multisine: amplitude of each component, each >= 0.'),
    'frequencies': ('Hz', 'multisine: frequency of each component, each > 0.'),
    'phases': ('rad', 'multisine: phase of each component, as many as amplitudes.'),
    'waypoints': ('m', 'point_to_point: positions passed through, at least two.'),
    'move_time': ('s', 'point_to_point: duration of each move, > 0.'),
    'dwell_time': ('s', 'point_to_point: hold at each waypoint before the next move, >= 0.'),
    'position': ('m', 'hold: the constant position.'),
}


def _reference_fields(kind):
    """Names of the parameters of one reference kind (the dataclass fields)."""
    return [name for name in REFERENCE_KINDS[kind].__dataclass_fields__
            if not name.startswith('_')]


def reference_specs():
    """``reference.kind`` and every field of every kind, defaults from the default objects."""
    specs = [ParameterSpec('reference.kind', 'sine', '', None,
                           f'Reference x_d(t): one of {", ".join(REFERENCE_KINDS)}.')]
    declared = set()
    for kind, cls in REFERENCE_KINDS.items():
        default = cls()
        for name in _reference_fields(kind):
            if name not in declared:
                declared.add(name)
                value = getattr(default, name)
                unit, doc = REFERENCE_FIELDS[name]
                value = [float(v) for v in value] if isinstance(value, tuple) else float(value)
                specs.append(ParameterSpec(f'reference.{name}', value, unit, None, doc))
    return tuple(specs)


def _prefixed(prefix, specs):
    return tuple(spec._replace(name=f'{prefix}.{spec.name}') for spec in specs)


def _section(values, prefix):
    """Return ``{field: value}`` of the parameters named ``<prefix>.<field>``."""
    start = len(prefix) + 1
    return {name[start:]: value for name, value in values.items() if name.startswith(prefix + '.')}


class ControllerNode(Node):
    """Sensor topics in, ``solenoid/force_command`` out at ``control_rate`` on a steady clock."""

    def __init__(self):
        super().__init__(NODE_NAME)
        self.model = declare_model_parameters(self)
        loop = declare(self, LOOP_SPECS)
        self.period = 1.0 / loop['control_rate']
        self._runtime_specs = (backstepping_specs(self.model.load_mass)
                               + _prefixed('pid', specs_from(PidGains)) + reference_specs()
                               + _prefixed('extension', specs_from(ExtensionGains)))
        values = dict(loop, **declare(self, self._runtime_specs))
        estimator = build(EstimatorOptions, _section(
            declare(self, _prefixed('estimator', specs_from(EstimatorOptions, read_only=True))),
            'estimator'))
        reject_unknown(self)
        law, backstepping_gains, pid_gains, reference, extension = self._runtime_config(values)
        self.controller = TrackingController(self.model, law, backstepping_gains, pid_gains,
                                             reference, estimator, self.period, extension)
        stale_limit = loop['stale_periods'] * self.period
        self.watch = SensorWatch(sensor_channels(self.model), stale_limit,
                                 loop['restart_periods'] * self.period)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)

        self._command_publisher = self.create_publisher(Float64, topics.FORCE_COMMAND.name, QOS)
        self._status_publisher = self.create_publisher(
            Float64MultiArray, topics.CONTROLLER_STATUS.name, QOS)
        self._diagnostics_publisher = self.create_publisher(
            DiagnosticArray, topics.DIAGNOSTICS.name, QOS)
        self._command = Float64()
        self._status = Float64MultiArray()
        self._status.layout.dim = [MultiArrayDimension(
            label=','.join(STATUS_FIELDS), size=len(STATUS_FIELDS), stride=len(STATUS_FIELDS))]
        for topic, joint in ((topics.SPOOL_POSITION, 'spool'),
                             (topics.CYLINDER_POSITION, 'cylinder')):
            self.create_subscription(
                JointState, topic.name,
                lambda msg, name=topic.name, joint=joint: self._on_joint_state(name, joint, msg),
                QOS)
        for topic in (topics.PISTON_PRESSURE, topics.ROD_PRESSURE):
            self.create_subscription(
                FluidPressure, topic.name,
                lambda msg, name=topic.name: self._on_fluid_pressure(name, msg), QOS)
        self.create_subscription(Float64, topics.SOLENOID_CURRENT.name, self._on_current, QOS)

        # Loop statistics: compute times of the last second, counters since the start.
        self._compute_times = np.zeros(max(1, round(loop['control_rate'])))
        self._steps = 0
        self._ticks = 0
        self._late_periods = 0
        self._restarts = 0
        self._non_finite_outputs = 0
        self._fault_counts = dict.fromkeys(FAULT_NAMES, 0)
        self._last_fault = 0
        self._faults_reported = 0  # fault steps counted by the previous diagnostics
        self._problems = ()
        self._logged = {}  # log key -> steady time of its last message [s]
        self._diagnostics_window = (time.monotonic(), 0)
        self._last_tick = None
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(self.period, self._control_step, clock=steady)
        self.create_timer(DIAGNOSTICS_PERIOD, self._publish_diagnostics, clock=steady)
        required = [channel.name for channel in self.watch.channels.values() if channel.required]
        self._warn_beyond_physics(reference)
        self.get_logger().info(
            f'{self.controller.law} law at {loop["control_rate"]:g} Hz, stale after '
            f'{1e3 * stale_limit:g} ms; waiting for {", ".join(required)}')

    # Parameters ------------------------------------------------------------------------------

    def _runtime_config(self, values):
        """Build law, gains and reference from parameter values; InvalidParameterError if bad."""
        law = values['law']
        if law not in LAWS:
            raise InvalidParameterError(f'law {law!r} is unknown; valid laws are: '
                                        f'{", ".join(LAWS)}')
        try:
            backstepping_gains = BacksteppingGains.from_parameters(
                self.model, **_section(values, 'backstepping'))
        except ValueError as error:
            raise InvalidParameterError(f'backstepping: {error}') from None
        pid_gains = build(PidGains, _section(values, 'pid'))
        reference = self._reference(values)
        extension = build(ExtensionGains, _section(values, 'extension'))
        return law, backstepping_gains, pid_gains, reference, extension

    def _reference(self, values):
        kind = values['reference.kind']
        if kind not in REFERENCE_KINDS:
            raise InvalidParameterError(f'reference.kind {kind!r} is unknown; valid kinds are: '
                                        f'{", ".join(REFERENCE_KINDS)}')
        fields = {name: values[f'reference.{name}'] for name in _reference_fields(kind)}
        fields = {name: tuple(value) if not isinstance(value, float) else value
                  for name, value in fields.items()}
        try:
            reference = make_reference(kind, **fields)
        except ValueError as error:
            raise InvalidParameterError(f'reference: {error}') from None
        check = within_stroke(reference, self.model)
        if not check:
            raise InvalidParameterError(f'reference: {check.reason}')
        return reference

    def _current_values(self):
        names = ['law'] + [spec.name for spec in self._runtime_specs]
        return {name: self.get_parameter(name).value for name in names}

    def _validate_parameters(self, parameters):
        """Accept a change only if the law, gains and reference it gives can be built whole."""
        values = self._current_values()
        values.update((parameter.name, parameter.value) for parameter in parameters)
        changed = ', '.join(f'{parameter.name} = {parameter.value!r}'
                            for parameter in parameters)
        try:
            self._runtime_config(values)
        except InvalidParameterError as error:
            return SetParametersResult(successful=False, reason=f'{changed} rejected: {error}')
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters):
        """Swap the validated law, gains and reference in whole, between two control steps."""
        law, backstepping_gains, pid_gains, reference, extension = self._runtime_config(
            self._current_values())
        self.controller.configure(law, backstepping_gains, pid_gains, reference, extension)
        self.get_logger().info('applied ' + ', '.join(
            f'{parameter.name} = {parameter.value!r}' for parameter in parameters))
        self._warn_beyond_physics(reference)

    def _warn_beyond_physics(self, reference):
        """Warn of a load the cylinder cannot hold or a reference the valve cannot follow.

        Neither is refused: the trial then shows the physics at its limits, which the status
        (conditions (27), (59), the force limit) and the report flag.
        """
        load = next(filter(None, map(self.model.unholdable_load, reference.position_range())),
                    '')
        speed = within_valve_speed(reference, self.model)
        for problem in (load, '' if speed else speed.reason):
            if problem:
                self.get_logger().warning(problem)

    # Sensors ---------------------------------------------------------------------------------

    def _log_due(self, key):
        """Whether a message of kind ``key`` may be logged now: once per LOG_THROTTLE.

        rclpy's own ``throttle_duration_sec`` costs about 0.2 ms a call, too much at 1 kHz.
        """
        now = time.monotonic()
        if now - self._logged.get(key, -math.inf) < LOG_THROTTLE:
            return False
        self._logged[key] = now
        return True

    def _warn_invalid(self, name, reason):
        if reason is not None and self._log_due(name):
            self.get_logger().warning(f'{name}: invalid sample: {reason}')

    def _on_joint_state(self, name, joint, msg):
        receive_time = time.monotonic()
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        if joint not in msg.name:
            self._warn_invalid(name, self.watch.reject(
                name, f'no joint {joint!r} in the message (joints: {list(msg.name)})'))
            return
        index = msg.name.index(joint)
        if index >= len(msg.position):
            self._warn_invalid(name, self.watch.reject(name, f'joint {joint!r} has no position'))
            return
        velocity = msg.velocity[index] if index < len(msg.velocity) else None
        self._warn_invalid(name, self.watch.update(name, receive_time, stamp,
                                                   msg.position[index], velocity))

    def _on_fluid_pressure(self, name, msg):
        receive_time = time.monotonic()
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        self._warn_invalid(name, self.watch.update(name, receive_time, stamp,
                                                   msg.fluid_pressure))

    def _on_current(self, msg):
        receive_time = time.monotonic()  # Float64 has no header: stamped on receipt
        name = topics.SOLENOID_CURRENT.name
        self._warn_invalid(name, self.watch.update(name, receive_time, receive_time, msg.data))

    # Control loop ----------------------------------------------------------------------------

    def _control_step(self):
        """Run one period: the law when every sensor is usable, else hold 0 N."""
        now = time.monotonic()
        period = self.period if self._last_tick is None else now - self._last_tick
        self._last_tick = now
        self._ticks += 1
        if period > 1.5 * self.period:
            self._late_periods += 1
        verdict = self.watch.poll(now)
        self._problems = verdict.problems
        if verdict.state != RUNNING:
            self.controller.hold()
            self.publish_command(0.0)
            self._warn_hold(verdict)
            return
        if verdict.restart:
            self.controller.restart()
            self._restarts += 1
        if verdict.changed:
            self.get_logger().info(
                'all sensors usable: running' + (', controller restarted from the measured '
                                                 'state' if verdict.restart else ''))
        watch = self.watch
        x = watch.usable(topics.CYLINDER_POSITION.name, now)
        z = watch.usable(topics.SPOOL_POSITION.name, now)
        piston_pressure = watch.usable(topics.PISTON_PRESSURE.name, now)
        rod_pressure = watch.usable(topics.ROD_PRESSURE.name, now)
        current = watch.usable(topics.SOLENOID_CURRENT.name, now)
        measurement = Measurement(
            piston_position=x.value, spool_position=z.value,
            piston_pressure=piston_pressure.value, rod_pressure=rod_pressure.value,
            coil_current=None if current is None else current.value,  # not used by the law
            piston_velocity=x.velocity, spool_velocity=z.velocity)
        status = self.controller.step(now, measurement)
        self.publish_command(status.force)
        published = time.monotonic()
        compute_time = published - now
        newest = max(x.receive_time, z.receive_time, piston_pressure.receive_time,
                     rod_pressure.receive_time)
        self._compute_times[self._steps % len(self._compute_times)] = compute_time
        self._steps += 1
        fault = int(status.fault)
        self._fault_counts[fault] += 1
        if fault:
            self._last_fault = fault
            if self._log_due('fault'):
                self.get_logger().warning(f'law fault: {FAULT_NAMES[fault]} '
                                          f'({self._fault_counts[fault]} steps so far)')
        values = [*status, period, compute_time, published - newest]
        for index, value in enumerate(values):
            if not math.isfinite(value):
                values[index] = 0.0
                self._non_finite_outputs += 1
        self._status.data = values
        self._status_publisher.publish(self._status)

    def publish_command(self, force):
        """Publish the solenoid force command [N]; a non-finite force is sent as 0 N."""
        if not math.isfinite(force):
            force = 0.0
            self._non_finite_outputs += 1
        self._command.data = force
        self._command_publisher.publish(self._command)

    def publish_final_zero(self):
        """Publish 0 N and wait (bounded) until the subscribers acknowledged it.

        Destroying the publisher right after publishing can drop the sample: the plant would
        then hold the last force until its watchdog, instead of 0 N at once.
        """
        self.publish_command(0.0)
        self._command_publisher.wait_for_all_acked(Duration(seconds=FINAL_COMMAND_WAIT))

    def _warn_hold(self, verdict):
        what = '; '.join(f'{name} {reason}' for name, reason in verdict.problems)
        if verdict.state == WAITING:
            if self._log_due('waiting'):
                self.get_logger().info(f'waiting for sensors, commanding 0 N: {what}')
        elif verdict.changed:
            self._logged['holding'] = time.monotonic()
            self.get_logger().warning(f'holding at 0 N: {what}')
        elif self._log_due('holding'):
            self.get_logger().warning(f'still holding at 0 N: {what}')

    # Diagnostics -----------------------------------------------------------------------------

    def state_text(self):
        """Return the loop state in a few words.

        ``running``, ``waiting for sensors: <sensors>`` or ``holding: stale <sensor>`` (or
        ``invalid <sensor>``).
        """
        state = self.watch.state
        if state == RUNNING:
            return 'running'
        if state == WAITING:
            return 'waiting for sensors: ' + ', '.join(name for name, _ in self._problems)
        return 'holding: ' + ', '.join(f'{reason.split(":")[0]} {name}'
                                       for name, reason in self._problems)

    def _publish_diagnostics(self):
        now = time.monotonic()
        start, ticks = self._diagnostics_window
        self._diagnostics_window = (now, self._ticks)
        recent = self._compute_times[:min(self._steps, len(self._compute_times))]
        p50, p99 = np.percentile(recent, (50, 99)) if len(recent) else (0.0, 0.0)
        watch = self.watch
        values = {
            'state': watch.state,
            'law': self.controller.law,
            'control_rate': 1.0 / self.period,
            'achieved_rate': (self._ticks - ticks) / (now - start),
            'compute_time_p50': p50,
            'compute_time_p99': p99,
            'steps': self._steps,
            'late_periods': self._late_periods,
            'holds': watch.hold_events,
            'restarts': self._restarts,
            'non_finite_outputs': self._non_finite_outputs,
            'problems': '; '.join(f'{name} {reason}' for name, reason in self._problems),
        }
        values.update((f'stale_events.{name}', count)
                      for name, count in watch.stale_events.items())
        values.update((f'invalid_samples.{name}', count)
                      for name, count in watch.invalid_samples.items())
        values.update((f'faults.{code}', count) for code, count in self._fault_counts.items()
                      if code)
        values['last_fault'] = FAULT_NAMES[self._last_fault]
        faults = self._steps - self._fault_counts[0]
        # WARN while holding, waiting, or when the law faulted since the previous message.
        level = DiagnosticStatus.OK if watch.state == RUNNING and faults == \
            self._faults_reported else DiagnosticStatus.WARN
        self._faults_reported = faults
        status = DiagnosticStatus(
            level=level, name=NODE_NAME, message=self.state_text(),
            hardware_id='hydro_backstepping',
            values=[KeyValue(key=key, value=f'{value:.6g}' if isinstance(value, float)
                             else str(value)) for key, value in values.items()])
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics_publisher.publish(array)


def main(args=None):
    """Run the controller node until SIGINT or SIGTERM; return the exit code."""
    args = sys.argv if args is None else args
    parser = argparse.ArgumentParser(
        prog='controller_node', description=DESCRIPTION, epilog=USAGE,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    add_executor_argument(parser)
    options = parser.parse_args(non_ros_arguments(NODE_NAME, args)[1:])
    # Own signal handlers: rclpy's would shut the context down before the final 0 N is sent.
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for signal_number in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signal_number, lambda *_: stop.set())
    node = None
    try:
        node = ControllerNode()
        executor = EXECUTORS[options.executor]()
        executor.add_node(node)
        while rclpy.ok() and not stop.is_set():
            executor.spin_once(timeout_sec=0.1)
    except InvalidParameterError as error:
        return startup_failure(NODE_NAME, error)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            if rclpy.ok():
                node.publish_final_zero()
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
