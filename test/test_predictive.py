"""The predictive law and the model-trusting estimator it runs with.

- The prediction over the hold is the model's own trajectory: against an accurate integration
  of the vector field with the force held, and the law at t_k + Delta is the observer law there
  (its derivatives are the observer law's, checked in ``test_extensions.py``).
- The theta-hat update and epsilon-dot use the errors at t_k: F_d (35) alone agrees with the
  first design step, and with Delta = 0 the law is the observer law to rounding.
- What the prediction claims, on the matched model sampled at 1 kHz: the held command is the
  continuous law at the middle of the hold, far closer than the unpredicted command is, and a
  second pass (the spool under the command the first computed) closes most of the rest.
- The Kalman spool gain solves the Riccati equation and is stable; the pressure filter passes
  the measurement at l = 1 and divides white noise by sqrt((2 - l) / l) at rest.
"""

from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from hydro_backstepping.core import laws
from hydro_backstepping.core.backstepping import (
    BacksteppingGains,
    holding_pressures,
    model_signals,
    piston_step,
)
from hydro_backstepping.core.estimation import AxisObserver, EstimatorOptions, StateEstimator
from hydro_backstepping.core.extended_laws import (
    AdaptedModel,
    CompiledPredictiveLaw,
    Estimates,
    ExtensionGains,
    desired_force,
    extended_law,
    predictive_evaluation,
    predictive_law,
)
from hydro_backstepping.core.laws import LAWS, REGISTRY
from hydro_backstepping.core.model import (
    ModelState,
    guarded_pressure_span,
    model_vector_field,
    predicted_state,
)
from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.core.reference import Sine
from hydro_backstepping.core.sensor_table import Measurement
from hydro_backstepping.sim.sensors import SensorOptions
from hydro_backstepping.sim.simulation import Scenario

from support.law_checks import PolynomialReference

MODEL = ModelParameters()
GAINS = BacksteppingGains.from_rates(MODEL)
EXTENSION = ExtensionGains()
SINE = Sine(amplitude=0.02, frequency=2.0, offset=0.152, phase=0.3, ramp_time=0.0)


def _states(count, seed):
    """States of the operating range: mid stroke, pressures inside (27) with room to move."""
    rng = np.random.default_rng(seed)
    span = MODEL.supply_pressure - MODEL.tank_pressure
    for _ in range(count):
        yield ModelState(rng.uniform(0.08, 0.22), rng.uniform(-0.2, 0.2),
                         MODEL.tank_pressure + span * rng.uniform(0.25, 0.75),
                         MODEL.tank_pressure + span * rng.uniform(0.25, 0.75),
                         rng.uniform(-3e-4, 3e-4), rng.uniform(-0.05, 0.05))


def _relative(a, b):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-300))


def test_predictive_law_is_a_law():
    assert 'backstepping_predictive' in LAWS


def test_predicted_state_follows_the_model_over_the_horizon():
    rng = np.random.default_rng(5)
    scale = np.array([1e-3, 1e-2, 1e6, 1e6, 1e-4, 1e-2])
    for state in _states(20, seed=6):
        force = rng.uniform(-30.0, 30.0)
        assert predicted_state(MODEL, state, force, 0.0) == state
        exact = solve_ivp(lambda t, y, f=force: model_vector_field(MODEL, y, f),
                          (0.0, 5e-4), state, method='DOP853', rtol=1e-12,
                          atol=1e-12 * scale).y[:, -1]
        ahead = np.array(predicted_state(MODEL, state, force, 5e-4))
        # in units of each coordinate's scale: two midpoint steps move the state as the model
        # moves it, to within 10 % of how far it goes
        error = np.linalg.norm((ahead - exact) / scale)
        assert error <= 0.1 * np.linalg.norm((exact - np.array(state)) / scale), (state, force)


def test_desired_force_alone_is_the_first_steps_eq_35():
    rng = np.random.default_rng(7)
    model = AdaptedModel(MODEL, 1.1, 350.0)
    for state in _states(50, seed=8):
        reference = PolynomialReference.random(rng, MODEL).sample(rng.uniform(0.0, 0.1))
        integral = (2e4, rng.uniform(-1e-4, 1e-4))
        piston = piston_step(model, GAINS, model_signals(model, state), reference, integral)
        assert desired_force(model, GAINS, state, reference, integral) == pytest.approx(
            piston.desired_force[0], rel=1e-12, abs=1e-9)


def _estimates(rng):
    return Estimates(rng.uniform(-1e-4, 1e-4), rng.uniform(100.0, 300.0),
                     rng.uniform(0.8, 1.2), 0.0)


