"""The floor of a DDS loop in rclpy: bare plant, controller and recorder, the package's traffic.

    python -m benchmarks.bare_pair --role plant|controller|recorder --rate 1000 --duration 10
        [--realtime PRIORITY] [--lockstep [--control-every N]]

The ``plant`` role publishes the five sensor messages of the package's plant each period on a
steady-clock timer (two ``JointState``, two ``FluidPressure``, one ``Float64``; the four with a
header stamped with the tick's time on the timer's grid, ``TickGrid``, as the plant stamps them)
and takes the force command; the ``controller`` role takes the five and, as soon as the four
stamped samples of a tick are in (as the package's controller steps in ``wall`` mode),
publishes a ``Float64`` command and a 28-double ``Float64MultiArray`` status; the ``recorder``
role takes all seven serialized (``raw``), as the trial's recorder does, so that each message
has the readers it has in a trial.  Nothing else: no physics, no law, no bookkeeping, no bag.
All spin in the ``EventsExecutor``, with the package's QoS (reliable; keep-last 10, the
controller's sensor readers 1) and the recorder's.  ``--realtime`` puts the plant and the
controller on SCHED_FIFO as the nodes' ``realtime.priority`` does; the recorder runs reniced
as the trial's does in ``wall`` mode.
``--lockstep`` runs the bare lockstep handshake instead (:class:`BareLockstep`): no timer; the
plant publishes a tick's five samples and ``/clock``, stamped with simulated time (``rate`` is
the sensor rate), and the next tick once the stamped command (``solenoid/force_command_stamped``)
that answers it came, every ``--control-every`` ticks; the controller answers each complete
control tick with the stamped command, the ``Float64`` command and the status.  As the
package's nodes do in lockstep, both take their topics as bytes and publish packed bytes (the
plant's samples through the plant's own ``sensor_messages.SensorMessages``), with lockstep's
QoS.  Its periods are the ticks simulated: ticks per second are its speed.
At the end each prints one JSON line: the periods it ran (the controller: the ticks it answered;
the recorder: the encoder messages it took) and the CPU time (user + system) it took over the
measured window, so the real-time benchmark can set the package's CPU per period beside this
floor; the controller adds the loop's timing as the trial's report has it (missed periods,
latency from the encoder sample's stamp to the command), the floor of what the machine lets a
loop of three rclpy processes reach.
"""

import argparse
import json
import os
import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.time import Time
from rosgraph_msgs.msg import Clock as ClockMessage
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Float64, Float64MultiArray

from hydro_backstepping.core.control_loop import STATUS_FIELDS
from hydro_backstepping.core.sensor_table import Measurement
from hydro_backstepping.nodes import cdr, topics
from hydro_backstepping.nodes.executors import plain_executor, ros_context, spin_until
from hydro_backstepping.nodes.qos import (
    CLOCK_QOS,
    LOCKSTEP_QOS,
    LOCKSTEP_READER_QOS,
    QOS,
    SENSOR_READER_QOS,
)
from hydro_backstepping.nodes.realtime import RealtimeSettings, apply_realtime
from hydro_backstepping.nodes.sensor_messages import (
    SENSOR_FRAMES,
    SENSOR_TOPICS,
    PressureReference,
    SensorMessages,
)
from hydro_backstepping.nodes.status import status_template
from hydro_backstepping.nodes.time_modes.tick_grid import TickGrid
from hydro_backstepping.sim.sensors import SensorOptions
from hydro_backstepping.tools.analysis import loop_timing
from hydro_backstepping.tools.recorder import reader_qos
from hydro_backstepping.tools.trial import RECORDER_NICENESS

STAMPED_PER_TICK = len(topics.STAMPED_SENSORS)  # samples of a tick with its stamp in a header
WARM_UP = 1.0  # [s] before the measured window
ROLES = ('plant', 'controller', 'recorder')
FRAMES = {topic: frame for topic, (_, frame) in SENSOR_FRAMES.items()}  # the plant's defaults
# What the bare lockstep plant publishes every tick: the rig at rest, as the plant would.
AT_REST = Measurement(0.15, 0.0, 2.7e6, 3.05e6, 0.0)
RESEND = 0.5  # [s] lockstep: an unanswered tick goes out again (a sample lost at the start)
START_POLL = 0.01  # [s] lockstep: how often the plant checks its readers and its answer


def sensor_message(topic, kind):
    """Return an empty message of a sensor topic, with the plant's frame in its header."""
    message = kind()
    if topic in FRAMES:
        message.header.frame_id = FRAMES[topic]
    return message


