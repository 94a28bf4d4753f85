"""What the valve's and the cylinder's sensors report of the true plant state.

- Cylinder encoder: piston position in whole counts of ``encoder_resolution`` (nearest count,
  as an absolute encoder reads), no noise.  No velocity: it has to be estimated.
- LVDT on the spool: spool position with white Gaussian noise and a bias.  The default 1 um
  standard deviation is 0.1 % of the +-1 mm travel, what the LVDT of an NG6 servo-solenoid
  valve and its demodulator deliver.
- Pressure transducers on both chambers: a 0-10 MPa (100 bar) class, above the 7.17 MPa
  supply, with noise a fraction of the full scale (0.1 %: 10 kPa standard deviation) and a
  bias; like a real transducer the reading saturates at the ends of its range.
- Coil current from the solenoid driver, 1 mA noise standard deviation.

Every noise term comes from one numpy Generator seeded with ``seed``, four draws per
measurement in a fixed order, so a run with the same seed and the same states reads the same.
Ideal sensors (:meth:`SensorOptions.ideal`) report the true state, velocities included.
"""

from dataclasses import dataclass
import math

import numpy as np

from hydro_backstepping.core.sensor_table import Measurement
from hydro_backstepping.core.specs import check_ranges, spec


@dataclass(frozen=True)
class SensorOptions:
    """Resolution, noise (standard deviations), bias and range of the sensors, and the seed."""

    encoder_resolution: float = spec(
        1.0e-6, 'm', 0.0, 1.0e-3,
        'Cylinder encoder count; 0 reports the position unquantised.')
    lvdt_noise: float = spec(
        1.0e-6, 'm', 0.0, 1.0e-4,
        'Standard deviation of the spool LVDT noise.')
    lvdt_bias: float = spec(
        0.0, 'm', -1.0e-4, 1.0e-4,
        'Offset of the spool LVDT.')
    pressure_noise_fraction: float = spec(
        1.0e-3, '', 0.0, 0.1,
        'Standard deviation of the pressure transducer noise over its full scale '
        '(pressure_range_high - pressure_range_low).')
    pressure_bias: float = spec(
        0.0, 'Pa', -1.0e6, 1.0e6,
        'Offset of both pressure transducers.')
    pressure_range_low: float = spec(
        0.0, 'Pa', -math.inf, 1.0e8,
        'Lowest pressure a transducer reads; lower pressures read as this (-.inf: none).')
    pressure_range_high: float = spec(
        1.0e7, 'Pa', 0.0, math.inf,
        'Highest pressure a transducer reads; higher pressures read as this (.inf: none).')
    current_noise: float = spec(
        1.0e-3, 'A', 0.0, 1.0,
        'Standard deviation of the coil current measurement noise.')
    measure_velocities: bool = spec(
        False, '', None, None,
        'Report the true piston and spool velocities too (ideal sensors of matched trials).')
    seed: int = spec(
        1, '', 0, 2 ** 31 - 1,
        'Seed of the noise generator; the same seed repeats the same noise.')

    def __post_init__(self):
        """Reject values outside their ranges and an empty pressure range."""
        check_ranges(self)
        if not self.pressure_range_low < self.pressure_range_high:
            raise ValueError(f'pressure_range_low ({self.pressure_range_low:g} Pa) must be '
                             f'below pressure_range_high ({self.pressure_range_high:g} Pa)')
        if self.pressure_noise_fraction and math.isinf(self.full_scale):
            raise ValueError('pressure_noise_fraction is a fraction of the transducer range, '
                             'which is unbounded: set pressure_range_low and '
                             'pressure_range_high, or pressure_noise_fraction 0')

    @property
    def full_scale(self):
        """The span a pressure transducer reads [Pa] (inf when unbounded)."""
        return self.pressure_range_high - self.pressure_range_low

    @property
    def pressure_noise(self):
        """Standard deviation of the pressure transducer noise [Pa]."""
        fraction = self.pressure_noise_fraction
        return fraction * self.full_scale if fraction else 0.0

    @classmethod
    def ideal(cls, seed=1):
        """Return sensors that report the true state and both velocities."""
        return cls(encoder_resolution=0.0, lvdt_noise=0.0, pressure_noise_fraction=0.0,
                   pressure_range_low=-math.inf, pressure_range_high=math.inf,
                   current_noise=0.0, measure_velocities=True, seed=seed)


class SensorModel:
    """Turn true plant states into sensor readings.

    Parameters
    ----------
    options : SensorOptions
        The seed in it starts the noise generator.
    """

    def __init__(self, options):
        self._options = options
        self._generator = np.random.default_rng(options.seed)

    @property
    def options(self):
        """Sensor options in use (SensorOptions)."""
        return self._options

    def reconfigure(self, options):
        """Use new resolution, noise, bias and range; the noise sequence goes on unbroken."""
        self._options = options

    def measure(self, state):
        """Return the readings of the sensors for a true plant state.

        Parameters
        ----------
        state : PlantState
            True state (m, m/s, Pa, Pa, m, m/s, A).

        Returns
        -------
        Measurement
        """
        o = self._options
        lvdt, piston, rod, current = self._generator.standard_normal(4).tolist()
        position = state.piston_position
        if o.encoder_resolution > 0.0:
            position = round(position / o.encoder_resolution) * o.encoder_resolution

        def transducer(pressure, noise):
            reading = pressure + o.pressure_bias + o.pressure_noise * noise
            return min(o.pressure_range_high, max(o.pressure_range_low, reading))

        return Measurement(
            piston_position=position,
            spool_position=state.spool_position + o.lvdt_bias + o.lvdt_noise * lvdt,
            piston_pressure=transducer(state.piston_pressure, piston),
            rod_pressure=transducer(state.rod_pressure, rod),
            coil_current=state.coil_current + o.current_noise * current,
            piston_velocity=state.piston_velocity if o.measure_velocities else None,
            spool_velocity=state.spool_velocity if o.measure_velocities else None,
        )
