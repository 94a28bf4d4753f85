"""What drives each node's loop in each ``time_mode``: one driver per mode and node.

A node asks :func:`drivers` once, at configure, for the :class:`TimeMode` record of its
``time_mode`` and builds its driver from it; from then on it calls the driver and never asks
which mode runs.  A driver gets what it works on as explicit collaborators, the node only as
the rclpy node it makes its publishers, subscriptions and timers on.

The plant's driver (:mod:`.plant_wall`, :mod:`.plant_lockstep`)::

    Driver.SENSOR_QOS                       the QoS of the sensor writers
    Driver(node, rig, clock, settings, sensor_publishers)
    start()    the node is activated: tick (wall: on a new grid; lockstep: wait for t = 0,
               or resend the awaited tick)
    pause()    the node is deactivated: no tick, commands ignored
    flush()    the node ends: wait (bounded) for the readers of what was published
    report()   a plant_reporting.ModeReport: ticks, overruns, status and values

``rig`` is a :class:`~hydro_backstepping.nodes.plant_rig.PlantRig`: the driver decides when it
advances, publishes its samples and takes a command.

The controller's driver (:mod:`.controller_wall`, :mod:`.controller_lockstep`, both
:class:`~.controller_driver.ControllerDriver`, which makes the command and status writers)::

    Driver.READER_QOS                       the QoS of the sensor readers (made before it)
    Driver(node, clock)
    new_run(loop, monitor)    a new run of a ControlLoop, logged by a LoopMonitor
    start(), stop()           the node is activated, deactivated
    receive_time(stamp=None)  when a sample stamped ``stamp`` [s] (None: no stamp) is received
    took(name, stamp_ns, reason)    a sample of tick ``stamp_ns`` [ns] (None: of no tick) was
                              taken, ``reason`` None or why it is invalid: may run a step
    final_zero()              publish 0 N and wait until it is acknowledged
    silence()                 steady time [s] since the plant's newest sample, for diagnostics
    Driver.JUDGES_RATE        whether the monitor says when the machine does not hold the rate

A step is the loop's step at the driver's time, the command it publishes, the monitor's log
and the status.  The tick grid (:mod:`.tick_grid`) and the controller's wall trigger
(:mod:`.wall_trigger`) are the pure decisions of wall mode; lockstep's is
:mod:`hydro_backstepping.sim.lockstep`, and :mod:`.lockstep_graph` what both lockstep drivers
ask of the ROS graph.
"""

from typing import NamedTuple

from hydro_backstepping.nodes.ros_parameters import LOCKSTEP, TIME_MODES, WALL
from hydro_backstepping.nodes.time_modes.controller_lockstep import ControllerLockstepDriver
from hydro_backstepping.nodes.time_modes.controller_wall import ControllerWallDriver
from hydro_backstepping.nodes.time_modes.plant_lockstep import PlantLockstepDriver
from hydro_backstepping.nodes.time_modes.plant_wall import PlantWallDriver


class TimeMode(NamedTuple):
    """The drivers of one time mode: the class each node builds its driver from."""

    plant: type
    controller: type


DRIVERS = {
    WALL: TimeMode(PlantWallDriver, ControllerWallDriver),
    LOCKSTEP: TimeMode(PlantLockstepDriver, ControllerLockstepDriver),
}


def drivers(time_mode):
    """Return the :class:`TimeMode` of ``time_mode`` (a choice of the clock's ``time_mode``).

    Raises
    ------
    ValueError
        For a mode without drivers: the choices of ``time_mode`` and ``DRIVERS`` disagree.
    """
    if time_mode not in DRIVERS:
        raise ValueError(f'time_mode {time_mode!r} has no drivers; the modes with drivers are '
                         f'{", ".join(DRIVERS)} (add its record to DRIVERS, and its name to '
                         f'ros_parameters.TIME_MODES: {", ".join(TIME_MODES)})')
    return DRIVERS[time_mode]
