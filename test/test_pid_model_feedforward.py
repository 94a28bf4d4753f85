"""The PID's feedforward derived from the model it runs with, for any cylinder."""

from dataclasses import replace

import pytest

from hydro_backstepping.core.model import ModelState
from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.core.pid import PidGains, PositionPid, feedforward_gains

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
