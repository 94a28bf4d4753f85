"""State estimation: observer poles, exactness on the model, convergence and noise, pass-through.

The synthetic trajectories are built independently of the estimator: the piston follows an
analytic sine with pressures that satisfy eq. (8) exactly, and the spool is integrated from
its ODE (5) under a piecewise-constant command through a first-order current lag.
"""

import math

import numpy as np
import pytest
from scipy.signal import cont2discrete

from hydro_backstepping.core.estimation import EstimatorOptions, StateEstimator
from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.core.sensor_table import Measurement

MODEL = ModelParameters()
PERIOD = 1.0e-3
LAG = 2.0e-4  # current-loop time constant of the simulated driver [s]
ENCODER_RESOLUTION = 1.0e-6  # [m]
LVDT_NOISE = 1.0e-6  # [m], standard deviation
PRESSURE_NOISE = 1.0e4  # [Pa], standard deviation of each transducer (sensors' default)


def piston_trajectory(times, extra_force=0.0):
    """Return x, x', PP, PR for x = 0.15 + 0.05 sin(pi t) with (8) satisfied exactly.

    ``extra_force`` [N] acts on the piston without being in the model (a disturbance).
    """
    omega = math.pi
    position = 0.15 + 0.05 * np.sin(omega * times)
    velocity = 0.05 * omega * np.cos(omega * times)
    acceleration = -0.05 * omega ** 2 * np.sin(omega * times)
    rod_pressure = 3.0e6 + 2.0e5 * np.sin(3.0 * times)
    piston_pressure = (MODEL.load_mass * acceleration + MODEL.load_damping * velocity
                       + MODEL.load_stiffness * position + MODEL.load_force - extra_force
                       + rod_pressure * MODEL.rod_side_area) / MODEL.piston_area  # (8)
    return position, velocity, piston_pressure, rod_pressure


def spool_trajectory(commands, lag=LAG):
    """Integrate (5) with the solenoid force lagging the held commands; return z, z'.

    Exact zero-order-hold discretisation of the state (z, z', F) with scipy's cont2discrete.
    The force is limited to +-F_max as the solenoid does.
    """
    ms, ks, bs = MODEL.spool_mass, MODEL.spool_stiffness, MODEL.spool_damping
    if lag > 0.0:
        a = [[0.0, 1.0, 0.0], [-ks / ms, -bs / ms, 1.0 / ms], [0.0, 0.0, -1.0 / lag]]
        b = [[0.0], [0.0], [1.0 / lag]]
    else:
        a = [[0.0, 1.0], [-ks / ms, -bs / ms]]
        b = [[0.0], [1.0 / ms]]
    phi, gamma, *_ = cont2discrete((np.array(a), np.array(b), np.eye(len(a)), 0.0), PERIOD)
    limit = MODEL.solenoid_force_limit
    state = np.zeros(len(a))
    rows = [state]
    for command in commands[:-1]:
        state = phi @ state + gamma[:, 0] * min(max(command, -limit), limit)
        rows.append(state)
    rows = np.array(rows)
    return rows[:, 0], rows[:, 1]


def command_sequence(steps, seed=0):
    """Return a command [N] with slow and fast parts and a random step every period."""
    times = np.arange(steps) * PERIOD
    rng = np.random.default_rng(seed)
    return (8.0 * np.sin(math.pi * times) + 2.0 * np.sin(40.0 * math.pi * times)
            + rng.uniform(-0.5, 0.5, steps))


def run(options, steps=2000, noisy=False, extra_force=0.0, commands=None, plant_lag=LAG,
        seed=1):
    """Feed the estimator the sampled trajectories; return errors of both velocities [m/s]."""
    times = np.arange(steps) * PERIOD
    x, v, pp, pr = piston_trajectory(times, extra_force)
    commands = command_sequence(steps) if commands is None else commands
    z, w = spool_trajectory(commands, plant_lag)
    rng = np.random.default_rng(seed)
    estimator = StateEstimator(MODEL, PERIOD, options)
    velocity_errors, spool_velocity_errors = [], []
    for k in range(steps):
        if noisy:
            measured = Measurement(
                round(x[k] / ENCODER_RESOLUTION) * ENCODER_RESOLUTION,
                z[k] + LVDT_NOISE * rng.standard_normal(),
                pp[k] + PRESSURE_NOISE * rng.standard_normal(),
                pr[k] + PRESSURE_NOISE * rng.standard_normal(), 0.0, None, None)
        else:
            measured = Measurement(x[k], z[k], pp[k], pr[k], 0.0, None, None)
        if k == 0:
            state = estimator.reset(measured)  # at rest: the truth moves at 0.157 m/s
        else:
            state = estimator.update(measured, commands[k - 1])
        velocity_errors.append(state.piston_velocity - v[k])
        spool_velocity_errors.append(state.spool_velocity - w[k])
    return np.array(velocity_errors), np.array(spool_velocity_errors), estimator


