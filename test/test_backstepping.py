"""The backstepping law: hand-written derivatives, the paper's printed forms, bad input."""

from dataclasses import astuple
import math

from hypothesis import given, settings, strategies
import numpy as np
import pytest

from hydro_backstepping.core import backstepping
from hydro_backstepping.core.backstepping import (
    COUPLING_FRACTIONS,
    RATE_FRACTION,
    BacksteppingGains,
    BacksteppingTuning,
    CompiledLaw,
    backstepping_law,
    evaluate_law,
    force_step,
    holding_pressures,
    model_signals,
    piston_step,
    spool_step,
)
from hydro_backstepping.core.capability import RigFrequencies
from hydro_backstepping.core.model import (
    ModelDomainError,
    ModelState,
    guarded_pressure_span,
    leakage_flows,
    model_vector_field,
    predicted_state,
    smooth_flow,
    spool_gain,
)
from hydro_backstepping.core.parameters import ModelParameters
from hydro_backstepping.sim.simulation import Scenario

from support.law_checks import ComplexStep, PolynomialReference, assert_close, random_states

MODEL = ModelParameters()
WEIGHTED = BacksteppingGains.from_rates(MODEL)
PAPER = BacksteppingGains.paper(WEIGHTED.alpha, WEIGHTED.k1, WEIGHTED.k2, WEIGHTED.k3,
                                WEIGHTED.k4)
RTOL = 1e-8


def _steps(gains, reference):
    """All design steps at (state, t), as one flat dictionary of named signals."""
    def evaluate(state, t):
        signals = model_signals(MODEL, state)
        piston = piston_step(MODEL, gains, signals, reference.sample(t))
        force = force_step(gains, signals, piston)
        spool = spool_step(MODEL, gains, signals, state, force)
        return {
            'F': signals.force, 'N': signals.load, 'x': signals.piston,
            'P': signals.pressure_rates + signals.pressure_accelerations,
            'H': signals.chamber, 'zeta': signals.zeta, 'xi': signals.xi,
            'e': piston.error, 'r': piston.filtered_error, 'Fd': piston.desired_force,
            'eta_f': force.force_error, 'fd': force.desired_spool_function,
            'eta_z': spool.spool_function_error, 'zd': spool.desired_spool_velocity,
        }
    return evaluate


# (name, index of the quantity, index of its hand-written time derivative)
CHAINS = [('F', 0, 1), ('F', 1, 2), ('N', 0, 1), ('N', 1, 2), ('N', 2, 3),
          ('x', 1, 2), ('x', 2, 3), ('x', 3, 4), ('H', 0, 1), ('H', 1, 2),
          ('zeta', 0, 1), ('xi', 0, 1), ('e', 0, 1), ('e', 3, 4), ('r', 0, 1), ('r', 2, 3),
          ('Fd', 0, 1), ('Fd', 1, 2), ('Fd', 2, 3), ('eta_f', 0, 1), ('eta_f', 1, 2),
          ('fd', 0, 1), ('fd', 1, 2), ('eta_z', 0, 1), ('zd', 0, 1)]


@pytest.mark.parametrize('gains', [WEIGHTED, PAPER], ids=['weighted', 'paper'])
def test_every_time_derivative_matches_complex_step_along_the_model(gains):
    """Each hand-written derivative is the complex-step rate of its quantity.

    The rates are taken along the model (5), (9), (17), (18) at 300 random valid states with
    random references and solenoid forces.
    """
    rng = np.random.default_rng(5)
    with ComplexStep() as cs:
        for state in random_states(MODEL, 300, seed=6):
            reference = PolynomialReference.random(rng, MODEL)
            evaluate = _steps(gains, reference)
            t = rng.uniform(0.0, 0.1)
            velocity = model_vector_field(MODEL, state, rng.uniform(-60.0, 60.0))
            values = evaluate(state, t)
            for name, quantity, derivative in CHAINS:
                rate = cs.rate(lambda s, tt, f=evaluate, n=name, q=quantity: f(s, tt)[n][q],
                               state, velocity, t)
                assert_close(values[name][derivative], rate, RTOL,
                             f'{name}[{derivative}] at {state}')
            pressure_rates = cs.rate(lambda s, tt, f=evaluate: f(s, tt)['P'][:2], state,
                                     velocity)
            assert_close(values['P'][2:], pressure_rates, RTOL, 'PP-ddot, PR-ddot (71)-(72)')