class BarePair(Node):
    """One side of the bare loop; counts its periods, the controller times its answers."""

    def __init__(self, role, rate):
        super().__init__(f'bare_{role}')
        self.periods = 0
        self.measuring = False  # the controller keeps its answers' timing only while set
        self.answer_periods, self.latencies = [], []  # [s]
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        if role == 'plant':
            self._sensor_out = [(self.create_publisher(kind, topic.name, QOS),
                                 sensor_message(topic, kind)) for topic, kind in SENSOR_TOPICS]
            self.create_subscription(Float64, topics.FORCE_COMMAND.name, self._take, QOS)
            timer = self.create_timer(1.0 / rate, self._publish_sensors, clock=self._steady)
            self._grid = TickGrid.of_timer(timer, self._steady, self.get_clock(),
                                           round(1e9 / rate))
        elif role == 'recorder':
            for topic, kind in SENSOR_TOPICS + ((topics.FORCE_COMMAND, Float64),
                                                (topics.CONTROLLER_STATUS, Float64MultiArray)):
                # The recorder's QoS matches both modes' writers.
                self.create_subscription(
                    kind, topic.name,
                    self._count if topic == topics.CYLINDER_POSITION else self._take,
                    reader_qos(), raw=True)
        else:
            for topic, kind in SENSOR_TOPICS:
                self.create_subscription(
                    kind, topic.name, self._take if kind is Float64 else self._sample,
                    SENSOR_READER_QOS)
            self._command = self.create_publisher(Float64, topics.FORCE_COMMAND.name, QOS)
            self._status = self.create_publisher(Float64MultiArray,
                                                 topics.CONTROLLER_STATUS.name, QOS)
            self._tick_stamp_ns, self._tick_samples, self._answered_ns = 0, 0, None

    def _take(self, message):
        pass

    def _count(self, message):
        self.periods += 1

    def _publish_sensors(self):
        if not self._grid.periods(self._steady.now().nanoseconds):
            return
        self.periods += 1
        stamp = Time(nanoseconds=self._grid.stamp_ns()).to_msg()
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

    def _sample(self, message):
        stamp_ns = message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec
        if stamp_ns > self._tick_stamp_ns:
            self._tick_stamp_ns, self._tick_samples = stamp_ns, 0
        elif stamp_ns < self._tick_stamp_ns:
            return
        self._tick_samples += 1
        if self._tick_samples == STAMPED_PER_TICK:
            self._answer()

    def _answer(self):
        self.periods += 1
        self._command.publish(Float64(data=float(self.periods)))
        self._status.publish(Float64MultiArray(data=[float(self.periods)] * len(STATUS_FIELDS)))
        now_ns = self._steady.now().nanoseconds
        if self.measuring:
            self.latencies.append((self.get_clock().now().nanoseconds - self._tick_stamp_ns)
                                  * 1e-9)
            if self._answered_ns is not None:
                self.answer_periods.append((now_ns - self._answered_ns) * 1e-9)
        self._answered_ns = now_ns


