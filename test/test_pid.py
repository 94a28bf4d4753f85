"""PID baseline: each term against hand computations, the filter's closed form, anti-windup."""

import math

import numpy as np
import pytest
from scipy.optimize import fsolve
from scipy.signal import lsim

from hydro_backstepping.core.model import ModelState
from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.core.pid import (
    PidGains,
    PositionPid,
    feedforward_gains,
    nominal_velocity_gains,
)

MODEL = ModelParameters()
PERIOD = 1.0e-3
OFF = {'proportional': 0.0, 'integral': 0.0, 'derivative': 0.0, 'derivative_filter_time': 0.0,
       'velocity_feedforward': 0.0, 'acceleration_feedforward': 0.0}


def at(position):
    """Return a model state with the piston at ``position`` [m] (other fields unused)."""
    return ModelState(position, 0.0, 3.0e6, 3.0e6, 0.0, 0.0)


def hold(position, velocity=0.0, acceleration=0.0):
    """Return a reference sample at ``position`` [m]."""
    return (position, velocity, acceleration, 0.0, 0.0, 0.0)


def pid_with(**gains):
    return PositionPid(MODEL, PidGains(**{**OFF, **gains}), PERIOD)


def test_proportional_term():
    pid = pid_with(proportional=1500.0)
    assert pid.update(at(0.150), hold(0.152)) == pytest.approx(1500.0 * 0.002, rel=1e-12)
    assert pid.update(at(0.150), hold(0.147)) == pytest.approx(-1500.0 * 0.003, rel=1e-12)


def test_integral_term_is_the_rectangle_sum():
    pid = pid_with(integral=4.0e4)
    errors = [0.001, 0.002, -0.0005, 0.0, 0.003]
    total = 0.0
    for error in errors:
        total += error
        assert pid.update(at(0.1), hold(0.1 + error)) == pytest.approx(
            4.0e4 * PERIOD * total, rel=1e-9, abs=1e-12)
    assert pid.integral_term == pytest.approx(4.0e4 * PERIOD * sum(errors), rel=1e-9)


def test_unfiltered_derivative_is_the_backward_difference_without_a_first_step_kick():
    pid = pid_with(derivative=30.0)
    assert pid.update(at(0.1), hold(0.105)) == 0.0  # no previous error: no kick
    assert pid.update(at(0.1), hold(0.1052)) == pytest.approx(30.0 * 0.0002 / PERIOD, rel=1e-9)
    assert pid.update(at(0.1001), hold(0.1052)) == pytest.approx(
        30.0 * -0.0001 / PERIOD, rel=1e-9)


def test_derivative_filter_follows_the_continuous_ramp_response_exactly():
    tf, slope, kd = 4.0e-3, 0.02, 25.0  # Tf [s], error rate [m/s], Kd [N*s/m]
    pid = pid_with(derivative=kd, derivative_filter_time=tf)
    for k in range(40):
        output = pid.update(at(0.1), hold(0.1 + slope * k * PERIOD))
        # Tf D' + D = e' for e = c t from rest: D = c (1 - exp(-t / Tf)).
        assert output == pytest.approx(kd * slope * (1.0 - math.exp(-k * PERIOD / tf)),
                                       rel=1e-9, abs=1e-12)


def test_derivative_filter_matches_the_continuous_filter_on_a_piecewise_linear_error():
    tf, kd = 2.5e-3, 12.0
    pid = pid_with(derivative=kd, derivative_filter_time=tf)
    rng = np.random.default_rng(3)
    errors = np.cumsum(rng.normal(0.0, 1e-4, 200))
    times = np.arange(errors.size) * PERIOD
    outputs = [pid.update(at(0.0), hold(e)) for e in errors]
    # Kd s / (Tf s + 1) driven by the linearly interpolated samples, from rest at e[0].
    _, expected, _ = lsim(([kd, 0.0], [tf, 1.0]), errors - errors[0], times)
    np.testing.assert_allclose(outputs, expected, rtol=1e-6, atol=1e-9 * np.abs(expected).max())


