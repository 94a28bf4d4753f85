"""The PID's feedforward derived from the model it runs with, for any cylinder."""

from dataclasses import replace

import pytest

from hydro_backstepping.core.model import ModelState
from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.core.pid import (
    ASYMMETRY_LIMIT,
    PidGains,
    PositionPid,
    feedforward_gains,
    nominal_velocity_gains,
)

# A bigger cylinder with a thinner rod, stiffer spool spring and another load.
OTHER = ModelParameters(piston_area=3.0e-3, rod_side_area=2.0e-3, spool_stiffness=3.0e4,
                        load_force=-500.0, piston_flow_gain=3.0e-4, rod_flow_gain=2.5e-4)


@pytest.mark.parametrize('model', [ModelParameters(), OTHER], ids=['default', 'other'])
def test_model_feedforward_is_the_typed_feedforward_of_that_model(model):
    derived = PositionPid(model, PidGains(model_feedforward=True), 1e-3)
    typed = PositionPid(model, replace(PidGains(), **feedforward_gains(model)), 1e-3)
    assert derived.applied_gains == replace(typed.gains, model_feedforward=True)
    for k in range(50):
        t = 1e-3 * k
        state = ModelState(0.15 + 1e-5 * k, 0.0, 3e6, 3e6, 0.0, 0.0)
        reference = (0.15 + 0.02 * t, 0.02 * (-1) ** (k // 10), 0.3, 0.0, 0.0, 0.0)
        assert derived.update(state, reference) == typed.update(state, reference)


def test_model_feedforward_ignores_the_typed_fields_and_follows_the_cylinder():
    gains = PidGains(model_feedforward=True, velocity_feedforward=1.0,
                     velocity_feedforward_asymmetry=0.4, acceleration_feedforward=5.0)
    default = PositionPid(ModelParameters(), gains, 1e-3).applied_gains
    other = PositionPid(OTHER, gains, 1e-3).applied_gains
    assert default.velocity_feedforward == pytest.approx(52.2, abs=0.1)
    assert other.velocity_feedforward != pytest.approx(default.velocity_feedforward, rel=0.05)
    assert other.velocity_feedforward_asymmetry == pytest.approx(
        feedforward_gains(OTHER)['velocity_feedforward_asymmetry'], rel=1e-12)
    without = PositionPid(OTHER, PidGains(), 1e-3).applied_gains
    assert without.velocity_feedforward == 0.0


@pytest.mark.parametrize('load_force', [9000.0, -7500.0, 7000.0])
def test_a_load_the_cylinder_barely_moves_one_way_holds_the_asymmetry_at_its_limit(load_force):
    """Beyond |a| = 0.5 (or with no pressure drop left one way) the other way's gain stays."""
    model = ModelParameters(load_force=load_force)
    extending, retracting = nominal_velocity_gains(model)
    gains = feedforward_gains(model)
    mean, asymmetry = gains['velocity_feedforward'], gains['velocity_feedforward_asymmetry']
    assert abs(asymmetry) == ASYMMETRY_LIMIT
    assert (asymmetry > 0) == (retracting > extending)
    assert mean * (1.0 - ASYMMETRY_LIMIT) == pytest.approx(min(extending, retracting), rel=1e-12)
    PositionPid(model, PidGains(model_feedforward=True), 1e-3)  # builds


def test_the_model_defaults_of_the_pid_take_its_feedforward_from_the_model():
    model = ModelParameters()
    assert PidGains.for_model(model, 1e-3).model_feedforward
    assert not PidGains.for_model(model, 1e-3, model_feedforward=False).model_feedforward
    mean = 0.5 * sum(nominal_velocity_gains(model))
    assert feedforward_gains(model)['velocity_feedforward'] == pytest.approx(mean, rel=1e-12)