@pytest.mark.parametrize('bandwidth', [100.0, 400.0, 3000.0])
def test_observer_error_has_a_triple_pole_at_the_image_of_the_bandwidth(bandwidth):
    estimator = StateEstimator(MODEL, PERIOD, EstimatorOptions(
        piston_bandwidth=bandwidth, spool_bandwidth=bandwidth))
    pole = math.exp(-bandwidth * PERIOD)
    for axis in (estimator.piston, estimator.spool):
        error_transition = (np.eye(3) - np.outer(axis.gain, [1.0, 0.0, 0.0])) @ axis.transition
        np.testing.assert_allclose(np.poly(error_transition), np.poly([pole] * 3),
                                   rtol=0.0, atol=1e-12)


def test_noise_free_model_input_gives_near_zero_steady_error():
    velocity_errors, spool_velocity_errors, estimator = run(EstimatorOptions())
    settled = slice(100, None)
    # Spool: the discretisation is exact for the held command and the lag, so only rounding.
    assert np.abs(spool_velocity_errors[settled]).max() < 1e-10
    # Piston: the hydraulic force is held at its trapezoid mean; for this trajectory that
    # leaves 1e-6 m/s, 1e-5 of the peak velocity.
    assert np.abs(velocity_errors[settled]).max() < 2e-6
    assert np.abs(estimator.disturbances[0]) < 1e-2


@pytest.mark.parametrize('seed', [1, 2, 3])
def test_velocity_estimates_converge_and_stay_within_the_noise_bound(seed):
    velocity_errors, spool_velocity_errors, _ = run(EstimatorOptions(), noisy=True, seed=seed)
    # Started at rest while the piston moves at 0.157 m/s, the error decays with the triple
    # pole at -800 rad/s into the noise band: inside 2.5 mm/s (5 standard deviations) after
    # 10 ms in all three runs, checked from 15 ms on.
    assert abs(velocity_errors[0]) == pytest.approx(0.05 * math.pi, rel=1e-9)
    converged = slice(15, None)
    assert np.abs(velocity_errors[converged]).max() < 2.5e-3
    assert np.abs(spool_velocity_errors[converged]).max() < 1.2e-3
    # Noise after the transient (measured 0.50-0.52 and 0.21 mm/s over three seeds).
    settled = slice(500, None)
    assert velocity_errors[settled].std() < 0.6e-3
    assert spool_velocity_errors[settled].std() < 0.25e-3
    assert abs(velocity_errors[settled].mean()) < 0.05e-3
    assert abs(spool_velocity_errors[settled].mean()) < 0.02e-3


def test_unknown_constant_force_goes_to_the_disturbance_state():
    velocity_errors, _, estimator = run(EstimatorOptions(), extra_force=50.0)
    assert estimator.disturbances[0] == pytest.approx(50.0 / MODEL.load_mass, rel=1e-3)
    assert np.abs(velocity_errors[200:]).max() < 2e-6


def test_modelling_the_current_lag_removes_the_spool_velocity_error_it_causes():
    _, with_lag, _ = run(EstimatorOptions(current_time_constant=LAG))
    _, without_lag, _ = run(EstimatorOptions(current_time_constant=0.0))
    assert np.abs(with_lag[100:]).max() < 1e-10
    assert np.abs(without_lag[100:]).max() > 1e-3
    # With no lag in the plant, the lag-free observer is the exact one.
    _, exact, _ = run(EstimatorOptions(current_time_constant=0.0), plant_lag=0.0)
    assert np.abs(exact[100:]).max() < 1e-10


