"""Offline closed-loop simulation: the true plant, sampled sensors and a sampled controller.

No ROS: the same :class:`~hydro_backstepping.core.tracking_controller.TrackingController` the
controller node drives runs here at a fixed period with a zero-order hold on its command,
against the :class:`~hydro_backstepping.sim.plant.HydraulicPlant` and the configured sensors.
For tuning, sweeps and the tests; it runs far faster than real time.

``command_delay`` holds each command back by whole periods, as a sensor-to-actuator latency
over a network would (0: the command computed from the sample at t_k acts from t_k on).
"""

from dataclasses import dataclass
import time as wall_clock
import warnings

import numpy as np

from hydro_backstepping.core.backstepping import BacksteppingGains
from hydro_backstepping.core.control_loop import ControlLoop, control_ratio, seconds
from hydro_backstepping.core.estimation import EstimatorOptions
from hydro_backstepping.core.extended_laws import ExtensionGains
from hydro_backstepping.core.laws import configuration_problems, default_law, law_named
from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.core.pid import PidGains
from hydro_backstepping.core.reference import Sine
from hydro_backstepping.core.sensor_table import READINGS, SENSORS
from hydro_backstepping.core.tracking_controller import ControllerStatus, TrackingController
from hydro_backstepping.sim.plant import (
    HydraulicPlant,
    PistonFriction,
    PlantOptions,
    PlantState,
    PlantTruth,
)
from hydro_backstepping.sim.sensors import SensorModel, SensorOptions


class RigWarning(UserWarning):
    """A rig asked for more than it can do: the trial runs, at the physics' limits."""


def simulated_rig(model, options, sensor_options, initial_position, pressures=None,
                  truth=None, friction=None):
    """Return the true plant and its sensors as the plant node builds them from its parameters.

    Parameters
    ----------
    model : ModelParameters
        The shared model.
    options : PlantOptions
    sensor_options : SensorOptions
        Replaced by ideal sensors (same seed) in matched mode.
    initial_position : float
        x at rest at start [m].
    pressures : dict, optional
        ``piston_pressure`` and ``rod_pressure`` at start [Pa] (default: holding the true load).
    truth : PlantTruth, optional
        How the true plant departs from ``model`` (default: not at all).
    friction : PistonFriction, optional
        Piston friction (default: none).

    Returns
    -------
    (HydraulicPlant, SensorModel)

    Raises
    ------
    ValueError
        When the start lies outside the stroke or the pressures outside their range.
    """
    truth = PlantTruth() if truth is None else truth
    state = PlantState.at_rest(truth.apply(model), initial_position)._replace(
        **(pressures or {}))
    plant = HydraulicPlant(model, options, state, truth, friction)
    if options.matched:
        sensor_options = SensorOptions.ideal(seed=sensor_options.seed)
    return plant, SensorModel(sensor_options)


@dataclass
class Trajectory:
    """Time series of one simulated trial, one row per control period (SI units).

    ``time`` [s]; ``plant`` the true plant state (columns of PlantState); ``measured`` the
    sensors' values (the first fields of a Measurement, one per sensor: piston position, ...);
    ``status`` the controller's ControllerStatus rows; ``wall_time`` [s] the time it took.
    """

    time: np.ndarray
    plant: np.ndarray
    measured: np.ndarray
    status: np.ndarray
    wall_time: float

    def plant_signal(self, name):
        """Column of the true plant state by PlantState field name."""
        return self.plant[:, PlantState._fields.index(name)]

    def status_signal(self, name):
        """Column of the controller status by ControllerStatus field name."""
        return self.status[:, ControllerStatus._fields.index(name)]

    @property
    def tracking_error(self):
        """True tracking error x_d - x [m] (the controller sees the measured one)."""
        return self.status_signal('reference_position') - self.plant_signal('piston_position')

    @property
    def real_time_factor(self):
        """Simulated seconds per wall-clock second."""
        return (self.time[-1] + self.time[1] - self.time[0]) / self.wall_time


def simulate(controller, plant, sensors, duration, command_delay=0, progress=None,
             sensor_period=None, loop=None):
    """Run a closed loop for ``duration`` [s] at the controller's period.

    The controller runs inside a :class:`~hydro_backstepping.core.control_loop.ControlLoop`, the
    object the controller node runs, fed every sensor period with samples stamped and received
    at the tick's time, and stepped every control period: the same calls, with the same
    floats, as a node in ``lockstep`` receives.

    Parameters
    ----------
    controller : TrackingController
    plant : HydraulicPlant
    sensors : SensorModel
    duration : float
        Simulated time [s].
    command_delay : int
        Whole control periods between a sample and the command computed from it taking effect.
    progress : callable, optional
        Called as ``progress(fraction_done)`` about every simulated second.
    sensor_period : float, optional
        Sensor period [s]: the plant advances and the sensors sample once per sensor period;
        the control period must be a whole multiple of it.  Default: the control period.
    loop : ControlLoop, optional
        The loop around ``controller`` (default: stale and restart limits of the node's
        defaults).

    Returns
    -------
    Trajectory
        One row per control period.
    """
    period = controller.period
    sensor_period = period if sensor_period is None else sensor_period
    sensor_period_ns = round(1e9 * sensor_period)
    control_every = control_ratio(period, sensor_period)
    loop = loop or ControlLoop.around(controller)
    steps = int(round(duration / period))
    pending = [0.0] * command_delay
    rows = _Rows()
    report_every = max(1, int(round(1.0 / period)))
    sample = loop.sample
    started = wall_clock.perf_counter()
    for tick in range(steps * control_every):
        now = seconds(tick * sensor_period_ns)
        state = plant.state
        measurement = sensors.measure(state)
        _take_samples(sample, measurement, now)
        if tick % control_every == 0:
            output = loop.step(now)
            pending.append(output.force)
            rows.add(state, measurement, output.status)
            k = tick // control_every
            if progress is not None and k % report_every == report_every - 1:
                progress((k + 1) / steps)
            force = pending.pop(0)
        plant.advance(force, sensor_period)
    return rows.trajectory(np.arange(steps) * period, started)


