"""The integral, adaptive and observer laws, verified as the paper's law is.

- Every hand-written derivative of the augmented first step (integral, compensation) and of the
  steps above it, on the adapted model, agrees with complex steps along the vector field
  (epsilon-dot = e, estimates held: certainty equivalence is what the law computes).
- Along a matched-model trajectory under the integral law the closed loop (36), (41), (54),
  (57) holds and V falls as (63) says.
- Under the adaptive law on a plant whose flow gains are 1.2 times the model's, the first two
  steps obey (36) and (41) with the theta-tilde term, and the update law cancels it in V_a.
"""

from dataclasses import replace
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from hydro_backstepping.core.backstepping import (
    BacksteppingGains,
    force_step,
    holding_pressures,
    model_signals,
    operating_point_zeta,
    piston_step,
    spool_step,
)
from hydro_backstepping.core.capability import widest_opening
from hydro_backstepping.core.estimation import EstimatorOptions
from hydro_backstepping.core.extended_laws import (
    AdaptedModel,
    Estimates,
    ExtensionGains,
    extended_law,
    friction_shape,
    initial_estimates,
)
from hydro_backstepping.core.laws import LAWS
from hydro_backstepping.core.model import ModelState, model_vector_field
from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.core.pid import PidGains
from hydro_backstepping.core.reference import Sine
from hydro_backstepping.core.tracking_controller import TrackingController
from hydro_backstepping.sim.plant import PistonFriction, PlantTruth
from hydro_backstepping.sim.simulation import Scenario, simulate

from support.law_checks import (
    ComplexSine,
    ComplexStep,
    PolynomialReference,
    assert_close,
    random_states,
)

MODEL = ModelParameters()
GAINS = BacksteppingGains.from_rates(MODEL)
EXTENSION = ExtensionGains()


def test_every_extended_law_is_a_law():
    assert {'backstepping_integral', 'backstepping_adaptive', 'backstepping_observer'} < set(
        LAWS)
    assert LAWS[0] == 'backstepping'


def test_friction_shape_derivatives_match_complex_step_in_time():
    rng = np.random.default_rng(3)
    with ComplexStep() as cs:
        for _ in range(50):
            reference = PolynomialReference.random(rng, MODEL)
            t = rng.uniform(0.0, 0.3)
            shape = np.array(friction_shape(reference.sample(t), 0.5))
            rate = cs.rate(lambda s, tt, ref=reference: friction_shape(ref.sample(tt), 0.5),
                           (), (), t)
            assert_close(shape[1:], rate[:3], 1e-9, 'S derivatives')


def _steps(model, gains, reference, kappa, friction):
    """Return the design steps of an extended law, the memory epsilon a seventh state."""
    def evaluate(augmented, t):
        state, epsilon = augmented[:6], augmented[6]
        sample = reference.sample(t)
        compensation = tuple(friction * value for value in friction_shape(sample, 0.5))
        signals = model_signals(model, state)
        piston = piston_step(model, gains, signals, sample, (kappa, epsilon), compensation)
        force = force_step(gains, signals, piston)
        spool = spool_step(model, gains, signals, state, force)
        return {'r': piston.filtered_error, 'Fd': piston.desired_force,
                'eta_f': force.force_error, 'fd': force.desired_spool_function,
                'eta_z': spool.spool_function_error, 'zd': spool.desired_spool_velocity}
    return evaluate


CHAINS = [('r', 0, 1), ('r', 1, 2), ('r', 2, 3), ('Fd', 0, 1), ('Fd', 1, 2), ('Fd', 2, 3),
          ('eta_f', 0, 1), ('eta_f', 1, 2), ('fd', 0, 1), ('fd', 1, 2), ('eta_z', 0, 1),
          ('zd', 0, 1)]


@pytest.mark.parametrize(('flow_ratio', 'load_force', 'friction'), [
    (1.0, MODEL.load_force, 0.0), (1.3, 650.0, 120.0), (0.7, -300.0, 40.0)])
