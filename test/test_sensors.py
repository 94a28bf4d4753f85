"""Sensor models: encoder quantisation, noise statistics, bias, range, seeding."""

import math

import numpy as np
import pytest

from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.core.sensor_table import Measurement
from hydro_backstepping.sim.plant import PlantState
from hydro_backstepping.sim.sensors import SensorModel, SensorOptions

STATE = PlantState.at_rest(ModelParameters())._replace(
    piston_position=0.123456789, spool_position=3.21e-4, spool_velocity=0.01,
    piston_velocity=-0.02, coil_current=0.7)


def readings(options, count, state=STATE):
    sensors = SensorModel(options)
    return np.array([sensors.measure(state)[:5] for _ in range(count)])


@pytest.mark.parametrize('resolution', [1e-6, 5e-6, 2.5e-5])
def test_encoder_reads_whole_counts_nearest_to_the_position(resolution):
    sensors = SensorModel(SensorOptions(encoder_resolution=resolution))
    for position in np.random.default_rng(3).uniform(0.025, 0.275, 200):
        reading = sensors.measure(STATE._replace(piston_position=position)).piston_position
        counts = reading / resolution
        assert counts == pytest.approx(round(counts), abs=1e-6)
        assert abs(reading - position) <= 0.5 * resolution * (1 + 1e-9)


def test_encoder_without_resolution_is_exact():
    reading = SensorModel(SensorOptions(encoder_resolution=0.0)).measure(STATE)
    assert reading.piston_position == STATE.piston_position


def test_noise_has_the_configured_mean_and_standard_deviation():
    options = SensorOptions(lvdt_noise=2e-6, lvdt_bias=5e-6, pressure_noise_fraction=3e-3,
                            pressure_bias=-2e4, current_noise=4e-3, seed=11)
    count = 20000
    values = readings(options, count)
    errors = values - np.array([STATE.piston_position, STATE.spool_position,
                                STATE.piston_pressure, STATE.rod_pressure, STATE.coil_current])
    channels = [(1, options.lvdt_bias, options.lvdt_noise),
                (2, options.pressure_bias, options.pressure_noise),
                (3, options.pressure_bias, options.pressure_noise),
                (4, 0.0, options.current_noise)]
    for column, bias, deviation in channels:
        # Mean within 4 standard errors; the sample deviation has a spread of 0.5 % here.
        assert errors[:, column].mean() == pytest.approx(bias, abs=4 * deviation / count ** 0.5)
        assert errors[:, column].std() == pytest.approx(deviation, rel=0.03)
    correlation = np.corrcoef(errors[:, 1:].T)
    assert np.abs(correlation - np.eye(4)).max() < 0.04  # independent channels
    assert np.all(errors[:, 0] == errors[0, 0])  # the encoder has no noise


def test_pressure_readings_saturate_at_the_transducer_range():
    sensors = SensorModel(SensorOptions(pressure_noise_fraction=0.0))
    high = sensors.measure(STATE._replace(piston_pressure=12e6, rod_pressure=-5e4))
    assert high.piston_pressure == 10e6
    assert high.rod_pressure == 0.0
    inside = sensors.measure(STATE)
    assert inside.piston_pressure == STATE.piston_pressure


def test_same_seed_repeats_the_noise_and_another_seed_does_not():
    first = readings(SensorOptions(seed=7), 50)
    again = readings(SensorOptions(seed=7), 50)
    other = readings(SensorOptions(seed=8), 50)
    assert np.array_equal(first, again)
    assert not np.any(first[:, 1] == other[:, 1])


def test_noise_is_drawn_from_the_seeded_generator_in_a_fixed_order():
    options = SensorOptions(seed=42)
    values = readings(options, 10)
    draws = np.random.default_rng(42).standard_normal((10, 4))
    assert values[:, 1] == pytest.approx(STATE.spool_position + options.lvdt_noise * draws[:, 0])
    assert values[:, 4] == pytest.approx(STATE.coil_current + options.current_noise * draws[:, 3])


def test_reconfigure_changes_the_noise_level_but_not_the_sequence():
    sensors = SensorModel(SensorOptions(seed=5))
    sensors.measure(STATE)
    sensors.reconfigure(SensorOptions(seed=5, lvdt_noise=3e-6))
    reading = sensors.measure(STATE)
    second_draw = np.random.default_rng(5).standard_normal((2, 4))[1]
    assert reading.spool_position == pytest.approx(STATE.spool_position + 3e-6 * second_draw[0])


def test_ideal_sensors_report_the_true_state_and_velocities():
    reading = SensorModel(SensorOptions.ideal()).measure(STATE._replace(piston_pressure=5e8))
    assert reading == Measurement(STATE.piston_position, STATE.spool_position, 5e8,
                                  STATE.rod_pressure, STATE.coil_current,
                                  STATE.piston_velocity, STATE.spool_velocity)


def test_real_sensors_measure_no_velocity():
    reading = SensorModel(SensorOptions()).measure(STATE)
    assert reading.piston_velocity is None and reading.spool_velocity is None


def test_options_are_validated():
    with pytest.raises(ValueError, match='lvdt_noise = -1e-06 m is outside'):
        SensorOptions(lvdt_noise=-1e-6)
    with pytest.raises(ValueError, match='must be below pressure_range_high'):
        SensorOptions(pressure_range_low=1e7, pressure_range_high=1e6)
    with pytest.raises(ValueError, match='seed must be an integer'):
        SensorOptions(seed=1.5)
    with pytest.raises(ValueError, match='encoder_resolution = nan'):
        SensorOptions(encoder_resolution=math.nan)


def test_pressure_noise_follows_the_transducer_range():
    assert SensorOptions().pressure_noise == pytest.approx(1.0e4, rel=1e-12)  # 0.1 % of 10 MPa
    wide = SensorOptions(pressure_range_low=-1.0e5, pressure_range_high=4.0e7)
    assert wide.pressure_noise == pytest.approx(1.0e-3 * 4.01e7, rel=1e-12)
    assert SensorOptions.ideal().pressure_noise == 0.0
    with pytest.raises(ValueError, match='pressure_noise_fraction.*unbounded'):
        SensorOptions(pressure_range_high=math.inf)
