"""Controller node ``backstepping_controller``: sensors in, solenoid force out, at a fixed rate.

    ros2 run hydro_backstepping controller_node --ros-args --params-file config/default.yaml
    ros2 param set /backstepping_controller backstepping.k2 300.0
    ros2 param set /backstepping_controller law pid
    ros2 param set /backstepping_controller reference.amplitude 0.03

A thin adapter over :class:`~hydro_backstepping.core.controller.TrackingController`: it keeps the
newest sample of each sensor topic in a :class:`~hydro_backstepping.core.sensor_watch.SensorWatch`,
and a steady-clock timer runs one control step per period and publishes the force command.
The reference clock starts once every sensor has been heard from.  Late (stale) samples keep
the last command for up to ``coast_limit``; a longer silence, or a missing or invalid sample,
commands 0 N, and the node says which sensor and why.  After a hold longer than
``restart_periods`` the controller restarts from the measured state on the running reference,
after a shorter one it resumes in place (:mod:`~hydro_backstepping.core.control_loop`).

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
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Float64, Float64MultiArray, String

from hydro_backstepping.core.control_loop import (
    COIL_CURRENT,
    STATUS_FIELDS,
    ControlLoop,
    OverrunWatch,
    seconds,
)
from hydro_backstepping.core.controller import FAULT_NAMES, TrackingController
from hydro_backstepping.core.estimation import EstimatorOptions
from hydro_backstepping.core.reference import within_valve_speed
from hydro_backstepping.core.sensor_watch import RUNNING, WAITING
from hydro_backstepping.nodes import topics
from hydro_backstepping.nodes.controller_parameters import (
    LOOP_SPECS,
    estimator_specs,
    loop_settings,
    runtime_config,
    runtime_specs,
    subsection,
)
from hydro_backstepping.nodes.diagnostics import OK, WARN, diagnostics_message
from hydro_backstepping.nodes.executors import (
    add_executor_argument,
    loop_executor,
    run_node,
    wait_for_acks,
)
from hydro_backstepping.nodes.lockstep_answers import LOCKSTEP_POLL, LockstepAnswers
from hydro_backstepping.nodes.realtime import REALTIME_SPECS, RealtimeSettings
from hydro_backstepping.nodes.ros_parameters import (
    InvalidParameterError,
    build,
    declare,
    declare_clock_parameters,
    declare_model_parameters,
    non_ros_arguments,
    reject_unknown,
)
from hydro_backstepping.nodes.settings import SETTINGS_QOS, settings_message
from hydro_backstepping.nodes.status import status_message
from hydro_backstepping.nodes.throttle import LogThrottle

NODE_NAME = 'backstepping_controller'
DESCRIPTION = ('Backstepping controller node: sensor topics in, solenoid force command out at '
               'a fixed rate.')
USAGE = """\
examples:
  ros2 run hydro_backstepping controller_node --ros-args --params-file config/default.yaml
  ros2 param set /backstepping_controller backstepping.k2 300.0
  ros2 param set /backstepping_controller law pid