def test_extended_derivatives_match_complex_step_along_the_adapted_model(
        flow_ratio, load_force, friction):
    """With the estimates held, every derivative is the rate along the adapted model."""
    model = AdaptedModel(MODEL, flow_ratio, load_force)
    rng = np.random.default_rng(11)
    with ComplexStep() as cs:
        for state in random_states(MODEL, 150, seed=12):
            reference = PolynomialReference.random(rng, MODEL)
            evaluate = _steps(model, GAINS, reference, 2.0e4, friction)
            t = rng.uniform(0.0, 0.1)
            epsilon = rng.uniform(-1e-4, 1e-4)
            augmented = (*state, epsilon)
            values = evaluate(augmented, t)
            error = reference.sample(t)[0] - state[0]
            velocity = (*model_vector_field(model, state, rng.uniform(-60.0, 60.0)), error)
            for name, quantity, derivative in CHAINS:
                rate = cs.rate(
                    lambda s, tt, n=name, q=quantity, f=evaluate: f(s, tt)[n][q],
                    augmented, velocity, t)
                assert_close(values[name][derivative], rate, 1e-8, f'{name}[{quantity}]-dot')


def test_adapted_model_scales_the_flow_gains_and_sets_the_load_only():
    adapted = AdaptedModel(MODEL, 1.25, 700.0)
    assert adapted.piston_flow_gain == pytest.approx(1.25 * MODEL.piston_flow_gain)
    assert adapted.rod_flow_gain == pytest.approx(1.25 * MODEL.rod_flow_gain)
    assert adapted.load_force == 700.0
    assert adapted.bulk_modulus == MODEL.bulk_modulus and adapted.load_mass == MODEL.load_mass


# Closed loop of the matched model, continuous time ------------------------------------------

SINE = Sine(amplitude=0.02, frequency=2.0, offset=0.152, phase=0.3, ramp_time=0.0)
REFERENCE = ComplexSine(SINE)
DURATION = 0.06
START = ModelState(0.15, 0.0, *holding_pressures(MODEL, 2.699e6 / MODEL.supply_pressure),
                   0.0, 0.0)
SCALE = np.array([1e-3, 1e-2, 1e6, 1e6, 1e-4, 1e-2, 1e-5, 1e-2])


def _memory(augmented):
    return Estimates(augmented[6], MODEL.load_force, augmented[7], 0.0)


def _law(augmented, t, law, extension):
    return extended_law(MODEL, GAINS, extension, augmented[:6], REFERENCE.sample(t),
                        _memory(augmented), law)


def _closed_loop(plant, law, extension):
    """(state, epsilon, theta-hat) rates: the plant's model under the law, its memory."""
    def rates(t, augmented):
        output, memory_rates = _law(augmented, t, law, extension)
        return (*model_vector_field(plant, augmented[:6], output.force),
                memory_rates.error_integral, memory_rates.flow_ratio)
    return rates


def _errors(augmented, t, law, extension):
    out = _law(augmented, t, law, extension)[0]
    return np.array([out.filtered_error, out.force_error, out.spool_function_error,
                     out.spool_velocity_error])


@pytest.fixture(scope='module')
def integral_trajectory():
    solution = solve_ivp(_closed_loop(MODEL, 'backstepping_integral', EXTENSION),
                         (0.0, DURATION), (*START, 0.0, 1.0), method='DOP853', rtol=1e-12,
                         atol=1e-13 * SCALE, dense_output=True)
    assert solution.success, solution.message
    return solution


def _relative(rate, expected, terms):
    return np.abs(rate - expected) / np.maximum(terms, 1e-300)


