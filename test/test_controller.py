"""TrackingController: one control step, its safe states, and whole-object retuning."""

import math

import pytest

from hydro_backstepping.core.backstepping import BacksteppingGains, CompiledLaw
from hydro_backstepping.core.estimation import EstimatorOptions
from hydro_backstepping.core.laws import LAWS
from hydro_backstepping.core.model import ModelState, predicted_state
from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.core.pid import PidGains
from hydro_backstepping.core.reference import Hold, Sine
from hydro_backstepping.core.sensor_table import Measurement
from hydro_backstepping.core.tracking_controller import (
    FAULT_BAD_MEASUREMENT,
    FAULT_CONDITION_27,
    FAULT_DOMAIN,
    FAULT_NONE,
    ControllerStatus,
    TrackingController,
)

MODEL = ModelParameters()
GAINS = BacksteppingGains.from_rates(MODEL)
AT_REST = Measurement(0.15, 0.0, 2.699e6, 3.054e6, 0.0, None, None)


def _controller(law='backstepping', reference=None):
    return TrackingController(MODEL, law, GAINS, PidGains(), reference or Sine(),
                              EstimatorOptions(), 1e-3)


@pytest.mark.parametrize('law', LAWS)
def test_every_law_gives_a_finite_limited_force(law):
    """At rest on the reference every law commands a small, finite force and reports no fault."""
    controller = _controller(law)
    for k in range(20):
        status = controller.step(k * 1e-3, AT_REST)
        assert all(math.isfinite(value) for value in status)
        assert abs(status.force) <= MODEL.solenoid_force_limit
        assert status.fault == FAULT_NONE


def test_reference_clock_starts_at_the_first_step():
    """The reference time counts from the first measurement, not from the epoch."""
    controller = _controller(reference=Sine(ramp_time=0.0, phase=0.0))
    first = controller.step(1234.5, AT_REST)
    later = controller.step(1234.5 + 0.25, AT_REST)
    assert first.time == 0.0 and first.reference_position == pytest.approx(0.15)
    assert later.time == pytest.approx(0.25)
    assert later.reference_position == pytest.approx(0.15 + 0.05 * math.sin(2 * math.pi * 0.125))


def test_a_lead_runs_the_law_on_the_state_predicted_under_the_commands_sent():
    """With a lead the law runs at stamp + lead, on the model's prediction from the sample.

    The prediction holds each command from the time it was sent (stamp + lead of its step)
    until the next: here the first step's over [2, 2.5] ms, the second's over [2.5, 4] ms.
    The measured velocities make the estimate the measurement itself.
    """
    controller = _controller()
    measured = AT_REST._replace(piston_velocity=0.01, spool_velocity=0.0)
    first = controller.step(0.0, measured)
    second = controller.step(1e-3, measured, lead=1.5e-3)
    third = controller.step(2e-3, measured, lead=2e-3)
    state = ModelState(0.15, 0.01, 2.699e6, 3.054e6, 0.0, 0.0)
    ahead = predicted_state(MODEL, predicted_state(MODEL, state, first.force, 0.5e-3),
                            second.force, 1.5e-3)
    expected = CompiledLaw(MODEL, GAINS)(ahead, Sine().sample(4e-3))
    assert first.force != second.force
    assert third.law_force == pytest.approx(expected.force, rel=1e-9)
    assert third.filtered_error == pytest.approx(expected.filtered_error, rel=1e-9)
    # What the status reports of the sample is the sample's: its time, reference and state.
    assert third.time == 2e-3 and third.estimated_velocity == 0.01
    assert third.reference_position == Sine().sample(2e-3)[0]


def test_large_error_saturates_at_the_solenoid_limit():
    """A 0.1 m step asks for more than F_max: the command is limited, the law value kept."""
    controller = _controller(reference=Hold(0.25))
    status = controller.step(0.0, AT_REST)
    assert abs(status.law_force) > MODEL.solenoid_force_limit
    assert status.force == pytest.approx(math.copysign(MODEL.solenoid_force_limit,
                                                       status.law_force))


@pytest.mark.parametrize('measurement, fault', [
    (AT_REST._replace(piston_position=MODEL.cylinder_length + 0.01), FAULT_DOMAIN),
    (AT_REST._replace(piston_position=float('nan')), FAULT_BAD_MEASUREMENT),
    (AT_REST._replace(piston_pressure=float('inf')), FAULT_BAD_MEASUREMENT),
    (AT_REST._replace(spool_velocity=float('-inf')), FAULT_BAD_MEASUREMENT),
])
def test_states_outside_the_model_domain_command_zero(measurement, fault):
    """Outside the cylinder or with non-finite data the step holds 0 N and flags the fault."""
    controller = _controller()
    controller.step(0.0, AT_REST)
    for k in range(1, 21):  # the estimate follows a wrong encoder within a few periods
        status = controller.step(k * 1e-3, measurement)
        if status.fault:
            break
    assert status.force == 0.0 and status.fault == fault
    assert all(math.isfinite(value) for value in status)
    controller.restart()
    recovered = controller.step(0.03, AT_REST)
    assert recovered.fault == FAULT_NONE and all(math.isfinite(v) for v in recovered)


@pytest.mark.parametrize('pressures', [
    dict(piston_pressure=MODEL.supply_pressure + 2.0e6),
    dict(rod_pressure=MODEL.tank_pressure - 1.0e5),
    dict(piston_pressure=MODEL.supply_pressure, rod_pressure=MODEL.supply_pressure),
])
def test_pressures_outside_condition_27_are_flagged_and_steered(pressures):
    """Past PS or PT the law runs on pressures clipped inside (27) and the step says so."""
    controller = _controller(reference=Hold(0.15))
    controller.step(0.0, AT_REST)
    status = controller.step(1e-3, AT_REST._replace(**pressures))
    assert status.fault == FAULT_CONDITION_27 and status.pressure_margin <= 0.0
    assert all(math.isfinite(value) for value in status)
    assert status.force == status.law_force != 0.0


def test_configure_swaps_law_and_gains_whole():
    """A retune replaces the gains at once; an unknown law is refused and changes nothing."""
    controller = _controller(reference=Hold(0.1501))
    before = controller.step(0.0, AT_REST).law_force
    controller.restart()
    controller.configure(backstepping_gains=BacksteppingGains.from_rates(
        MODEL, rates=(100.0, 100.0, 100.0, 100.0)))
    after = controller.step(0.0, AT_REST).law_force
    assert not math.isclose(before, after, rel_tol=1e-3)
    with pytest.raises(ValueError, match='valid laws are'):
        controller.configure(law='bang_bang')
    assert controller.law == 'backstepping'


def test_status_fields_are_documented_signals():
    """The status carries the errors, V and both condition margins the README lists."""
    for name in ('tracking_error', 'filtered_error', 'force_error', 'spool_function_error',
                 'spool_velocity_error', 'lyapunov', 'pressure_margin', 'spool_margin', 'force'):
        assert name in ControllerStatus._fields