"""

# Reliable, keep-last 10, as the plant's sensor topics.  Four topics at 1 kHz between two
# processes here lost nothing at depth 10, reliable or best effort, and 0.4-7 % at depths 1
# and 5 (the reader's history overwritten before the executor took the samples).  A reliable
# writer also serves best-effort readers (the plant's command subscription) and lets the bag
# recorder lose nothing.
QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                 reliability=ReliabilityPolicy.RELIABLE)
# Lockstep: the plant waits for every command, so no sample is ever dropped for a newer one.
# The writers keep 5 s of simulated time at 1 kHz, durable, as the plant's (a recorder that fell
# behind or matched late gets everything); the readers take what comes from when they match.
LOCKSTEP_QOS = QoSProfile(depth=5000, history=HistoryPolicy.KEEP_LAST,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
LOCKSTEP_READER_QOS = QoSProfile(depth=100, history=HistoryPolicy.KEEP_LAST,
                                 reliability=ReliabilityPolicy.RELIABLE)
PLANT_SILENCE = 2.0  # [s] lockstep: no sample for this long is reported on diagnostics
START_ERROR = 5e-3  # [m] a larger tracking error at the reference's start is warned of
DIAGNOSTICS_PERIOD = 0.2  # [s]
FINAL_COMMAND_WAIT = 0.5  # [s] for the subscribers to acknowledge the final 0 N
OVERRUN_THROTTLE = 10.0  # [s] between repeated warnings that the machine does not hold the rate

class ControllerNode(Node):
    """Sensor topics in, ``solenoid/force_command`` out once per control period.

    In ``wall`` mode a steady-clock timer runs the period; in ``lockstep`` the complete set of
    samples of a control tick does (each stamped with the tick's simulated time), and the
    command also goes out stamped with that tick on ``solenoid/force_command_stamped``.
    """

    def __init__(self):
        super().__init__(NODE_NAME)
        self.model = declare_model_parameters(self)
        self.clock = declare_clock_parameters(self)
        loop = declare(self, LOOP_SPECS)
        self.realtime = RealtimeSettings.from_values(declare(self, REALTIME_SPECS))
        self.period = self.clock.control_period
        self._runtime_specs = runtime_specs(self.model)
        values = dict(loop, **declare(self, self._runtime_specs))
        estimator = build(EstimatorOptions, subsection(declare(self, estimator_specs()),
                                                     'estimator'))
        reject_unknown(self)
        law, backstepping_gains, pid_gains, reference, extension = runtime_config(self.model,
                                                                                   values)
        controller = TrackingController(self.model, law, backstepping_gains, pid_gains,
                                        reference, estimator, self.period, extension)
        self.loop = ControlLoop.around(controller, **loop_settings(loop),
                                       statistics_window=max(1, round(1.0 / self.period)))
        self.controller, self.watch = controller, self.loop.watch
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)

        # Subscriptions first: a plant in lockstep starts once it sees the command publisher,
        # and by then it has seen these readers too.
        lockstep = self.clock.lockstep
        for topic, joint in ((topics.SPOOL_POSITION, 'spool'),
                             (topics.CYLINDER_POSITION, 'cylinder')):
            self.create_subscription(
                JointState, topic.name,
                lambda msg, name=topic.name, joint=joint: self._on_joint_state(name, joint, msg),
                LOCKSTEP_READER_QOS if lockstep else QOS)
        for topic in (topics.PISTON_PRESSURE, topics.ROD_PRESSURE):
            self.create_subscription(
                FluidPressure, topic.name,
                lambda msg, name=topic.name: self._on_fluid_pressure(name, msg),
                LOCKSTEP_READER_QOS if lockstep else QOS)
        self.create_subscription(Float64, topics.SOLENOID_CURRENT.name, self._on_current,
                                 LOCKSTEP_READER_QOS if lockstep else QOS)
        qos = LOCKSTEP_QOS if lockstep else QOS
        self._command_publisher = self.create_publisher(Float64, topics.FORCE_COMMAND.name, qos)
        self._status_publisher = self.create_publisher(
            Float64MultiArray, topics.CONTROLLER_STATUS.name, qos)
        self._diagnostics_publisher = self.create_publisher(
            DiagnosticArray, topics.DIAGNOSTICS.name, QOS)
        self._settings_publisher = self.create_publisher(
            String, topics.CONTROLLER_SETTINGS.name, SETTINGS_QOS)
        self._command = Float64()
        self._status = status_message()
        self._stamped_publisher = None
        if lockstep:
            self._stamped_publisher = self.create_publisher(
                JointState, topics.FORCE_COMMAND_STAMPED.name, LOCKSTEP_QOS)
            self._stamped = JointState(name=['spool'], effort=[0.0])
            self._handshake = LockstepAnswers(
                self, round(1e9 * self.period), self.control_step,
                lambda: self._stamped_publisher.publish(self._stamped),
                (self._stamped_publisher, self._command_publisher, self._status_publisher))

        self._problems = ()
        self._coasting = False  # the latest period kept the last command (late samples)
        self._overrun = None if lockstep else OverrunWatch(self.period)
        self._overload = ''  # the overrun message while the loop does not hold its rate
        self._faults_reported = 0  # fault steps counted by the previous diagnostics
        self._log_due = LogThrottle()
        self._diagnostics_window = (None, 0)  # (loop time, ticks) of the previous diagnostics
        self._last_now = None  # loop time of the latest period [s]
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        if lockstep:
            self.create_timer(LOCKSTEP_POLL, self._handshake.poll, clock=steady)
        else:
            self.create_timer(self.period, self._wall_step, clock=steady)
        self.create_timer(DIAGNOSTICS_PERIOD, self._publish_diagnostics, clock=steady)
        required = [channel.name for channel in self.watch.channels.values() if channel.required]
        self._publish_settings()
        self._warn_beyond_physics(reference)
        self.get_logger().info(
            f'{self.controller.law} law at {1.0 / self.period:g} Hz ({self.clock.time_mode}), '
            f'stale after {1e3 * self.watch.stale_limit:g} ms, last command kept for '
            f'{1e3 * self.loop.coast_limit:g} ms; waiting for {", ".join(required)}')

    # Parameters ------------------------------------------------------------------------------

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
            runtime_config(self.model, values)
        except InvalidParameterError as error:
            return SetParametersResult(successful=False, reason=f'{changed} rejected: {error}')
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters):
        """Swap the validated law, gains and reference in whole, between two control steps."""
        law, backstepping_gains, pid_gains, reference, extension = runtime_config(self.model,
            self._current_values())
        self.controller.configure(law, backstepping_gains, pid_gains, reference, extension)
        self.get_logger().info('applied ' + ', '.join(
            f'{parameter.name} = {parameter.value!r}' for parameter in parameters))
        self._publish_settings([parameter.name for parameter in parameters])
        self._warn_beyond_physics(reference)

    def _publish_settings(self, changed=()):
        """Publish every parameter's value on the latched settings topic (settings.py)."""
        now = self._last_now
        self._settings_publisher.publish(settings_message(
            {name: parameter.value
             for name, parameter in self.get_parameters_by_prefix('').items()},
            0.0 if now is None else self.controller.reference_time(now), changed))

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

    def _warn_invalid(self, name, reason):
        if reason is not None and self._log_due(name):
            self.get_logger().warning(f'{name}: invalid sample: {reason}')

    def _receipt(self, stamp):
        """Receive time of a sample [s]: its stamp in lockstep, this steady clock in wall."""
        return stamp if self._stamped_publisher is not None else time.monotonic()

    def _on_joint_state(self, name, joint, msg):
        stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        stamp = seconds(stamp_ns)
        if joint not in msg.name:
            reason = self.loop.reject(
                name, f'no joint {joint!r} in the message (joints: {list(msg.name)})')
        else:
            index = msg.name.index(joint)
            if index >= len(msg.position):
                reason = self.loop.reject(name, f'joint {joint!r} has no position')
            else:
                velocity = msg.velocity[index] if index < len(msg.velocity) else None
                reason = self.loop.sample(name, self._receipt(stamp), stamp,
                                          msg.position[index], velocity)
        self._warn_invalid(name, reason)
        if self._stamped_publisher is not None:
            self._handshake.received(name, stamp_ns)

    def _on_fluid_pressure(self, name, msg):
        stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        stamp = seconds(stamp_ns)
        self._warn_invalid(name, self.loop.sample(name, self._receipt(stamp), stamp,
                                                  msg.fluid_pressure))
        if self._stamped_publisher is not None:
            self._handshake.received(name, stamp_ns)

    def _on_current(self, msg):
        # Float64 has no header: stamped on receipt, in lockstep at the newest tick seen.
        now = time.monotonic() if self._stamped_publisher is None else self._handshake.newest
        self._warn_invalid(COIL_CURRENT, self.loop.sample(COIL_CURRENT, now, now, msg.data))

    # Control loop ----------------------------------------------------------------------------

    def _wall_step(self):
        self.control_step(time.monotonic())

    def control_step(self, now, stamp=None):
        """Run the period that starts at ``now`` [s]; in lockstep ``stamp`` is its tick [ns]."""
        self._last_now = now
        output = self.loop.step(now)
        verdict = output.verdict
        self._problems = verdict.problems
        coasted, self._coasting = self._coasting, self.loop.coasting(verdict)
        self.publish_command(output.force, stamp)
        if output.status is None:
            self._warn_hold(verdict, coasted)
            return
        if verdict.changed and self._log_due('running'):
            self.get_logger().info(
                'all sensors usable: running' + (', controller restarted from the measured '
                                                 'state' if verdict.restart else ''))
        fault = self.loop.last_fault if int(output.status[STATUS_FIELDS.index('fault')]) else 0
        if fault and self._log_due('fault'):
            self.get_logger().warning(f'law fault: {FAULT_NAMES[fault]} '
                                      f'({self.loop.fault_counts[fault]} steps so far)')
        if output.status[0] == 0.0:  # the reference clock starts
            self._warn_start_error(output.status)
        self._status.data = output.status
        self._status_publisher.publish(self._status)

    def _warn_start_error(self, status):
        """Warn when the piston starts far from x_d(0): the law's first move is then violent."""
        error = status[STATUS_FIELDS.index('tracking_error')]
        if abs(error) > START_ERROR:
            self.get_logger().warning(
                f'the piston starts {1e3 * abs(error):.1f} mm from the reference start x_d(0) = '
                f'{status[STATUS_FIELDS.index("reference_position")]:.4g} m: the law closes that '
                f'gap at up to the force limit, with a large transient; start the plant there '
                f'(initial_piston_position) or move the reference (reference.offset)')

    def publish_command(self, force, stamp=None):
        """Publish the solenoid force command [N] (non-finite: 0 N); stamped in lockstep."""
        force = self.loop.finite(force)
        self._command.data = force
        self._command_publisher.publish(self._command)
        if stamp is not None:
            self._stamped.header.stamp.sec, self._stamped.header.stamp.nanosec = divmod(
                stamp, 1_000_000_000)
            self._stamped.effort[0] = force
            self._stamped_publisher.publish(self._stamped)

    def publish_final_zero(self):
        """Publish 0 N and wait (bounded) until the subscribers acknowledged it.

        Destroying the publisher right after publishing can drop the sample: the plant would
        then hold the last force until its watchdog, instead of 0 N at once.  In lockstep the
        plant takes stamped commands only, so it runs on without this controller once its
        lockstep timeout has passed.
        """
        self.publish_command(0.0)
        self._command_publisher.wait_for_all_acked(Duration(seconds=FINAL_COMMAND_WAIT))
        if self._stamped_publisher is not None:
            # Lockstep: a recorder may lag this node; what it has not acknowledged yet would
            # go with the publishers' history.
            wait_for_acks((self._status_publisher, self._command_publisher))

    def _warn_hold(self, verdict, coasted):
        """Log a period without the law, throttled; ``coasted``: the previous period coasted."""
        what = '; '.join(f'{name} {reason}' for name, reason in verdict.problems)
        if verdict.state == WAITING:
            if self._log_due('waiting'):
                self.get_logger().info(f'waiting for sensors, commanding 0 N: {what}')
        elif self._coasting:
            if self._log_due('coasting'):
                self.get_logger().warning(f'sensors late, keeping the last command for up to '
                                          f'{1e3 * self.loop.coast_limit:g} ms: {what}')
        elif verdict.changed or coasted:
            if self._log_due('holding'):
                self.get_logger().warning(f'holding at 0 N: {what}')
        elif self._log_due('holding'):
            self.get_logger().warning(f'still holding at 0 N: {what}')

    # Diagnostics -----------------------------------------------------------------------------

    def state_text(self):
        """Return the loop state in a few words.

        ``running``, ``waiting for sensors: <sensors>``, ``coasting: stale <sensor>`` (late
        samples, the last command kept) or ``holding: stale <sensor>`` (or ``invalid
        <sensor>``: 0 N).
        """
        state = self.watch.state
        silence = self._handshake.silence() if self._stamped_publisher is not None else 0.0
        if silence > PLANT_SILENCE:
            return (f'lockstep: no samples for {silence:.1f} s, waiting for the plant '
                    f'(the clock of the rig)')
        if state == RUNNING:
            return 'running'
        if state == WAITING:
            return 'waiting for sensors: ' + ', '.join(name for name, _ in self._problems)
        problems = ', '.join(f'{reason.split(":")[0]} {name}' for name, reason in self._problems)
        return ('coasting: ' if self._coasting else 'holding: ') + problems

    def _judge_overrun(self):
        """In wall mode: say once a while when this machine does not hold the control rate."""
        if self._overrun is None:
            return
        message = self._overrun.update(time.monotonic(), self.loop.ticks, self.loop.late_periods)
        if message is not None:
            self._overload = message
            if self._log_due('overrun', OVERRUN_THROTTLE):
                self.get_logger().warning(message)
        elif not self._overrun.overloaded:
            self._overload = ''

    def _publish_diagnostics(self):
        self._judge_overrun()
        loop, watch = self.loop, self.watch
        now, ticks = self._last_now, loop.ticks
        start, start_ticks = self._diagnostics_window
        self._diagnostics_window = (now, ticks)
        recent = loop.recent_compute_times()
        p50, p99 = np.percentile(recent, (50, 99)) if len(recent) else (0.0, 0.0)
        values = {
            'state': watch.state,
            'law': self.controller.law,
            'time_mode': self.clock.time_mode,
            'control_rate [Hz]': 1.0 / self.period,
            'achieved_rate [Hz]': (ticks - start_ticks) / (now - start)
            if start is not None and now > start else 0.0,
            'compute_time_p50 [s]': p50,
            'compute_time_p99 [s]': p99,
            'steps': loop.steps,
            'late_periods': loop.late_periods,
            'holds': watch.hold_events,
            'coasts': loop.coasts,
            'restarts': loop.restarts,
            'non_finite_outputs': loop.non_finite_outputs,
            'problems': '; '.join(f'{name} {reason}' for name, reason in self._problems),
            'overload': self._overload,
        }
        values.update((f'stale_events.{name}', count)
                      for name, count in watch.stale_events.items())
        values.update((f'invalid_samples.{name}', count)
                      for name, count in watch.invalid_samples.items())
        values.update((f'faults.{code}', count) for code, count in loop.fault_counts.items()
                      if code)
        values['last_fault'] = FAULT_NAMES[loop.last_fault]
        faults = loop.steps - loop.fault_counts[0]
        # WARN while holding, waiting, or when the law faulted since the previous message.
        message = self.state_text()
        level = OK if message == 'running' and faults == self._faults_reported \
            and not self._overload else WARN
        self._faults_reported = faults
        self._diagnostics_publisher.publish(diagnostics_message(
            NODE_NAME, 'hydro_backstepping', level, message, values,
            self.get_clock().now().to_msg()))


def main(args=None):
    """Run the controller node until SIGINT or SIGTERM; return the exit code."""
    args = sys.argv if args is None else args
    parser = argparse.ArgumentParser(
        prog='controller_node', description=DESCRIPTION, epilog=USAGE,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    add_executor_argument(parser)
    options = parser.parse_args(non_ros_arguments(NODE_NAME, args)[1:])
    return run_node(NODE_NAME, ControllerNode, args,
                    lambda node: loop_executor(options.executor, node), _final_zero)


def _final_zero(node, executor):
    """After the spin: the final 0 N, while the context still runs."""
    if rclpy.ok():
        node.publish_final_zero()


if __name__ == '__main__':
    sys.exit(main())
