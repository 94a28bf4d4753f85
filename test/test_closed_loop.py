"""Theorem 1 along a simulated trajectory of the matched model, in continuous time.

The model (5), (9), (17), (18) is integrated under the weighted law with a tight-tolerance
integrator.  Along the trajectory the closed-loop error equations (36), (41), (54), (57) must
hold, V must fall as (63) says and |e| must stay under the corrected bound (58).
"""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from hydro_backstepping.core.backstepping import BacksteppingGains, evaluate_law, holding_pressures
from hydro_backstepping.core.conditions import tracking_error_bound
from hydro_backstepping.core.model import ModelState, model_vector_field
from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.core.reference import Sine

from support.law_checks import ComplexSine, ComplexStep

MODEL = ModelParameters()
GAINS = BacksteppingGains.from_rates(MODEL)
SINE = Sine(amplitude=0.02, frequency=2.0, offset=0.152, phase=0.3, ramp_time=0.0)

# A 2 mm initial error and a sine already under way: every backstepping error starts nonzero.
REFERENCE = ComplexSine(SINE)
DURATION = 0.06


def test_check_reference_is_the_package_sine():
    """The numpy sine used for complex steps is the package's Sine."""
    for t in np.linspace(0.0, 1.0, 7):
        assert REFERENCE.sample(t) == pytest.approx(SINE.sample(t), rel=1e-12, abs=1e-15)


def _closed_loop(t, state):
    u = evaluate_law(MODEL, GAINS, state, REFERENCE.sample(t)).force
    return model_vector_field(MODEL, state, u)


@pytest.fixture(scope='module')
def trajectory():
    start = ModelState(0.15, 0.0, *holding_pressures(MODEL, 2.699e6 / MODEL.supply_pressure),
                       0.0, 0.0)
    scale = np.array([1e-3, 1e-2, 1e6, 1e6, 1e-4, 1e-2])
    solution = solve_ivp(_closed_loop, (0.0, DURATION), start, method='DOP853', rtol=1e-12,
                         atol=1e-13 * scale, dense_output=True)
    assert solution.success, solution.message
    return solution


def _errors(state, t):
    out = evaluate_law(MODEL, GAINS, state, REFERENCE.sample(t))
    return np.array([out.filtered_error, out.force_error, out.spool_function_error,
                     out.spool_velocity_error])


def _closed_loop_rates(errors, state):
    """Right-hand sides of the weighted (36), (41), (54), (57)."""
    r, eta_f, eta_z, eta_1 = errors
    zeta = evaluate_law(MODEL, GAINS, state, (0.15, 0, 0, 0, 0, 0)).zeta
    beta_zeta = MODEL.bulk_modulus * zeta
    g = GAINS
    return np.array([
        (eta_f - g.k1 * r) / MODEL.load_mass,  # (36)
        eta_z - g.k2 * eta_f - r / g.force_weight,  # (41)
        beta_zeta * eta_1 - g.k3 * eta_z - g.force_weight / g.spool_weight * eta_f,  # (54)
        -g.spool_weight / g.velocity_weight * beta_zeta * eta_z - g.k4 * eta_1,  # (57)
    ])


def _residual(rate, expected, errors, state):
    """Relative residual: the mismatch over the size of the largest term of each equation."""
    r, eta_f, eta_z, eta_1 = np.abs(errors)
    g = GAINS
    beta_zeta = MODEL.bulk_modulus * evaluate_law(MODEL, GAINS, state, (0.15,) + (0,) * 5).zeta
    terms = np.array([
        max(eta_f, g.k1 * r) / MODEL.load_mass,
        max(eta_z, g.k2 * eta_f, r / g.force_weight),
        max(beta_zeta * eta_1, g.k3 * eta_z, g.force_weight / g.spool_weight * eta_f),
        max(g.spool_weight / g.velocity_weight * beta_zeta * eta_z, g.k4 * eta_1),
    ])
    return np.abs(rate - expected) / terms