def test_desired_spool_velocity_does_not_depend_on_spool_velocity():
    """(51) is a function of (x, x-dot, PP, PR, z, t): no z-ddot, so no algebraic loop."""
    reference = PolynomialReference.random(np.random.default_rng(7), MODEL)
    evaluate = _steps(WEIGHTED, reference)
    for state in random_states(MODEL, 50, seed=8):
        moved = state._replace(spool_velocity=state.spool_velocity + 0.1)
        assert evaluate(moved, 0.02)['zd'][0] == evaluate(state, 0.02)['zd'][0]


def _paper_printed_forms(state, reference):
    """Evaluate the paper's (35), (39)-(40), (51)-(53) as printed.

    The closed-loop substitutions are included and the lost overdots restored.
    """
    x, v, pp, pr, z, w = state
    m = MODEL
    beta, mass, length, alpha = m.bulk_modulus, m.load_mass, m.cylinder_length, PAPER.alpha
    k1, k2, k3 = PAPER.k1, PAPER.k2, PAPER.k3
    xd = reference
    flow = smooth_flow(m, z, pp, pr)
    g = spool_gain(m, x, flow).value
    force = pp * m.piston_area - pr * m.rod_side_area
    load = m.load_damping * v + m.load_stiffness * x + m.load_force
    e, e_dot = xd[0] - x, xd[1] - v
    r = e_dot + alpha * e  # (29)
    fd_force = mass * (xd[2] + alpha * e_dot) + load + k1 * r  # (35)
    eta_f = fd_force - force  # (30)
    fd_force_dot = (mass * (xd[3] + alpha * xd[2])
                    + (m.load_damping / mass - alpha) * (force - load)
                    + m.load_stiffness * v + k1 / mass * (eta_f - k1 * r))  # (40)
    np_flow, nr_flow = leakage_flows(m, v, pp, pr)
    f_d = fd_force_dot - beta * (np_flow / x - nr_flow / (length - x)) + k2 * eta_f + r  # (39)
    eta_z = f_d - beta * g * z  # (31)
    pp_dot = beta / (m.piston_area * x) * (m.piston_flow_gain * flow.piston * z + np_flow)
    pr_dot = beta / (m.rod_side_area * (length - x)) * (-m.rod_flow_gain * flow.rod * z
                                                        + nr_flow)
    hydraulic = beta * (np_flow / x - nr_flow / (length - x) + g * z)  # (38)
    fd_force_ddot = (mass * (xd[4] + alpha * xd[3])
                     + (m.load_damping / mass - alpha) * (hydraulic - m.load_stiffness * v)
                     + 1.0 / mass * (m.load_stiffness - m.load_damping
                                     * (m.load_damping / mass - alpha)) * (force - load)
                     + k1 / mass * (eta_z - k2 * eta_f - r - k1 / mass * (eta_f - k1 * r)))  # (53)
    cip, cep = m.internal_leakage, m.external_leakage
    f_d_dot = (fd_force_ddot - beta * (-np_flow / x ** 2 - nr_flow / (length - x) ** 2) * v
               + beta / mass * (m.piston_area / x + m.rod_side_area / (length - x))
               * (force - load)
               + beta * ((cip + cep) / x + cip / (length - x)) * pp_dot
               - beta * (cip / x + (cip + cep) / (length - x)) * pr_dot
               + k2 * (eta_z - k2 * eta_f - r) + 1.0 / mass * (eta_f - k1 * r))  # (52)
    gain = spool_gain(m, x, flow)
    gx, gz, gp, gr = gain.gradient
    zeta = gz * z + g  # (49)
    xi = gx * v + gp * pp_dot + gr * pr_dot  # (50)
    zd = (f_d_dot - beta * z * xi + k3 * eta_z + eta_f) / (beta * zeta)  # (51)
    return {'Fd': (fd_force, fd_force_dot, fd_force_ddot), 'fd': (f_d, f_d_dot), 'zd': zd,
            'eta_z': eta_z}


def test_unit_weights_reproduce_the_paper_printed_forms():
    """With c_f = c_z = c_1 = 1 the law's steps equal the paper's (35)-(53) as printed."""
    rng = np.random.default_rng(9)
    for state in random_states(MODEL, 200, seed=10):
        reference = PolynomialReference.random(rng, MODEL)
        ours = _steps(PAPER, reference)(state, 0.0)
        printed = _paper_printed_forms(state, reference.sample(0.0))
        assert_close(ours['Fd'][:3], printed['Fd'], 1e-9, 'F_d, (40), (53)')
        assert_close(ours['fd'][:2], printed['fd'], 1e-9, 'f_d (39), (52)')
        assert_close(ours['eta_z'][0], printed['eta_z'], 1e-9, 'eta_z (31)')
        assert_close(ours['zd'][0], printed['zd'], 1e-9, 'z-dot_d (51)')