def _take_samples(sample, measurement, now):
    """Hand each reading in ``measurement`` to ``sample``, stamped and taken at ``now``."""
    for topic, value, velocity in READINGS:
        sample(topic, now, now, measurement[value],
               None if velocity is None else measurement[velocity])


class _Rows:
    """The rows of a Trajectory while it runs: flat lists of floats, stacked at the end.

    Rows kept as tuples would keep the garbage collector busy (about 1 us a step), numpy row
    assignment costs more.
    """

    def __init__(self):
        self.plant, self.measured, self.status = [], [], []
        self._status_width = len(ControllerStatus._fields)

    def add(self, state, measurement, status):
        """Add one control period: the true state, the readings, the status (None: held)."""
        width = self._status_width
        self.plant.extend(state)
        self.measured.extend(measurement[:len(SENSORS)])  # the values, one per sensor
        self.status.extend(status[:width] if status is not None else (np.nan,) * width)

    def trajectory(self, times, started):
        """Return the Trajectory at ``times`` [s] of a run begun at perf_counter ``started``."""
        return Trajectory(times, _table(self.plant, len(PlantState._fields)),
                          _table(self.measured, len(SENSORS)),
                          _table(self.status, self._status_width),
                          wall_clock.perf_counter() - started)  # stacking the rows counts too


def _table(values, width):
    """Return a flat list of floats, ``width`` per row, as a (rows, width) array."""
    return np.array(values, dtype=float).reshape(-1, width)


@dataclass(frozen=True)
class Scenario:
    """Everything one offline trial needs, with the package defaults.

    ``model`` is the shared model; ``controller_model`` what the controller believes (the
    same unless a study perturbs it); the true plant is ``model`` with the factors of
    ``truth`` and the seal ``friction`` (none by default), which only the plant knows.  A
    ``law`` left at None is the believed model's default at the control period
    (``default_law``), gains left at None its defaults (``for_model``), as the controller
    node's parameters do, and the estimator the law's own options.
    """

    model: ModelParameters = ModelParameters()
    controller_model: ModelParameters = None
    law: str = None
    backstepping_gains: BacksteppingGains = None
    pid_gains: PidGains = None
    extension_gains: ExtensionGains = None
    reference: object = Sine()
    estimator: EstimatorOptions = None
    plant: PlantOptions = PlantOptions()
    truth: PlantTruth = PlantTruth()
    friction: PistonFriction = PistonFriction()
    sensors: SensorOptions = SensorOptions()
    control_period: float = 1.0e-3
    command_delay: int = 0

    @property
    def law_name(self):
        """The law that runs: ``law``, else the believed model's default law."""
        return self.law or default_law(self.controller_model or self.model, self.control_period)

    def build(self):
        """Return a fresh (controller, plant, sensors) triple for this scenario."""
        believed, period = self.controller_model or self.model, self.control_period
        controller = TrackingController(
            believed, self.law_name,
            self.backstepping_gains or BacksteppingGains.default(believed, period),
            self.pid_gains or PidGains.for_model(believed, period), self.reference,
            self.estimator_options(), period,
            self.extension_gains or ExtensionGains.for_model(believed, period))
        start = PlantState.at_rest(self.truth.apply(self.model), self.reference.sample(0.0)[0])
        plant = HydraulicPlant(self.model, self.plant, start, self.truth, self.friction)
        return controller, plant, SensorModel(self.sensors)

    def estimator_options(self):
        """Return the estimator's options: ``estimator``, else the law's own."""
        return self.estimator or EstimatorOptions(**law_named(self.law_name).estimator_options)

    def problems(self):
        """Return a line for each thing the rig cannot do as configured.

        ``laws.configuration_problems`` of the believed model, the reference, the law and the
        sensors' pressure range.
        """
        return configuration_problems(
            self.controller_model or self.model, self.reference, self.law_name,
            self.control_period,
            (self.sensors.pressure_range_low, self.sensors.pressure_range_high))

    def run(self, duration, progress=None):
        """Simulate this scenario for ``duration`` [s]; warn first of what the rig cannot do.

        Each line of :meth:`problems` is a :class:`RigWarning`.
        """
        for problem in self.problems():
            warnings.warn(problem, RigWarning, stacklevel=2)
        controller, plant, sensors = self.build()
        return simulate(controller, plant, sensors, duration, self.command_delay, progress)