def test_zero_horizon_is_the_observer_law():
    rng = np.random.default_rng(9)
    for state in _states(30, seed=10):
        reference = PolynomialReference.random(rng, MODEL).sample(rng.uniform(0.0, 0.1))
        estimates = _estimates(rng)
        observer = extended_law(MODEL, GAINS, EXTENSION, state, reference, estimates,
                                'backstepping_observer')
        predictive = predictive_law(MODEL, GAINS, EXTENSION, state, reference,
                                    (state, reference, 0.0), estimates)
        assert _relative(predictive[0], observer[0]) < 1e-12
        assert _relative(predictive[1], observer[1]) < 1e-9


def test_law_runs_ahead_but_the_memory_moves_with_the_errors_at_t_k():
    rng = np.random.default_rng(11)
    horizon = 5e-4
    for state in _states(30, seed=12):
        polynomial = PolynomialReference.random(rng, MODEL)
        t = rng.uniform(0.0, 0.1)
        reference, later = polynomial.sample(t), polynomial.sample(t + horizon)
        estimates = _estimates(rng)
        law_model = AdaptedModel(MODEL, estimates.flow_ratio, estimates.load_force)
        ahead = predicted_state(law_model, state, rng.uniform(-30.0, 30.0), horizon)
        output, rates = predictive_law(MODEL, GAINS, EXTENSION, state, reference,
                                       (ahead, later, horizon), estimates)
        error = reference[0] - state[0]
        at_ahead = extended_law(
            MODEL, GAINS, EXTENSION, ahead, later,
            estimates._replace(error_integral=estimates.error_integral + horizon * error),
            'backstepping_observer')[0]
        at_now = extended_law(MODEL, GAINS, EXTENSION, state, reference, estimates,
                              'backstepping_observer')[1]
        assert _relative(output, at_ahead) < 1e-12
        assert rates.error_integral == error
        assert rates.flow_ratio == pytest.approx(at_now.flow_ratio, rel=1e-9, abs=1e-15)
        assert rates.load_force == 0.0 and rates.friction == 0.0


HOLD_SINE = Sine(amplitude=0.01, frequency=1.0, offset=0.15, ramp_time=0.0)


def _hold_errors(predict, passes=1, steps=150, period=1e-3, with_lyapunov=False):
    """Run the law sampled with a zero-order hold on the matched model.

    Returns, per step, |u_k - u(t_k + T/2)|: the held command against the continuous law at
    the middle of the hold on the true trajectory (same memory, epsilon carried by T/2 e);
    with ``with_lyapunov`` also V (60) at each sample and at the middle of its hold.
    """
    start = HOLD_SINE.sample(0.0)
    state = ModelState(start[0], start[1], *holding_pressures(MODEL), 0.0, 0.0)
    estimates = Estimates(0.0, MODEL.load_force, 1.0, 0.0)
    previous_force, errors, lyapunov = MODEL.spool_stiffness * state.spool_position, [], []
    half = 0.5 * period
    for k in range(steps):
        t = k * period
        reference = HOLD_SINE.sample(t)
        ahead = (predicted_state(MODEL, state, previous_force, half),
                 HOLD_SINE.sample(t + half), half) if predict else None
        output, rates = predictive_law(MODEL, GAINS, EXTENSION, state, reference, ahead,
                                       estimates)
        limit = MODEL.solenoid_force_limit
        force = min(max(output.force, -limit), limit)
        for _ in range(passes - 1):  # again, the spool under the command it computed
            ahead = (predicted_state(MODEL, state, force, half), ahead[1], half)
            output, rates = predictive_law(MODEL, GAINS, EXTENSION, state, reference, ahead,
                                           estimates)
            force = min(max(output.force, -limit), limit)
        middle = solve_ivp(lambda _, y, f=force: model_vector_field(MODEL, y, f), (0.0, half),
                           state, method='DOP853', rtol=1e-11).y[:, -1]
        error = reference[0] - state[0]
        at_middle = extended_law(
            MODEL, GAINS, EXTENSION, ModelState(*middle), HOLD_SINE.sample(t + half),
            estimates._replace(error_integral=estimates.error_integral + half * error),
            'backstepping_observer')[0]
        continuous = at_middle.force
        errors.append(abs(force - continuous))
        lyapunov.append((extended_law(MODEL, GAINS, EXTENSION, state, reference, estimates,
                                      'backstepping_observer')[0].lyapunov,
                         at_middle.lyapunov))
        state = ModelState(*solve_ivp(lambda _, y, f=force: model_vector_field(MODEL, y, f),
                                      (0.0, period), state, method='DOP853',
                                      rtol=1e-11).y[:, -1])
        estimates = estimates._replace(
            error_integral=estimates.error_integral + period * rates.error_integral,
            flow_ratio=estimates.flow_ratio + period * rates.flow_ratio)
        previous_force = force
    if with_lyapunov:
        return np.array(errors[20:]), np.array(lyapunov)
    return np.array(errors[20:])


