"""What the controller's drivers of both time modes share: the command and status out, the step.

:class:`ControllerDriver` makes the lifecycle publishers of ``solenoid/force_command`` and
``controller/status`` with the mode's QoS, and runs one period of the control loop when its
subclass says so: the loop's step, the force command, the monitor's log and the status.  Its
steady-clock timer runs while the node is active.  A subclass (:mod:`.controller_wall`,
:mod:`.controller_lockstep`) decides when a period runs and at which time (its
``_timer_period`` and ``_on_timer``), and what else goes out with a command.
"""

from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from std_msgs.msg import Float64, Float64MultiArray

from hydro_backstepping.nodes import cdr, topics
from hydro_backstepping.nodes.status import status_template

FINAL_COMMAND_WAIT = 0.5  # [s] for the subscribers to acknowledge the final 0 N


class ControllerDriver:
    """The controller's publishers and its control step, for a subclass to time.

    Parameters
    ----------
    node : rclpy.node.Node
        Where the driver makes its publishers and timers, asks the graph and logs (rclpy's
        API only).
    clock : RigClock
        The rig's clocks: the control and sensor periods.
    """

    READER_QOS = None  # the QoS of the controller's sensor readers (a subclass sets it)
    WRITER_QOS = None  # the QoS of its command and status writers (a subclass sets it)
    JUDGES_RATE = True  # whether the monitor says when the machine does not hold the rate

    def __init__(self, node, clock):
        self._command_publisher = node.create_lifecycle_publisher(
            Float64, topics.FORCE_COMMAND.name, self.WRITER_QOS)
        self._status_publisher = node.create_lifecycle_publisher(
            Float64MultiArray, topics.CONTROLLER_STATUS.name, self.WRITER_QOS)
        self._status = status_template()
        self._loop = self._monitor = None  # those of the run: new_run()
        self._control_period_ns = round(1e9 * clock.control_period)
        self._timer = node.create_timer(self._timer_period(clock), self._on_timer,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._timer.cancel()  # runs while active

    def new_run(self, loop, monitor):
        """Run ``loop`` (a ControlLoop) from here on, logged by ``monitor`` (a LoopMonitor)."""
        self._loop, self._monitor = loop, monitor

    def start(self):
        """Start the timer (the node is activated)."""
        self._timer.reset()

    def stop(self):
        """Stop the timer (the node is deactivated)."""
        self._timer.cancel()

    def final_zero(self):
        """Publish 0 N and wait (bounded) until the subscribers acknowledged it.

        Destroying the publisher right after publishing can drop the sample: the plant would
        then hold the last force until its watchdog, instead of 0 N at once.
        """
        self._publish_command(0.0)
        self._command_publisher.wait_for_all_acked(Duration(seconds=FINAL_COMMAND_WAIT))

    def _timer_period(self, clock):
        """Return the period [s] of the steady timer (a subclass says)."""
        raise NotImplementedError

    def _on_timer(self):
        """Run what the steady timer runs (a subclass says)."""
        raise NotImplementedError

    def _step(self, now, stamp_ns=None):
        """Run the period that starts at ``now`` [s]; ``stamp_ns`` is the tick it answers [ns]."""
        output = self._loop.step(now, self._state_time())
        self._publish_command(output.force, stamp_ns)
        self._monitor.stepped(now, output)
        if output.status is not None:
            self._status_publisher.publish(self._status.pack(None, *output.status))

    def _state_time(self):
        """Return the time [s] the state's age is taken in at a step; None: the loop's own."""
        return None

    def _publish_command(self, force, stamp_ns=None):
        """Publish the solenoid force command [N] (non-finite: 0 N) of tick ``stamp_ns``."""
        force = self._loop.finite(force)
        self._answer(force, stamp_ns)
        self._command_publisher.publish(cdr.float64_bytes(force))

    def _answer(self, force, stamp_ns):
        """Publish what goes out before the command ``force`` [N] of tick ``stamp_ns``: nothing."""