def test_weighted_law_with_unit_weights_is_the_paper_law():
    """BacksteppingGains.paper is the weighted law with every weight one, to the last bit."""
    unit = BacksteppingGains(WEIGHTED.alpha, WEIGHTED.k1, WEIGHTED.k2, WEIGHTED.k3, WEIGHTED.k4,
                             1.0, 1.0, 1.0)
    reference = PolynomialReference.random(np.random.default_rng(11), MODEL).sample(0.0)
    for state in random_states(MODEL, 50, seed=12):
        assert evaluate_law(MODEL, unit, state, reference) == \
            evaluate_law(MODEL, PAPER, state, reference)


def test_weights_change_the_law():
    """The weighted and paper laws differ away from zero error (the weights do something)."""
    reference = PolynomialReference.random(np.random.default_rng(13), MODEL).sample(0.0)
    state = next(random_states(MODEL, 1, seed=14))
    weighted = evaluate_law(MODEL, WEIGHTED, state, reference).force
    paper = evaluate_law(MODEL, PAPER, state, reference).force
    assert not math.isclose(weighted, paper, rel_tol=1e-3)


@pytest.mark.parametrize('gains', [WEIGHTED, PAPER], ids=['weighted', 'paper'])
def test_the_compiled_law_is_evaluate_law(gains):
    """What the controller runs, the law compiled by numba, gives evaluate_law's floats."""
    compiled = CompiledLaw(MODEL, gains)
    rng = np.random.default_rng(21)
    for state in random_states(MODEL, 200, seed=22):
        reference = PolynomialReference.random(rng, MODEL).sample(0.0)
        assert_close(compiled(state, reference), evaluate_law(MODEL, gains, state, reference),
                     1e-12, 'compiled law')


@pytest.mark.parametrize('fixed_by_recompiling', [True, False])
def test_a_compiled_law_that_differs_is_recompiled_once_then_refused(
        monkeypatch, fixed_by_recompiling):
    """A compiled law from numba's cache may predate an edit of the model (its key: one file).

    Construction compares it with evaluate_law: it recompiles once when they differ, and a law
    that still differs is an error, not a controller running other equations.
    """
    class StaleLaw:
        recompiles = 0

        def __call__(self, model, gains, state, reference):
            output = evaluate_law(MODEL, WEIGHTED, state, reference)
            if fixed_by_recompiling and self.recompiles:
                return output
            return output._replace(force=output.force + 1e-3)

        def recompile(self):
            self.recompiles += 1

    stale = StaleLaw()
    monkeypatch.setattr(backstepping, '_compiled_law', stale)
    if fixed_by_recompiling:
        CompiledLaw(MODEL, WEIGHTED)
    else:
        with pytest.raises(RuntimeError, match='differs from evaluate_law'):
            CompiledLaw(MODEL, WEIGHTED)
    assert stale.recompiles == 1


def test_a_stale_compiled_prediction_is_rebuilt(monkeypatch):
    """The compiled prediction is compared with predicted_state and rebuilt once, as the law."""
    class StalePrediction:
        recompiles = 0

        def __call__(self, model, state, force, horizon):
            ahead = predicted_state(MODEL, state, force, horizon)
            return ahead if self.recompiles else ahead._replace(piston_position=0.0)

        def recompile(self):
            self.recompiles += 1

    stale = StalePrediction()
    monkeypatch.setattr(backstepping, '_compiled_prediction', stale)
    CompiledLaw(MODEL, WEIGHTED)
    assert stale.recompiles == 1


@pytest.mark.parametrize('horizon', [1e-4, 7e-4, 2.5e-3, 5e-3])
def test_the_compiled_prediction_is_predicted_state(horizon):
    """The compiled prediction computes what the plain function does, to rounding."""
    state = ModelState(0.12, 0.04, 2.7e6, 3.0e6, 2e-5, 1e-3)
    compiled = CompiledLaw(MODEL, WEIGHTED).predicted_state(state, 2.0, horizon)
    plain = predicted_state(MODEL, state, 2.0, horizon)
    assert compiled != state
    assert compiled == pytest.approx(plain, rel=1e-12, abs=1e-15)


@pytest.mark.parametrize('state', [
    ModelState(-0.01, 0.0, 2e6, 2e6, 0.0, 0.0),
    ModelState(0.15, 0.0, 7.171e6, 2e6, 0.0, 0.0),
    ModelState(0.15, 0.0, 2e6, -1.0, 0.0, 0.0),
    ModelState(0.15, float('nan'), 2e6, 2e6, 0.0, 0.0),
])
def test_law_refuses_states_outside_the_model_domain(state):
    """No silent NaN force: the law raises ModelDomainError outside (16) and (27)."""
    with pytest.raises(ModelDomainError):
        backstepping_law(MODEL, WEIGHTED, state, (0.15, 0, 0, 0, 0, 0))