def test_held_command_is_the_continuous_law_at_the_middle_of_the_hold():
    """On the matched model: the prediction removes most of the hold's half-period delay."""
    plain, once, twice = (np.sqrt(np.mean(_hold_errors(*a) ** 2))
                          for a in ((False,), (True, 1), (True, 2)))
    # a sixth with the spool predicted under the previous command; a second pass, under the
    # command the first computed, a tenth of that again
    assert once < 0.25 * plain
    assert twice < 0.2 * once


def test_sampled_lyapunov_function_is_ultimately_bounded():
    """V at the samples falls from its start and stays down (uniformly ultimately bounded).

    Not lower than without the prediction: on the matched model with the true state and no
    current lag, V after the transient is 2.5 times the unpredicted loop's (docs/paper.md).
    """
    _, plain = _hold_errors(False, with_lyapunov=True)
    _, predicted = _hold_errors(True, 2, with_lyapunov=True)
    start = predicted[0, 0]
    assert start == plain[0, 0]
    assert np.max(predicted[50:, 0]) < 1e-3 * start
    assert np.max(predicted[100:, 0]) <= 1.2 * np.max(predicted[50:100, 0])


# The compiled form ----------------------------------------------------------------------------

def _close(compiled, plain):
    """Each float of a (BacksteppingOutput, Estimates) pair agrees with the plain one."""
    return all(value == pytest.approx(expected, rel=1e-9, abs=1e-15)
               for part, plain_part in zip(compiled, plain, strict=True)
               for value, expected in zip(part, plain_part, strict=True))


def test_the_compiled_predictive_law_is_the_plain_one_along_a_run(monkeypatch):
    """What the controller runs, one numba call a step, gives the plain evaluation's floats.

    Every step of a closed-loop run on the default rig (two passes, the memory moving) is
    evaluated again by predictive_evaluation, plain Python, on the same inputs.
    """
    record = REGISTRY['backstepping_predictive']
    steps = []

    def evaluate(inputs, estimates, state, reference, time):
        compiled = record.evaluate(inputs, estimates, state, reference, time)
        horizon = 0.5 * inputs.period + inputs.extension.prediction_lead
        plain = predictive_evaluation(
            inputs.model, inputs.gains, inputs.extension, state, reference,
            inputs.reference.sample(time + horizon), horizon, estimates,
            inputs.estimator.spool.applied_force, inputs.estimator.options.current_time_constant)
        steps.append((compiled, plain))
        return compiled

    monkeypatch.setitem(laws.REGISTRY, 'backstepping_predictive',
                        replace(record, evaluate=evaluate))
    trajectory = Scenario(law='backstepping_predictive').run(0.4)
    assert len(steps) == len(trajectory.time)
    assert np.ptp(trajectory.status_signal('law_force')) > 1.0  # the loop works
    assert np.ptp([rates.flow_ratio for (_, rates), _ in steps]) > 0.0  # theta-hat moves
    assert all(_close(compiled, plain) for compiled, plain in steps)


_LOW, _HIGH = guarded_pressure_span(MODEL)


@pytest.mark.parametrize('state', [
    ModelState(1e-4, -1.0, 3e6, 3e6, 0.0, 0.0),  # the piston would leave the cylinder
    # a chamber would empty below PT: plain Python's square root refuses the prediction
    ModelState(0.15, 0.5, 1.0001 * _LOW, 0.9999 * _HIGH, 3e-4, 0.0),
], ids=['stroke', 'pressure'])
def test_a_prediction_out_of_the_domain_gives_the_observer_law_compiled_too(state):
    reference, ahead = SINE.sample(0.3), SINE.sample(0.3005)
    estimates = Estimates(1e-6, MODEL.load_force + 50.0, 1.05, 0.0)
    inputs = (state, reference, ahead, 5e-4, estimates, 2.0, 2e-4)
    plain = predictive_evaluation(MODEL, GAINS, EXTENSION, *inputs)
    assert _close(CompiledPredictiveLaw(MODEL, GAINS, EXTENSION)(*inputs), plain)
    observer = predictive_law(MODEL, GAINS, EXTENSION, state, reference, None, estimates)
    assert _close(plain, observer)


# The estimator's model-trusting options ------------------------------------------------------