def test_integral_law_keeps_the_four_closed_loop_equations(integral_trajectory):
    g = GAINS
    law = 'backstepping_integral'
    field = _closed_loop(MODEL, law, EXTENSION)
    with ComplexStep() as cs:
        for t in np.linspace(0.0, DURATION, 31):
            augmented = integral_trajectory.sol(t)
            r, eta_f, eta_z, eta_1 = errors = _errors(augmented, t, law, EXTENSION)
            beta_zeta = MODEL.bulk_modulus * _law(augmented, t, law, EXTENSION)[0].zeta
            coupling = g.spool_weight / g.velocity_weight * beta_zeta
            expected = np.array([
                (eta_f - g.k1 * r) / MODEL.load_mass,  # (36)
                eta_z - g.k2 * eta_f - r / g.force_weight,  # (41)
                beta_zeta * eta_1 - g.k3 * eta_z - g.force_weight / g.spool_weight * eta_f,
                -coupling * eta_z - g.k4 * eta_1,  # (57)
            ])
            terms = np.array([
                max(abs(eta_f), g.k1 * abs(r)) / MODEL.load_mass,
                max(abs(eta_z), g.k2 * abs(eta_f), abs(r) / g.force_weight),
                max(beta_zeta * abs(eta_1), g.k3 * abs(eta_z),
                    g.force_weight / g.spool_weight * abs(eta_f)),
                max(coupling * abs(eta_z), g.k4 * abs(eta_1))])
            rate = cs.rate(lambda s, tt: _errors(s, tt, law, EXTENSION), augmented,
                           field(t, augmented), t)
            residual = _relative(rate, expected, terms)
            assert residual.max() < 1e-6, f't = {t}: {residual} ({errors})'


def test_integral_law_lyapunov_function_falls_as_eq_63_says(integral_trajectory):
    g = GAINS
    fine = np.linspace(0.0, DURATION, 4001)
    outputs = [_law(integral_trajectory.sol(t), t, 'backstepping_integral', EXTENSION)[0]
               for t in fine]
    lyapunov = np.array([o.lyapunov for o in outputs])
    dissipation = np.array([
        g.k1 * o.filtered_error ** 2 + g.k2 * g.force_weight * o.force_error ** 2
        + g.k3 * g.spool_weight * o.spool_function_error ** 2
        + g.k4 * g.velocity_weight * o.spool_velocity_error ** 2 for o in outputs])
    assert lyapunov[0] > 0.0 and np.all(np.diff(lyapunov) < 0.0)
    integral = np.sum(0.5 * (dissipation[1:] + dissipation[:-1]) * np.diff(fine))
    assert lyapunov[-1] - lyapunov[0] == pytest.approx(-integral, rel=1e-4)


FLOW_RATIO = 1.2  # the plant's flow gains over the model's
ADAPTING = replace(EXTENSION, load_force_rate=0.0, friction_rate=0.0, flow_ratio_rate=0.01)
PLANT = MODEL.with_changes(piston_flow_gain=FLOW_RATIO * MODEL.piston_flow_gain,
                           rod_flow_gain=FLOW_RATIO * MODEL.rod_flow_gain)


@pytest.fixture(scope='module')
def adaptive_trajectory():
    # 0.5 mm behind the reference at its speed: the wrong flow gain is what drives the errors
    x_d, v_d = REFERENCE.sample(0.0)[:2]
    start = START._replace(piston_position=x_d - 5e-4, piston_velocity=v_d)
    solution = solve_ivp(_closed_loop(PLANT, 'backstepping_adaptive', ADAPTING),
                         (0.0, DURATION), (*start, 0.0, 1.0), method='DOP853', rtol=1e-12,
                         atol=1e-13 * SCALE, dense_output=True)
    assert solution.success, solution.message
    return solution