def test_feedforward_terms_with_a_gain_for_each_direction():
    pid = pid_with(velocity_feedforward=52.0, velocity_feedforward_asymmetry=0.04,
                   acceleration_feedforward=0.8)
    assert pid.update(at(0.1), hold(0.1, 0.12, -0.5)) == pytest.approx(
        52.0 * 0.96 * 0.12 + 0.8 * -0.5, rel=1e-12)
    assert pid.update(at(0.1), hold(0.1, -0.12, 0.5)) == pytest.approx(
        52.0 * 1.04 * -0.12 + 0.8 * 0.5, rel=1e-12)
    assert pid.update(at(0.1), hold(0.1, 0.0, 0.0)) == 0.0


def test_feedforward_gains_reproduce_the_nominal_valve_gains():
    extending, retracting = nominal_velocity_gains(MODEL)
    gains = PidGains(**feedforward_gains(MODEL))
    assert gains.velocity_feedforward * (1.0 - gains.velocity_feedforward_asymmetry) == (
        pytest.approx(extending, rel=1e-12))
    assert gains.velocity_feedforward * (1.0 + gains.velocity_feedforward_asymmetry) == (
        pytest.approx(retracting, rel=1e-12))
    assert gains.acceleration_feedforward == pytest.approx(
        gains.velocity_feedforward * MODEL.spool_damping / MODEL.spool_stiffness, rel=1e-12)
    # The default asymmetry is the default model's, so setting Kv alone is enough there.
    assert PidGains().velocity_feedforward_asymmetry == pytest.approx(
        gains.velocity_feedforward_asymmetry, abs=1e-4)


@pytest.mark.parametrize(('output_limit', 'applied'), [(100.0, 60.0), (20.0, 20.0)])
def test_output_limit_is_the_smaller_of_the_gain_and_the_solenoid_limit(output_limit, applied):
    pid = pid_with(proportional=1.0e5, output_limit=output_limit)
    assert pid.output_limit == applied
    assert pid.update(at(0.1), hold(0.2)) == applied
    assert pid.update(at(0.1), hold(0.0)) == -applied


def test_integrator_holds_while_saturated_and_releases_at_once():
    pid = pid_with(proportional=2.0e4, integral=1.0e5)
    limit = MODEL.solenoid_force_limit
    # 0.1 mm of error: 2 N proportional, the integrator grows 0.01 N per step.
    for _ in range(100):
        pid.update(at(0.1), hold(0.1001))
    below_limit = pid.integral_term
    assert below_limit == pytest.approx(100 * 1.0e5 * PERIOD * 1e-4, rel=1e-9)
    # 10 mm of error saturates the output: the integrator stops growing.
    for _ in range(500):
        assert pid.update(at(0.1), hold(0.11)) == limit
    assert pid.integral_term == below_limit
    # The error vanishes: the output is the held integrator, not a wound-up one.
    assert pid.update(at(0.1), hold(0.1)) == pytest.approx(below_limit, rel=1e-9)
    # An error of the other sign leaves the saturation in the same step.
    assert pid.update(at(0.1), hold(0.0999)) == pytest.approx(
        2.0e4 * -1e-4 + below_limit - 1.0e5 * PERIOD * 1e-4, rel=1e-9)


def naive_pi_step(kp, ki, limit, error, integral):
    """Take one PI step with no anti-windup, for comparison."""
    integral += ki * PERIOD * error
    return min(max(kp * error + integral, -limit), limit), integral


def step_overshoot(controller_step, step):
    """Drive x' = c u (a valve-fed cylinder: velocity ~ force) to x = 0.1 m + step.

    Returns the overshoot as a fraction of the step and the final position [m].
    """
    velocity_per_newton = 2.5e-3  # c [m/(s*N)]: 60 N give 0.15 m/s
    position, target = 0.1, 0.1 + step
    peak = position
    for _ in range(3000):
        force = controller_step(position, target)
        position += velocity_per_newton * force * PERIOD
        peak = max(peak, position)
    return (peak - target) / step, position


def test_clamping_anti_windup_recovers_without_overshoot():
    kp, ki = 6.0e3, 2.0e4  # closed loop s^2 + 15 s + 50 while linear: damping ratio 1.06
    limit = MODEL.solenoid_force_limit

    def clamped(x, target):
        return pid.update(at(x), hold(target))

    def naive(x, target):
        force, naive_state['integral'] = naive_pi_step(kp, ki, limit, target - x,
                                                       naive_state['integral'])
        return force

    pid = pid_with(proportional=kp, integral=ki)
    linear, _ = step_overshoot(clamped, 0.001)  # 6 N at most: never saturates
    pid.reset()
    saturated, final = step_overshoot(clamped, 0.05)  # saturated for about 0.3 s
    naive_state = {'integral': 0.0}
    wound_up, _ = step_overshoot(naive, 0.05)
    assert final == pytest.approx(0.15, abs=1e-6)
    # The PI zero overshoots by itself (12.5 % here); the held integrator adds nothing to it,
    # whereas the same loop without anti-windup overshoots by 40 %.
    assert linear == pytest.approx(0.125, abs=0.005)
    assert saturated < 0.5 * linear
    assert wound_up > 0.3


