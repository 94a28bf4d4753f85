"""What the plant node says of the rig: the command gate's log lines and the diagnostics.

:class:`PlantMonitor` logs what the gate does with the force commands (rejected, limited, the
watchdog tripped or released; throttled) and builds the values of the node's ``diagnostics``
status (task ``TASK``): the gate's counters, the rates, the true state and what the time
mode's driver reports (:class:`ModeReport`); levels as
:mod:`~hydro_backstepping.nodes.diagnostics` defines them.
"""

import math
from typing import NamedTuple

from hydro_backstepping.nodes.diagnostics import ERROR, OK, WARN
from hydro_backstepping.nodes.throttle import LOG_THROTTLE
from hydro_backstepping.sim.command_gate import CommandGate

TASK = 'rig'  # the diagnostics status: "<node>: rig"
HARDWARE_ID = 'simulated valve and cylinder'


INACTIVE_MESSAGE = 'inactive: the simulation stands still, valve force 0 N, commands ignored'


class ModeReport(NamedTuple):
    """What the plant's time-mode driver says on diagnostics (``nodes.time_modes``)."""

    ticks: int  # sensor periods simulated (wall: the timer's calls that simulated)
    overruns: int  # sensor periods the wall ticks came too late for
    status: tuple | None  # (level, message) of the mode, before the gate's; None: nothing
    values: dict  # the mode's own values, after the rig's


class PlantMonitor:
    """The log and the diagnostics of the simulated rig.

    Parameters
    ----------
    logger : rclpy.impl.rcutils_logger.RcutilsLogger
        The node's logger.
    gate : CommandGate
        The plant's command gate.
    period : float
        Sensor period [s].
    matched : bool
        Whether the plant is the matched model (ideal sensors).
    started_ns : int
        Steady time of the node's start [ns].
    """

    def __init__(self, logger, gate, period, matched, started_ns):
        self._logger, self._gate = logger, gate
        self._period, self._matched = period, matched
        self._watchdog_was_active = True
        self._started_ns = started_ns
        self._rate_window = (0, started_ns)  # (ticks, steady time)
        self._achieved_rate = math.nan
        self._tick_time_max = 0.0  # [s] longest tick since the last diagnostics
        self._refused_reported = 0  # commands rejected or limited, by the last diagnostics

    def tick_took(self, duration):
        """Note that a wall tick took ``duration`` [s]."""
        self._tick_time_max = max(self._tick_time_max, duration)

    def received(self, force, outcome):
        """Log what the gate did with a command ``force`` [N]: ``outcome`` of its receive()."""
        counters = self._gate.counters
        if outcome == CommandGate.REJECTED:
            self._logger.warning(
                f'rejected non-finite force command {force!r} N '
                f'({counters.rejected_non_finite} so far); the previous command stays',
                throttle_duration_sec=LOG_THROTTLE)
        elif outcome == CommandGate.LIMITED:
            self._logger.warning(
                f'limited force command {force:g} N to {self._gate.latest:g} N '
                f'({counters.limited} so far)', throttle_duration_sec=LOG_THROTTLE)

    def malformed(self, reason):
        """Log a command that could not be decoded (``reason``): it is ignored."""
        self._logger.warning(f'{reason}: command ignored; the previous command stays',
                             throttle_duration_sec=LOG_THROTTLE)

    def watchdog(self):
        """Log a watchdog trip or release since the previous call (throttled)."""
        active = self._gate.watchdog_active
        if active and not self._watchdog_was_active:
            self._logger.warning(
                f'watchdog: no valid force command for {1e3 * self._gate.timeout:g} ms, '
                f'holding 0 N (spring-centred spool); trip {self._gate.counters.watchdog_trips}',
                throttle_duration_sec=LOG_THROTTLE)
        elif self._watchdog_was_active and not active:
            self._logger.info('force commands arrive: watchdog released',
                                   throttle_duration_sec=LOG_THROTTLE)
        self._watchdog_was_active = active

    def diagnostics(self, now_ns, plant, force, fault, mode, active=True):
        """Return the diagnostics ``(level, message, values)`` at steady time ``now_ns`` [ns].

        ERROR once a model fault stopped the physics; OK while inactive; then the time mode's
        status where it has one (lockstep: waiting for a controller at t = 0, running free);
        WARN while the watchdog holds 0 N, or when commands were rejected or limited since the
        previous call; OK otherwise.

        Parameters
        ----------
        now_ns : int
            Steady time [ns].
        plant : HydraulicPlant
            The true plant: its time and state.
        force : float
            The force command applied in the latest period [N].
        fault : str or None
            The model fault that stopped the physics.
        mode : ModeReport
            What the time mode's driver reports.
        active : bool
            Whether the node is active (inactive: the simulation stands still at 0 N).
        """
        ticks_then, since_ns = self._rate_window
        if now_ns > since_ns:
            self._achieved_rate = (mode.ticks - ticks_then) * 1e9 / (now_ns - since_ns)
        self._rate_window = (mode.ticks, now_ns)
        level, message = self._level_and_message(fault, active, mode.status)
        counters = self._gate.counters
        self._refused_reported = counters.rejected_non_finite + counters.limited
        values = {
            'commands_received': counters.received,
            'rejected_non_finite': counters.rejected_non_finite,
            'limited': counters.limited,
            'watchdog_trips': counters.watchdog_trips,
            'watchdog_active': self._gate.watchdog_active,
            'applied_force_command [N]': force,
            'sensor_period_overruns': mode.overruns,
            'achieved_rate [Hz]': self._achieved_rate,
            'real_time_factor': self._achieved_rate * self._period,
            'longest_tick [s]': self._tick_time_max,
            'matched': self._matched,
            'simulated_time [s]': plant.time,
            'wall_time [s]': (now_ns - self._started_ns) * 1e-9,
            **_state_values(plant.state),
            **mode.values,
        }
        self._tick_time_max = 0.0
        return level, message, values

    def _level_and_message(self, fault, active, mode_status):
        """Return the diagnostics level and message of the rig (see :meth:`diagnostics`)."""
        counters = self._gate.counters
        if fault is not None:
            return ERROR, fault
        if not active:
            return OK, INACTIVE_MESSAGE
        if mode_status is not None:
            return mode_status
        if self._gate.watchdog_active:
            return WARN, (f'watchdog active: no valid force command within '
                          f'{1e3 * self._gate.timeout:g} ms, holding 0 N')
        if counters.rejected_non_finite + counters.limited != self._refused_reported:
            return WARN, (f'commands refused since the last status: '
                          f'{counters.rejected_non_finite} non-finite, {counters.limited} '
                          f'limited so far')
        return OK, 'running'


def _state_values(state):
    """Return the diagnostics values of the true state ``state`` (a PlantState)."""
    return {
        'piston_position [m]': state.piston_position,
        'piston_velocity [m/s]': state.piston_velocity,
        'piston_pressure [Pa]': state.piston_pressure,
        'rod_pressure [Pa]': state.rod_pressure,
        'spool_position [m]': state.spool_position,
        'spool_velocity [m/s]': state.spool_velocity,
        'coil_current [A]': state.coil_current,
    }