def test_adaptive_law_first_steps_carry_exactly_the_theta_tilde_term(adaptive_trajectory):
    """(36) as it is, (41) plus theta-tilde beta_e g0 z, on a plant with 1.2 x the flow."""
    g = GAINS
    law = 'backstepping_adaptive'
    field = _closed_loop(PLANT, law, ADAPTING)
    with ComplexStep() as cs:
        for t in np.linspace(0.0, DURATION, 31):
            augmented = adaptive_trajectory.sol(t)
            r, eta_f, eta_z, _ = _errors(augmented, t, law, ADAPTING)
            theta_tilde = augmented[7] - FLOW_RATIO
            signals = model_signals(MODEL, augmented[:6])
            spool_term = MODEL.bulk_modulus * signals.spool_gain * augmented[4]  # beta_e g0 z
            rate = cs.rate(lambda s, tt: _errors(s, tt, law, ADAPTING)[:2], augmented,
                           field(t, augmented), t)
            expected = np.array([(eta_f - g.k1 * r) / MODEL.load_mass,  # (36)
                                 eta_z - g.k2 * eta_f - r / g.force_weight
                                 + theta_tilde * spool_term])  # (41) adaptive
            terms = np.array([max(abs(eta_f), g.k1 * abs(r)) / MODEL.load_mass,
                              max(abs(eta_z), g.k2 * abs(eta_f), abs(r) / g.force_weight,
                                  abs(theta_tilde * spool_term))])
            assert _relative(rate, expected, terms).max() < 1e-6, t


def test_adaptive_update_cancels_the_theta_term_in_the_lyapunov_function(adaptive_trajectory):
    """The update law leaves no theta-tilde in V_a-dot.

    d/dt (1/2 mL r^2 + 1/2 c_f eta_f^2 + theta-tilde^2 / (2 Gamma_q)) = -k1 r^2
    - k2 c_f eta_f^2 + c_f eta_f eta_z, whose last term cancels one step up.
    """
    g = GAINS
    fine = np.linspace(0.0, DURATION, 4001)
    law = 'backstepping_adaptive'
    partial, rate = [], []
    for t in fine:
        augmented = adaptive_trajectory.sol(t)
        r, eta_f, eta_z, _ = _errors(augmented, t, law, ADAPTING)
        theta_tilde = augmented[7] - FLOW_RATIO
        partial.append(0.5 * MODEL.load_mass * r ** 2 + 0.5 * g.force_weight * eta_f ** 2
                       + theta_tilde ** 2 / (2.0 * ADAPTING.flow_ratio_rate))
        rate.append(-g.k1 * r ** 2 - g.k2 * g.force_weight * eta_f ** 2
                    + g.force_weight * eta_f * eta_z)
    partial, rate = np.array(partial), np.array(rate)
    integral = np.cumsum(np.r_[0.0, 0.5 * (rate[1:] + rate[:-1]) * np.diff(fine)])
    change = partial - partial[0]
    assert np.max(np.abs(change - integral)) < 1e-4 * np.max(np.abs(change))
    assert adaptive_trajectory.sol(DURATION)[7] > 1.1  # theta-hat moved towards 1.2


# Sampled loop: memory, anti-windup, and what each law buys -----------------------------------

def _rms_after(trajectory, settle=1.0):
    selected = trajectory.time > settle
    return float(np.sqrt(np.mean(trajectory.tracking_error[selected] ** 2)))


def test_integral_removes_the_lag_a_wrong_flow_gain_leaves():
    truth = PlantTruth(piston_flow_gain=1.2, rod_flow_gain=1.2)
    plain = _rms_after(Scenario(truth=truth, law='backstepping').run(4.0))
    integral = _rms_after(Scenario(truth=truth, law='backstepping_integral').run(4.0))
    adaptive = Scenario(truth=truth, law='backstepping_adaptive')
    controller, plant, sensors = adaptive.build()
    trajectory = simulate(controller, plant, sensors, 4.0)
    assert integral < plain / 10.0
    assert _rms_after(trajectory) < integral
    assert 1.05 < controller.estimates.flow_ratio < 1.3


def test_observer_law_takes_up_friction_that_the_integral_law_does_not():
    friction = PistonFriction(coulomb=100.0)
    integral = _rms_after(Scenario(friction=friction, law='backstepping_integral').run(3.0))
    observer = _rms_after(Scenario(friction=friction, law='backstepping_observer').run(3.0))
    assert observer < integral / 2.0