@pytest.mark.parametrize('field, value', [('alpha', 0.0), ('k2', -1.0), ('k3', float('nan')),
                                          ('force_weight', float('inf'))])
def test_gains_must_be_finite_and_positive(field, value):
    """Invalid gains are refused with a message that names them."""
    with pytest.raises(ValueError, match=field):
        WEIGHTED.__class__(**{**WEIGHTED.__dict__, field: value})


def test_default_weights_follow_the_documented_scaling():
    """from_rates: c_f = 1/(mL w1^2), c_z = c_f/w2^2, c_1 = c_z (beta_e zeta0)^2/w3^2."""
    gains = BacksteppingGains.from_rates(MODEL, rates=(200.0,) * 4, coupling=(100.0, 200.0, 400.0),
                                         zeta=5.0)
    assert gains.force_weight == pytest.approx(1.0 / (20.0 * 100.0 ** 2))
    assert gains.spool_weight == pytest.approx(gains.force_weight / 200.0 ** 2)
    assert gains.velocity_weight == pytest.approx(
        gains.spool_weight * (1e9 * 5.0) ** 2 / 400.0 ** 2)
    assert gains.k1 == pytest.approx(200.0 * MODEL.load_mass)


def test_the_default_gains_are_the_default_rates_and_couplings():
    assert BacksteppingGains.default(MODEL) == BacksteppingGains.from_rates(MODEL)


def test_default_rates_follow_the_spool_and_the_couplings_the_faster_mode():
    """Rates from the spool the law drives; couplings from the faster of it and omega_h."""
    assert BacksteppingTuning.for_model(MODEL, 1e-3) == BacksteppingTuning()
    assert BacksteppingTuning.for_model(MODEL, 4e-3) == BacksteppingTuning()  # T does not enter
    heavy_model = MODEL.with_changes(load_mass=80.0)  # omega_h 416 rad/s: the spool decides
    heavy = BacksteppingTuning.for_model(heavy_model, 1e-3)
    assert (heavy.alpha, heavy.coupling_force) == (150.0, 500.0)
    assert heavy.k1 == pytest.approx(150.0 * 80.0, rel=1e-12)
    light_model = MODEL.with_changes(load_mass=2.0)  # omega_h 2631 rad/s: it decides
    light = BacksteppingTuning.for_model(light_model, 1e-3)
    hydraulic = RigFrequencies.of(light_model, 1e-3).hydraulic
    assert light.alpha == 150.0
    assert light.coupling_spool == pytest.approx(COUPLING_FRACTIONS[0] * hydraulic, rel=1e-12)
    soft_spool = MODEL.with_changes(spool_mass=0.2)  # omega_s halves: 316 rad/s
    spool = RigFrequencies.of(soft_spool, 1e-3).spool
    tuning = BacksteppingTuning.for_model(soft_spool, 1e-3)
    assert tuning.k3 == pytest.approx(RATE_FRACTION * spool, rel=1e-12) == 75.0
    assert tuning.coupling_velocity == pytest.approx(COUPLING_FRACTIONS[0] * 832.12, rel=1e-4)
    controller, _, _ = Scenario(model=heavy_model).build()
    assert controller._backstepping_gains == BacksteppingGains.default(heavy_model)


@settings(max_examples=200, deadline=None)
@given(strategies.floats(-1e6, 1e6))
def test_holding_pressures_stay_inside_27_and_hold_every_load_the_cylinder_can(load):
    """PP AP - PR AR = FL inside the guarded span where it can be; gains exist for any load."""
    model = MODEL.with_changes(load_force=load)
    piston_pressure, rod_pressure = holding_pressures(model)
    low, high = guarded_pressure_span(model)
    assert low <= piston_pressure <= high and low <= rod_pressure <= high
    reach = (high - low) * (MODEL.piston_area + MODEL.rod_side_area)
    holdable_low = low * MODEL.piston_area - high * MODEL.rod_side_area
    if holdable_low <= load <= holdable_low + reach:
        held = piston_pressure * MODEL.piston_area - rod_pressure * MODEL.rod_side_area
        assert held == pytest.approx(load, rel=1e-12, abs=1e-6)
    gains = BacksteppingGains.from_rates(model)
    assert all(math.isfinite(value) and value > 0.0 for value in astuple(gains))
