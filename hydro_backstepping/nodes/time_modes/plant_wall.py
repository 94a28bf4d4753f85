"""The plant's driver in ``wall`` mode: a steady-clock timer advances the rig, as hardware runs.

Every call of a timer at the sensor period advances the rig by the periods of its grid that
came due since the previous call (:class:`~.tick_grid.TickGrid`: a late call simulates the
periods it missed, counted as overruns; a second call for one grid point simulates nothing)
and publishes what the sensors read, stamped with the tick's point on the grid.  The force
commands come as plain Float64 on ``solenoid/force_command``, each taken at its arrival.
"""

from rclpy.clock import Clock, ClockType
from std_msgs.msg import Float64

from hydro_backstepping.nodes import cdr, topics
from hydro_backstepping.nodes.plant_reporting import ModeReport
from hydro_backstepping.nodes.qos import COMMAND_QOS, QOS
from hydro_backstepping.nodes.time_modes.tick_grid import TickGrid


class PlantWallDriver:
    """The plant's wall mode: ticks on a steady-clock timer, commands as they come.

    The plant driver of :mod:`~hydro_backstepping.nodes.time_modes` for ``wall``.

    Parameters
    ----------
    node : rclpy.node.Node
        Where the driver makes its subscription and timer, and whose ROS clock stamps the
        grid (rclpy's API only).
    rig : PlantRig
        What it advances, samples and commands.
    clock : RigClock
        The rig's clocks: the sensor period.
    settings : dict
        The plant's node settings (wall mode reads none of them).
    sensor_publishers : sequence of rclpy.publisher.Publisher
        The sensor writers (wall mode waits for none of their readers).
    """

    SENSOR_QOS = QOS  # the sensor writers: the newest samples matter

    def __init__(self, node, rig, clock, settings, sensor_publishers):
        self._rig = rig
        self._ros_clock = node.get_clock()
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._period = clock.sensor_period
        self._period_ns = round(1e9 * self._period)
        self._ticks = 0  # calls of the timer that simulated
        self._grid = None  # the grid of the latest activation
        self._running = False  # the node is active: see start() and pause()
        node.create_subscription(Float64, topics.FORCE_COMMAND.name, self._on_command,
                                 COMMAND_QOS, raw=True)
        self._tick_timer = node.create_timer(self._period, self._tick, clock=self._steady)
        self._tick_timer.cancel()  # runs while active

    def start(self):
        """Run the timer on a new grid: tick k is due at its origin + k periods."""
        self._running = True
        self._tick_timer.reset()
        self._grid = TickGrid.of_timer(self._tick_timer, self._steady, self._ros_clock,
                                       self._period_ns)

    def pause(self):
        """Stop the timer where it is; commands are ignored until the next start."""
        self._running = False
        self._tick_timer.cancel()

    def flush(self):
        """Return at once: no reader waits for a wall-mode sample."""

    def report(self):
        """Return the ModeReport: the timer's ticks and overruns, no status of its own."""
        overruns = self._grid.overruns if self._grid is not None else 0
        return ModeReport(self._ticks, overruns, None, {})

    def _on_command(self, data):
        if not self._running:
            return
        now = self._steady.now().nanoseconds * 1e-9
        try:
            force = cdr.float64(data)
        except ValueError as error:
            self._rig.malformed(str(error))
            return
        self._rig.receive(force, now)

    def _tick(self):
        now_ns = self._steady.now().nanoseconds
        periods = self._grid.periods(now_ns)
        if not periods:
            return
        self._ticks += 1
        if not self._rig.advance(now_ns * 1e-9, periods * self._period):
            return
        # The samples are of the state at the tick's time on the grid, and stamped with it, as
        # a driver stamps the instant it sampled: however late the timer fired.
        self._rig.publish(self._grid.stamp_ns())
        self._rig.tick_took((self._steady.now().nanoseconds - now_ns) * 1e-9)