def test_swap_gains_is_whole_and_bumpless():
    pid = pid_with(proportional=1.0e4, integral=1.0e5)
    for _ in range(50):
        pid.update(at(0.1), hold(0.1002))
    held = pid.integral_term
    pid.swap_gains(PidGains(**{**OFF, 'proportional': 3.0e4, 'integral': 5.0e5,
                               'output_limit': 30.0}))
    assert pid.gains.integral == 5.0e5
    assert pid.output_limit == 30.0
    # With zero error the output is the integrator force, unchanged by the new Ki.
    assert pid.update(at(0.1), hold(0.1)) == pytest.approx(held, rel=1e-12)
    with pytest.raises(ValueError, match='gains must be a PidGains, got dict'):
        pid.swap_gains({'proportional': 1.0})


def test_reset_forgets_the_history():
    pid = pid_with(integral=1.0e5, derivative=10.0, derivative_filter_time=2e-3)
    for k in range(20):
        pid.update(at(0.1), hold(0.1 + 1e-5 * k))
    pid.reset()
    assert pid.integral_term == 0.0
    assert pid.update(at(0.1), hold(0.1)) == 0.0


@pytest.mark.parametrize(('field', 'value', 'message'), [
    ('proportional', -1.0, r'proportional = -1.0 N/m is outside its allowed range \[0, 1e\+08\]'),
    ('derivative_filter_time', 2.0, r'derivative_filter_time = 2.0 s is outside'),
    ('integral', math.nan, r'integral = nan N/\(m\*s\)'),
    ('output_limit', 'max', r'output_limit must be a number in N'),
])
def test_invalid_gains_are_rejected(field, value, message):
    with pytest.raises(ValueError, match=message):
        PidGains(**{field: value})


def test_invalid_period_is_rejected():
    with pytest.raises(ValueError, match=r'period = 0.0 s must be in \(0, 1\] s'):
        PositionPid(MODEL, PidGains(), 0.0)


def steady_flow_force_per_velocity(model, velocity):
    """Solve the true orifice equations (14)-(15) for steady motion; return u / x' [N*s/m]."""
    ps, pt = model.supply_pressure, model.tank_pressure
    force = model.load_force + model.load_damping * velocity

    def residuals(unknowns):
        spool_mm, piston_mpa, rod_mpa = unknowns
        z, pp, pr = spool_mm * 1e-3, piston_mpa * 1e6, rod_mpa * 1e6
        if velocity > 0:
            piston_flow = model.piston_flow_gain * z * math.sqrt(ps - pp)
            rod_flow = model.rod_flow_gain * z * math.sqrt(pr - pt)
        else:
            piston_flow = model.piston_flow_gain * z * math.sqrt(pp - pt)
            rod_flow = model.rod_flow_gain * z * math.sqrt(ps - pr)
        return [(piston_flow - model.piston_area * velocity) * 1e6,
                (rod_flow - model.rod_side_area * velocity) * 1e6,
                (pp * model.piston_area - pr * model.rod_side_area - force) / 100.0]

    spool_mm, _, _ = fsolve(residuals, [0.001 * np.sign(velocity), 3.0, 3.5], xtol=1e-13)
    return model.spool_stiffness * spool_mm * 1e-3 / velocity  # spring balance ks z = u


def test_nominal_velocity_gains_solve_the_steady_orifice_equations():
    extending, retracting = nominal_velocity_gains(MODEL)
    # The gains are the small-velocity limits (load damping bL x' not yet felt).
    assert extending == pytest.approx(steady_flow_force_per_velocity(MODEL, 1e-5), rel=1e-5)
    assert retracting == pytest.approx(steady_flow_force_per_velocity(MODEL, -1e-5), rel=1e-5)
    assert extending == pytest.approx(50.43, abs=0.01)
    assert retracting == pytest.approx(54.00, abs=0.01)