def test_commands_beyond_the_solenoid_limit_are_limited_as_the_plant_limits_them():
    commands = 200.0 * np.sign(np.sin(2.0 * math.pi * 5.0 * np.arange(1000) * PERIOD))
    _, spool_velocity_errors, _ = run(EstimatorOptions(), steps=1000, commands=commands)
    assert np.abs(spool_velocity_errors[100:]).max() < 1e-10


def test_measured_velocities_pass_through_and_seed_the_observer():
    estimator = StateEstimator(MODEL, PERIOD)
    x, v, pp, pr = piston_trajectory(np.arange(300) * PERIOD)
    for k in range(200):
        measured = Measurement(x[k], 1e-4, pp[k], pr[k], 0.2, v[k], -3e-3)
        state = (estimator.reset(measured) if k == 0
                 else estimator.update(measured, MODEL.spool_stiffness * 1e-4))
        assert state == (x[k], v[k], pp[k], pr[k], 1e-4, -3e-3)
    # The velocities disappear: the observer carries on from the last measured ones.
    measured = Measurement(x[200], 1e-4, pp[200], pr[200], 0.2, None, None)
    state = estimator.update(measured, MODEL.spool_stiffness * 1e-4)
    assert state.piston_velocity == pytest.approx(v[200], abs=1e-4)


def test_first_update_seeds_the_observer():
    estimator = StateEstimator(MODEL, PERIOD)
    measured = Measurement(0.12, 2e-4, 3.0e6, 3.1e6, 0.0, None, None)
    assert estimator.update(measured, 5.0) == (0.12, 0.0, 3.0e6, 3.1e6, 2e-4, 0.0)


def late_updates(told):
    """Measurements 1-6 periods apart, as a late loop takes them, each command held between.

    ``told(n)`` is the interval the estimator is told for one of n periods.  Return the largest
    errors of the piston and the spool velocity [m/s] after the first 100 updates.
    """
    intervals = np.random.default_rng(4).integers(1, 7, 400)
    commands = command_sequence(len(intervals))
    held = np.repeat(commands, intervals)
    samples = np.concatenate(([0], np.cumsum(intervals)[:-1]))
    x, v, pp, pr = piston_trajectory(np.arange(len(held)) * PERIOD)
    z, w = spool_trajectory(held)
    estimator = StateEstimator(MODEL, PERIOD)
    errors = []
    for j, k in enumerate(samples):
        measured = Measurement(x[k], z[k], pp[k], pr[k], 0.0, None, None)
        state = (estimator.reset(measured) if j == 0 else
                 estimator.update(measured, commands[j - 1], told(intervals[j - 1])))
        errors.append((state.piston_velocity - v[k], state.spool_velocity - w[k]))
    return np.abs(np.array(errors)[100:]).max(axis=0)


def test_an_update_periods_late_is_exact_over_its_interval():
    piston, spool = late_updates(lambda periods: periods)
    assert spool < 1e-10  # the design for the interval: exact for the held command and lag
    assert piston < 2e-4  # the trapezoid over up to 6 ms (5e-5 m/s of a 0.157 m/s peak)
    # Told one period where n passed, the velocities are n times too fast.
    piston, spool = late_updates(lambda periods: 1)
    assert piston > 0.1 and spool > 0.01


def test_the_same_measurement_again_keeps_the_estimate():
    estimator = StateEstimator(MODEL, PERIOD)
    measured = Measurement(0.12, 2e-4, 3.0e6, 3.1e6, 0.0, None, None)
    estimator.update(measured, 0.0)
    state = estimator.update(measured._replace(piston_position=0.1201), 5.0)
    assert estimator.update(measured._replace(piston_position=0.1201), 5.0, periods=0) == state


@pytest.mark.parametrize(('field', 'value', 'message'), [
    ('piston_bandwidth', 0.0, r'piston_bandwidth = 0.0 rad/s is outside its allowed range'),
    ('spool_bandwidth', math.inf, r'spool_bandwidth = inf rad/s is outside'),
    ('current_time_constant', -1e-4, r'current_time_constant = -0.0001 s is outside'),
])
def test_invalid_options_are_rejected(field, value, message):
    with pytest.raises(ValueError, match=message):
        EstimatorOptions(**{field: value})


def test_invalid_period_is_rejected():
    with pytest.raises(ValueError, match=r'period = -0.001 s must be in \(0, 0.1\] s'):
        StateEstimator(MODEL, -1e-3)