def test_memory_starts_fresh_and_is_reset_by_a_restart_and_a_law_change():
    controller = TrackingController(MODEL, 'backstepping_integral', GAINS, PidGains(), SINE,
                                    EstimatorOptions(), 1e-3)
    assert controller.estimates == initial_estimates(MODEL)
    scenario = Scenario(law='backstepping_integral')
    controller, plant, sensors = scenario.build()
    for k in range(300):
        status = controller.step(k * 1e-3, sensors.measure(plant.state))
        plant.advance(status.force, 1e-3)
    assert controller.estimates.error_integral != 0.0
    controller.configure(law='backstepping_adaptive')
    assert controller.estimates == initial_estimates(MODEL)
    controller.step(0.3, sensors.measure(plant.state))
    controller.restart()
    assert controller.estimates == initial_estimates(MODEL)


def test_integral_holds_while_the_force_is_limited():
    """A reference the valve cannot follow: the integral must not wind up without bound."""
    fast = Sine(amplitude=0.05, frequency=2.0)
    scenario = Scenario(law='backstepping_integral', reference=fast)
    controller, plant, sensors = scenario.build()
    largest = 0.0
    for k in range(2000):
        status = controller.step(k * 1e-3, sensors.measure(plant.state))
        plant.advance(status.force, 1e-3)
        largest = max(largest, abs(controller.estimates.error_integral))
    # the error is at most a few mm: clamped, the integral stays at the ms * mm scale
    assert largest < 5e-3 * 0.5


def test_estimates_stay_inside_their_projection_bounds():
    tight = replace(EXTENSION, flow_ratio_rate=100.0, flow_ratio_min=0.9, flow_ratio_max=1.1,
                    friction_rate=1e7, friction_bound=50.0, load_force_rate=1e7,
                    load_force_bound=100.0)
    scenario = Scenario(law='backstepping_adaptive', extension_gains=tight,
                        truth=PlantTruth(piston_flow_gain=0.5, rod_flow_gain=0.5),
                        friction=PistonFriction(coulomb=300.0))
    controller, plant, sensors = scenario.build()
    for k in range(1500):
        status = controller.step(k * 1e-3, sensors.measure(plant.state))
        plant.advance(status.force, 1e-3)
        estimates = controller.estimates
        assert 0.9 <= estimates.flow_ratio <= 1.1
        assert 0.0 <= estimates.friction <= 50.0
        assert abs(estimates.load_force - MODEL.load_force) <= 100.0


def test_extension_gains_are_validated():
    with pytest.raises(ValueError, match='integral'):
        ExtensionGains(integral=-1.0)
    with pytest.raises(ValueError, match='flow_ratio_min'):
        ExtensionGains(flow_ratio_min=1.5)


def test_extension_defaults_follow_the_model_and_the_rate():
    """The adaptation loops scale with the law's rate and the load; one pass on a slow loop."""
    default = ExtensionGains.for_model(MODEL, 1e-3)
    assert default.integral == pytest.approx((150.0 / 1.5) ** 2)
    assert default.load_force_rate == pytest.approx(MODEL.load_mass * (0.047 * 150.0) ** 2)
    heavy = ExtensionGains.for_model(MODEL.with_changes(load_mass=80.0), 1e-3)
    assert heavy.load_force_rate == pytest.approx(4.0 * default.load_force_rate)
    # theta-tilde and eta_f form a loop of natural frequency sqrt(Gamma_q c_f) Y0 = 0.4 lambda
    gains = BacksteppingGains.default(MODEL)
    regressor = MODEL.bulk_modulus * operating_point_zeta(MODEL) * widest_opening(MODEL)
    assert math.sqrt(default.flow_ratio_rate * gains.force_weight) * regressor == \
        pytest.approx(0.4 * 150.0)
    assert [ExtensionGains.for_model(MODEL, 1.0 / rate).prediction_passes
            for rate in (250.0, 500.0, 1000.0, 2000.0)] == [1, 2, 2, 2]