class BareLockstep(Node):
    """The plant or the controller of the bare lockstep handshake; counts ticks or answers.

    ``control_every`` sensor ticks make a control tick, the one the plant waits for.
    """

    def __init__(self, role, rate, control_every):
        super().__init__(f'bare_{role}')
        self.periods = 0
        self.measuring = False
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._period_ns, self._control_every = round(1e9 / rate), control_every
        if role == 'plant':
            self._sensor_out = [self.create_publisher(kind, topic.name, LOCKSTEP_QOS)
                                for topic, kind in SENSOR_TOPICS]
            self._samples = SensorMessages(self._sensor_out, FRAMES, PressureReference())
            self._clock = self.create_publisher(ClockMessage, topics.CLOCK.name, CLOCK_QOS)
            self._answers = self.create_subscription(
                JointState, topics.FORCE_COMMAND_STAMPED.name, self._on_answer,
                LOCKSTEP_READER_QOS, raw=True)
            self._tick_ns, self._sent_ns = 0, None  # the awaited tick; when it went (steady)
            self.create_timer(START_POLL, self._start_or_resend, clock=self._steady)
        else:
            for topic, kind in SENSOR_TOPICS:
                self.create_subscription(
                    kind, topic.name, self._take if kind is Float64 else self._sample,
                    LOCKSTEP_READER_QOS, raw=True)
            self._command = self.create_publisher(Float64, topics.FORCE_COMMAND.name,
                                                  LOCKSTEP_QOS)
            self._status = self.create_publisher(Float64MultiArray,
                                                 topics.CONTROLLER_STATUS.name, LOCKSTEP_QOS)
            self._stamped = self.create_publisher(
                JointState, topics.FORCE_COMMAND_STAMPED.name, LOCKSTEP_QOS)
            self._status_bytes = status_template()
            self._stamped_bytes = cdr.joint_state_template(['spool'], efforts=1)
            self._tick_stamp_ns, self._tick_samples = -1, 0

    def _take(self, data):
        pass

    # The plant -----------------------------------------------------------------------------

    def _start_or_resend(self):
        """Send tick 0 once the controller and the recorder read; a tick unanswered, again."""
        now_ns = self._steady.now().nanoseconds
        if self._sent_ns is None:
            if self._answers.get_publisher_count() and all(
                    publisher.get_subscription_count() >= 2 for publisher in self._sensor_out):
                self._send(now_ns)
        elif now_ns - self._sent_ns > RESEND * 1e9:
            self._send(now_ns)

    def _send(self, now_ns):
        """Publish the ticks up to the next control tick, which then awaits its answer."""
        self._sent_ns = now_ns
        self._publish_tick()
        while (self._tick_ns // self._period_ns) % self._control_every:
            self._advance()
            self._publish_tick()

    def _advance(self):
        self._tick_ns += self._period_ns
        self.periods += 1

    def _publish_tick(self):
        self._clock.publish(ClockMessage(clock=Time(nanoseconds=self._tick_ns).to_msg()))
        self._samples.publish(AT_REST, self._tick_ns, SensorOptions())

    def _on_answer(self, data):
        if self._sent_ns is not None and cdr.header_stamp_ns(data) == self._tick_ns:
            self._advance()
            self._send(self._steady.now().nanoseconds)

    # The controller ------------------------------------------------------------------------

    def _sample(self, data):
        stamp_ns = cdr.header_stamp_ns(data)
        if stamp_ns > self._tick_stamp_ns:
            self._tick_stamp_ns, self._tick_samples = stamp_ns, 0
        elif stamp_ns < self._tick_stamp_ns:
            return
        self._tick_samples += 1
        # Each complete control tick is answered, one sent again too (its answer may be lost).
        if self._tick_samples % STAMPED_PER_TICK == 0 \
                and (stamp_ns // self._period_ns) % self._control_every == 0:
            self.periods += 1
            value = float(self.periods)
            self._command.publish(cdr.float64_bytes(value))
            self._status.publish(self._status_bytes.pack(None, *[value] * len(STATUS_FIELDS)))
            self._stamped.publish(self._stamped_bytes.pack(stamp_ns, value))


def main(argv=None):
    """Run one role for ``--duration`` s after a warm-up; print periods, CPU seconds, timing."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--role', choices=ROLES, required=True)
    parser.add_argument('--rate', type=float, default=1000.0)
    parser.add_argument('--duration', type=float, default=10.0)
    parser.add_argument('--realtime', type=int, default=0, metavar='PRIORITY',
                        help='SCHED_FIFO priority of the plant and the controller (0: none)')
    parser.add_argument('--lockstep', action='store_true',
                        help='the lockstep handshake instead of the wall-clock timer')
    parser.add_argument('--control-every', type=int, default=1, metavar='N',
                        help='lockstep: sensor ticks per control tick (default 1)')
    options = parser.parse_args(argv)
    with ros_context() as stop:
        node = (BareLockstep(options.role, options.rate, options.control_every)
                if options.lockstep and options.role != 'recorder'
                else BarePair(options.role, options.rate))
        if options.role == 'recorder':  # as the trial runs its recorder in wall mode
            os.nice(RECORDER_NICENESS)
            applied, refused = [], []
        else:
            applied, refused = apply_realtime(RealtimeSettings(options.realtime))
        executor = plain_executor(node)
        end_warm_up = time.monotonic() + WARM_UP
        spin_until(executor, stop, lambda: time.monotonic() >= end_warm_up)
        periods, cpu, started = node.periods, time.process_time(), time.monotonic()
        node.measuring = True
        spin_until(executor, stop, lambda: time.monotonic() >= started + options.duration)
        result = {'role': options.role, 'periods': node.periods - periods,
                  'cpu_seconds': time.process_time() - cpu,
                  'seconds': time.monotonic() - started,
                  'realtime': {'applied': applied, 'refused': refused}}
        if options.role == 'controller' and not options.lockstep:
            result['timing'] = loop_timing(node.answer_periods, [], node.latencies,
                                           1.0 / options.rate)
            del result['timing']['compute_time']  # it computes nothing
        print(json.dumps(result), flush=True)
        executor.remove_node(node)
        node.destroy_node()


if __name__ == '__main__':
    main()
