"""The smooth flow model (17)-(26) and the spool gain g (32) with its derivatives."""

import math

from hypothesis import given
from hypothesis import strategies as st
import numpy as np
import pytest

from hydro_backstepping.core.model import (
    ModelDomainError,
    ModelState,
    check_domain,
    guarded_pressure_span,
    model_vector_field,
    smooth_flow,
    spool_gain,
    within_guarded_domain,
)
from hydro_backstepping.core.model_parameters import ModelParameters

from support.law_checks import ComplexStep, assert_close, random_states

MODEL = ModelParameters()


@pytest.mark.parametrize('piston_pressure, rod_pressure', [(2.699e6, 3.054e6), (6.5e6, 0.4e6)])
def test_smooth_flows_tend_to_the_orifice_square_roots(piston_pressure, rod_pressure):
    """Eqs. (19)-(20) give back the square roots of (14)-(15) for z -> +inf and -inf."""
    supply, tank = MODEL.supply_pressure, MODEL.tank_pressure
    wide_open = 50.0 / MODEL.flow_smoothing
    opened = smooth_flow(MODEL, wide_open, piston_pressure, rod_pressure)
    assert opened.piston == pytest.approx(math.sqrt(supply - piston_pressure), rel=1e-12)
    assert opened.rod == pytest.approx(math.sqrt(rod_pressure - tank), rel=1e-12)
    reversed_ = smooth_flow(MODEL, -wide_open, piston_pressure, rod_pressure)
    assert reversed_.piston == pytest.approx(math.sqrt(piston_pressure - tank), rel=1e-12)
    assert reversed_.rod == pytest.approx(math.sqrt(supply - rod_pressure), rel=1e-12)


def test_smooth_flow_partial_derivatives_match_complex_step():
    """Every hand-written partial of fsP, fsR agrees with a complex-step derivative."""
    with ComplexStep() as cs:
        for state in random_states(MODEL, 200, seed=1):
            flow = smooth_flow(MODEL, state[4], state[2], state[3])
            dz = (0, 0, 0, 0, 1.0, 0)
            dp = (0, 0, 1.0, 0, 0, 0)
            dr = (0, 0, 0, 1.0, 0, 0)

            def fields(s, t, names):
                f = smooth_flow(MODEL, s[4], s[2], s[3])
                return [getattr(f, n) for n in names]
            assert_close([flow.piston_dz, flow.rod_dz, flow.piston_dzz, flow.rod_dzz],
                         cs.rate(lambda s, t: fields(s, t, ('piston', 'rod', 'piston_dz',
                                                            'rod_dz')), state, dz),
                         1e-9, 'd/dz of fsP, fsR')
            assert_close([flow.piston_dp, flow.piston_dzp, flow.piston_dpp],
                         cs.rate(lambda s, t: fields(s, t, ('piston', 'piston_dz',
                                                            'piston_dp')), state, dp),
                         1e-9, 'd/dPP of fsP')
            assert_close([flow.rod_dp, flow.rod_dzp, flow.rod_dpp],
                         cs.rate(lambda s, t: fields(s, t, ('rod', 'rod_dz', 'rod_dp')),
                                 state, dr),
                         1e-9, 'd/dPR of fsR')


def test_spool_gain_gradient_and_hessian_match_complex_step():
    """(44)-(47) and the Hessian behind (78)-(81), against complex steps in each coordinate."""
    directions = [(1.0, 0, 0, 0, 0, 0), (0, 0, 0, 0, 1.0, 0), (0, 0, 1.0, 0, 0, 0),
                  (0, 0, 0, 1.0, 0, 0)]

    def gain(s):
        return spool_gain(MODEL, s[0], smooth_flow(MODEL, s[4], s[2], s[3]))

    with ComplexStep() as cs:
        for state in random_states(MODEL, 200, seed=2):
            exact = gain(state)
            for column, direction in enumerate(directions):
                assert_close(exact.gradient[column],
                             cs.rate(lambda s, t: gain(s).value, state, direction),
                             1e-9, f'gradient of g, coordinate {column}')
                assert_close([row[column] for row in exact.hessian],
                             cs.rate(lambda s, t: gain(s).gradient, state, direction),
                             1e-9, f'Hessian of g, column {column}')