def test_error_equations_hold_at_every_state_of_the_trajectory(trajectory):
    """Complex-step rates of (r, eta_f, eta_z, eta_1) along the closed-loop field."""
    with ComplexStep() as cs:
        for t in np.linspace(0.0, DURATION, 61):
            state = trajectory.sol(t)
            errors = _errors(state, t)
            velocity = _closed_loop(t, state)
            rate = cs.rate(lambda s, tt: _errors(s, tt), state, velocity, t)
            residual = _residual(rate, _closed_loop_rates(errors, state), errors, state)
            assert residual.max() < 1e-6, f't = {t}: residuals {residual}'


def test_error_equations_hold_along_the_integrated_trajectory(trajectory):
    """Finite differences of the errors on the integrated trajectory match (36)-(57)."""
    step = 2e-5
    for t in np.linspace(5 * step, DURATION - 5 * step, 25):
        samples = [_errors(trajectory.sol(t + k * step), t + k * step) for k in (-2, -1, 1, 2)]
        rate = (samples[0] - 8 * samples[1] + 8 * samples[2] - samples[3]) / (12 * step)
        state = trajectory.sol(t)
        errors = _errors(state, t)
        residual = _residual(rate, _closed_loop_rates(errors, state), errors, state)
        assert residual.max() < 1e-6, f't = {t}: residuals {residual}'


def test_lyapunov_function_falls_as_eq_63_says(trajectory):
    """V-dot = -k1 r^2 - k2 c_f eta_f^2 - k3 c_z eta_z^2 - k4 c_1 eta_1^2 <= -min(k) |Psi_w|^2."""
    g = GAINS
    times = np.linspace(0.0, DURATION, 121)
    values = []
    for t in times:
        out = evaluate_law(MODEL, g, trajectory.sol(t), REFERENCE.sample(t))
        r, eta_f, eta_z, eta_1 = (out.filtered_error, out.force_error, out.spool_function_error,
                                  out.spool_velocity_error)
        dissipation = (g.k1 * r ** 2 + g.k2 * g.force_weight * eta_f ** 2
                       + g.k3 * g.spool_weight * eta_z ** 2
                       + g.k4 * g.velocity_weight * eta_1 ** 2)
        weighted_norm = (r ** 2 + g.force_weight * eta_f ** 2 + g.spool_weight * eta_z ** 2
                         + g.velocity_weight * eta_1 ** 2)
        assert dissipation >= min(g.k1, g.k2, g.k3, g.k4) * weighted_norm
        values.append((out.lyapunov, dissipation))
    lyapunov, dissipation = np.array(values).T
    assert lyapunov[0] > 0.0 and np.all(np.diff(lyapunov) < 0.0)
    # V(t) - V(0) = -integral of the dissipation (trapezoid on a fine grid)
    fine = np.linspace(0.0, DURATION, 4001)
    v_fine, d_fine = np.array([
        (o.lyapunov, g.k1 * o.filtered_error ** 2 + g.k2 * g.force_weight * o.force_error ** 2
         + g.k3 * g.spool_weight * o.spool_function_error ** 2
         + g.k4 * g.velocity_weight * o.spool_velocity_error ** 2)
        for o in (evaluate_law(MODEL, g, trajectory.sol(t), REFERENCE.sample(t)) for t in fine)
    ]).T
    integral = np.sum(0.5 * (d_fine[1:] + d_fine[:-1]) * np.diff(fine))
    assert v_fine[-1] - v_fine[0] == pytest.approx(-integral, rel=1e-4)


def test_tracking_error_stays_under_the_exponential_bound(trajectory):
    """|e(t)| <= the corrected bound (58) from e(0) and V(0), and it decays."""
    start = evaluate_law(MODEL, GAINS, trajectory.sol(0.0), REFERENCE.sample(0.0))
    times = np.linspace(0.0, DURATION, 301)
    error = np.array([abs(REFERENCE.sample(t)[0] - trajectory.sol(t)[0]) for t in times])
    bound = tracking_error_bound(MODEL, GAINS, start.tracking_error, start.lyapunov, times)
    assert np.all(error <= bound * (1 + 1e-9) + 1e-12)
    assert error[0] == pytest.approx(2e-3 + 0.02 * np.sin(0.3), rel=1e-9)
    assert error[-1] < 1e-3 * error[0]