def test_kalman_spool_gain_solves_the_riccati_equation_and_is_stable():
    density, noise, period = 0.03, 1e-6, 1e-3
    observer = AxisObserver(MODEL.spool_mass, MODEL.spool_stiffness, MODEL.spool_damping,
                            period, 600.0, 2e-4, (density, noise))
    phi, gain = observer.transition, observer.gain
    output = np.array([1.0, 0.0, 0.0])
    process = np.diag([0.0, 0.0, density ** 2 * period])
    # the prior P behind the gain: P = Phi (P - L C P) Phi^T + Q with L = P C^T / (C P C^T + R)
    from scipy.linalg import solve_discrete_are
    prior = solve_discrete_are(phi.T, output[:, None], process, np.array([[noise ** 2]]))
    assert np.allclose(gain, prior @ output / (output @ prior @ output + noise ** 2),
                       rtol=1e-10)
    posterior = prior - np.outer(gain, output @ prior)
    spread = np.sqrt(np.diag(prior))
    residual = (phi @ posterior @ phi.T + process - prior) / np.outer(spread, spread)
    assert np.max(np.abs(residual)) < 1e-6
    closed = np.abs(np.linalg.eigvals((np.eye(3) - np.outer(gain, output)) @ phi))
    spool_mode = np.abs(np.linalg.eigvals(phi[:2, :2]))
    # the spool keeps its own modes; the disturbance is taken up slowly (~2.4 rad/s), stably
    assert np.allclose(np.sort(closed)[:2], spool_mode, rtol=1e-2)
    assert 0.99 < np.max(closed) < 1.0
    # far less trust in the LVDT than the pole placement at 600 rad/s
    placed = AxisObserver(MODEL.spool_mass, MODEL.spool_stiffness, MODEL.spool_damping,
                          period, 600.0, 2e-4)
    assert gain[1] < 0.2 * placed.gain[1]
    assert np.array_equal(StateEstimator(MODEL, period).spool.gain, placed.gain)


def _at_rest():
    pressures = holding_pressures(MODEL)
    return Measurement(0.15, 0.0, *pressures, 0.0)


@pytest.mark.parametrize('correction', [0.5, 0.15])
def test_pressure_filter_divides_white_noise_at_rest(correction):
    """At least by sqrt((2 - l) / l): the chambers' own stiffness only adds to it."""
    rest = _at_rest()
    rng = np.random.default_rng(13)
    raw = StateEstimator(MODEL, 1e-3)
    filtered = StateEstimator(MODEL, 1e-3, EstimatorOptions(pressure_correction=correction))
    seen, passed = [], []
    for _ in range(4000):
        noisy = rest._replace(piston_pressure=rest.piston_pressure + 1e4 * rng.normal(),
                              rod_pressure=rest.rod_pressure + 1e4 * rng.normal())
        passed.append(raw.update(noisy, 0.0).piston_pressure - noisy.piston_pressure)
        seen.append(filtered.update(noisy, 0.0).piston_pressure - rest.piston_pressure)
    assert max(abs(v) for v in passed) == 0.0  # l = 1: the measurement as it is
    expected = 1e4 * np.sqrt(correction / (2.0 - correction))
    assert 0.5 * expected < np.std(seen[500:]) < 1.1 * expected


def test_pressure_filter_follows_the_model_of_a_moving_plant():
    """On the matched plant, noise-free, the filtered pressures stay on the true ones."""
    scenario = Scenario(law='backstepping_observer',
                        estimator=EstimatorOptions(pressure_correction=0.15,
                                                   current_time_constant=0.0),
                        plant=replace(Scenario().plant, matched=True),
                        sensors=SensorOptions.ideal())
    controller, plant, sensors = scenario.build()
    worst = 0.0
    for k in range(400):
        measurement = sensors.measure(plant.state)
        status = controller.step(k * 1e-3, measurement)
        if k > 50:
            estimate = controller._last_state.piston_pressure
            worst = max(worst, abs(estimate - plant.state.piston_pressure))
        plant.advance(status.force, 1e-3)
    assert worst < 2e3  # Pa, against 1e5 Pa swings of the pressure


def test_predictive_law_beats_the_observer_law_on_the_default_plant():
    """Both on the same estimator: what differs is the prediction, and without it they tie."""
    estimator = EstimatorOptions(**REGISTRY['backstepping_predictive'].estimator_options)

    def rms(law):
        trajectory = Scenario(law=law, estimator=estimator).run(2.5)
        selected = trajectory.time > 1.0
        return float(np.sqrt(np.mean(trajectory.tracking_error[selected] ** 2)))

    assert rms('backstepping_predictive') < 0.85 * rms('backstepping_observer')


def test_estimator_options_are_validated():
    with pytest.raises(ValueError, match='pressure_correction'):
        EstimatorOptions(pressure_correction=1.5)
    with pytest.raises(ValueError, match='spool_drift_density'):
        EstimatorOptions(spool_drift_density=-1.0)
    with pytest.raises(ValueError, match='prediction_lead'):
        ExtensionGains(prediction_lead=-1e-3)
    with pytest.raises(ValueError, match='prediction_passes'):
        ExtensionGains(prediction_passes=0)