def test_zeta_matches_the_closed_form_of_eq_67():
    """Zeta = (d g / d z) z + g (49) equals the paper's expanded (67)."""
    kp, kr, gamma = MODEL.piston_flow_gain, MODEL.rod_flow_gain, MODEL.flow_smoothing
    supply, tank, length = MODEL.supply_pressure, MODEL.tank_pressure, MODEL.cylinder_length
    for x, _, pp, pr, z, _ in random_states(MODEL, 200, seed=3):
        gain = spool_gain(MODEL, x, smooth_flow(MODEL, z, pp, pr))
        zeta = gain.gradient[1] * z + gain.value
        grow, decay, gz = math.exp(gamma * z), math.exp(-gamma * z), gamma * z
        piston = kp * grow / (x * (grow + 1.0) ** 2)
        rod = kr * decay / ((length - x) * (decay + 1.0) ** 2)
        paper = (piston * (1.0 + gz + grow) * math.sqrt(supply - pp)
                 + piston * (1.0 - gz + decay) * math.sqrt(pp - tank)
                 + rod * (1.0 - gz + decay) * math.sqrt(supply - pr)
                 + rod * (1.0 + gz + grow) * math.sqrt(pr - tank))  # (67)
        assert zeta == pytest.approx(paper, rel=1e-12)


def test_zeta_positive_under_condition_59():
    """(68): zeta > 0 whenever gamma |z| <= 1 and condition (27) holds."""
    rng = np.random.default_rng(4)
    for x, _, pp, pr, _, _ in random_states(MODEL, 500, seed=4):
        z = rng.uniform(-1.0, 1.0) / MODEL.flow_smoothing
        gain = spool_gain(MODEL, x, smooth_flow(MODEL, z, pp, pr))
        assert gain.gradient[1] * z + gain.value > 0.0


def test_vector_field_holds_the_load_at_rest():
    """With pressures that balance FL, the spool centred and no leakage the piston rests."""
    tight = MODEL.with_changes(internal_leakage=0.0, external_leakage=0.0)
    state = ModelState(0.15, 0.0, 2.699e6, (2.699e6 * 1.140e-3 - 200.0) / 9.42e-4, 0.0, 0.0)
    rates = model_vector_field(tight, state, 0.0)
    assert rates == pytest.approx((0.0,) * 6, abs=1e-9)


@pytest.mark.parametrize('state, what', [
    (ModelState(0.0, 0, 2e6, 2e6, 0, 0), 'piston position'),
    (ModelState(0.31, 0, 2e6, 2e6, 0, 0), 'piston position'),
    (ModelState(0.15, 0, 7.2e6, 2e6, 0, 0), 'piston pressure'),
    (ModelState(0.15, 0, 2e6, 0.0, 0, 0), 'rod pressure'),
    (ModelState(0.15, float('nan'), 2e6, 2e6, 0, 0), 'non-finite'),
    (ModelState(0.15, 0, 2e6, 2e6, float('inf'), 0), 'non-finite'),
])
def test_domain_check_names_the_violation(state, what):
    """States outside (16) or (27), or non-finite ones, raise a clear ModelDomainError."""
    with pytest.raises(ModelDomainError, match=what):
        check_domain(MODEL, state)


def _passes_check_domain(state):
    try:
        check_domain(MODEL, state)
    except ModelDomainError:
        return False
    return True


_PS = MODEL.supply_pressure
_SPAN = guarded_pressure_span(MODEL)
_SPECIAL = st.sampled_from([math.nan, math.inf, -math.inf, 0.0])


@given(st.tuples(
    st.one_of(st.floats(-0.1, 0.4), _SPECIAL, st.sampled_from([MODEL.cylinder_length])),
    st.one_of(st.floats(-1.0, 1.0), _SPECIAL),
    *(st.one_of(st.floats(-0.1 * _PS, 1.1 * _PS), _SPECIAL, st.sampled_from(_SPAN))
      for _ in range(2)),
    st.one_of(st.floats(-1e-3, 1e-3), _SPECIAL),
    st.one_of(st.floats(-1.0, 1.0), _SPECIAL)))
def test_the_guarded_domain_is_check_domain_with_the_pressures_in_the_guarded_span(values):
    """What the compiled predictions test: check_domain passes and PP, PR lie in the span."""
    state = ModelState(*values)
    low, high = _SPAN
    expected = (_passes_check_domain(state) and low <= state.piston_pressure <= high
                and low <= state.rod_pressure <= high)
    assert within_guarded_domain(MODEL, state) == expected
