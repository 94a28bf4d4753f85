"""The rig's capability: speed against force with both edges in series, checked at start-up."""

import math

from hypothesis import given, settings, strategies
import numpy as np
import pytest

from hydro_backstepping.core.capability import (
    HEADROOM,
    RigCapability,
    RigFrequencies,
    extending_speed,
    reference_demand,
    retracting_speed,
    rig_problems,
    widest_opening,
    within_capability,
)
from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.core.reference import Sine
from hydro_backstepping.sim.plant import HydraulicPlant, PlantOptions, PlantState
from hydro_backstepping.sim.simulation import RigWarning, Scenario

MODEL = ModelParameters()


def bore(diameter, rod):
    area = 0.25 * math.pi * diameter ** 2
    return MODEL.with_changes(piston_area=area, rod_side_area=area - 0.25 * math.pi * rod ** 2)


def steady_speed(model, force):
    """Return the true plant's speed, valve wide open, against a constant force."""
    plant = HydraulicPlant(model.with_changes(load_damping=1e3, load_force=force),
                           PlantOptions(current_time_constant=0.0),
                           PlantState.at_rest(model.with_changes(load_force=force), 0.05))
    command = math.copysign(widest_opening(model) * model.spool_stiffness, 1.0)
    for _ in range(400):  # 0.2 s: the piston reaches its steady speed long before
        plant.advance(command, 5e-4)
    speed = plant.state.piston_velocity
    damping = 1e3 * speed  # the damping is part of the force the valve works against
    return speed, damping


def test_no_load_speeds_of_the_default_rig_are_the_series_edges():
    """0.402 m/s out and 0.365 m/s in, not the 0.502 of PS - PT across one edge."""
    unloaded = MODEL.with_changes(load_force=0.0)
    assert extending_speed(unloaded, 0.0) == pytest.approx(0.4016, abs=1e-4)
    assert retracting_speed(unloaded, 0.0) == pytest.approx(0.3650, abs=1e-4)
    one_edge = (MODEL.piston_flow_gain * MODEL.spool_travel_limit
                * math.sqrt(MODEL.supply_pressure) / MODEL.piston_area)
    assert one_edge == pytest.approx(0.502, abs=1e-3)


def test_the_closed_form_is_the_true_plants_steady_speed():
    """Against the true plant's own orifices, wide open, with a constant load."""
    for force in (0.0, 2000.0):
        speed, damping = steady_speed(MODEL, force)
        assert speed == pytest.approx(extending_speed(MODEL, force + damping), rel=5e-3)


@settings(max_examples=50, deadline=None)
@given(strategies.floats(-5e3, 7.5e3))
def test_more_force_never_gives_more_speed(force):
    assert extending_speed(MODEL, force + 100.0) <= extending_speed(MODEL, force)
    assert retracting_speed(MODEL, force + 100.0) >= retracting_speed(MODEL, force)


def test_a_force_the_supply_cannot_give_leaves_no_speed():
    push = MODEL.supply_pressure * MODEL.piston_area
    assert extending_speed(MODEL, 1.01 * push) == 0.0
    assert RigCapability.of(MODEL).push_force == pytest.approx(push - MODEL.load_force)


def test_a_sine_at_the_old_bound_is_beyond_the_rig_and_says_what_to_change():
    """A sine asking 0.40 m/s, 80 % of the one-edge bound, asks 110 % of the rig."""
    sine = Sine(amplitude=0.05, frequency=0.40 / (2.0 * math.pi * 0.05))
    check = within_capability(MODEL, sine)
    assert not check
    assert 'of what the valve can give' in check.reason
    assert 'reference.amplitude or reference.frequency' in check.reason
    assert within_capability(MODEL, Sine())
    assert reference_demand(MODEL, Sine()).fraction < HEADROOM


def test_the_default_sine_is_beyond_a_63_36_cylinder():
    check = within_capability(bore(0.063, 0.036), Sine())
    assert not check
    assert 'retracting at' in check.reason or 'extending at' in check.reason


def test_rig_problems_name_the_load_first_and_the_reference_else():
    assert rig_problems(MODEL, Sine()) == []
    too_fast = Sine(frequency=2.0)
    assert rig_problems(MODEL, too_fast) == [within_capability(MODEL, too_fast).reason]
    unholdable = MODEL.with_changes(load_force=9000.0)
    problems = rig_problems(unholdable, too_fast)
    assert len(problems) == 1 and 'beyond what the cylinder can hold' in problems[0]


def test_frequencies_of_the_default_rig():
    frequencies = RigFrequencies.of(MODEL, 1e-3)
    assert frequencies.hydraulic == pytest.approx(832.1, abs=0.1)
    assert frequencies.spool == pytest.approx(632.5, abs=0.1)
    # The lowest over the stroke: any other position is stiffer.
    for x in np.linspace(0.03, 0.27, 25):
        stiffness = MODEL.piston_area / x + MODEL.rod_side_area / (MODEL.cylinder_length - x)
        assert math.sqrt(MODEL.bulk_modulus * stiffness / MODEL.load_mass) >= \
            frequencies.hydraulic * (1 - 1e-12)


def test_the_offline_scenario_warns_in_one_line_a_problem():
    """The default sine is beyond a 63/36 mm cylinder, whose hydraulic mode 1 kHz misses.

    Left to the model, the law there is the PID, which 1 kHz does not miss: one warning.
    """
    with pytest.warns(RigWarning) as caught:
        Scenario(model=bore(0.063, 0.036), law='backstepping').run(0.01)
    reference, sampling = (str(warning.message) for warning in caught)
    assert 'lower reference.amplitude' in reference
    assert sampling.startswith('law backstepping at 1000 Hz inverts the hydraulic mode (')
    assert 'raise control_rate to ' in sampling and '\n' not in reference + sampling
    with pytest.warns(RigWarning) as caught:
        Scenario(model=bore(0.063, 0.036)).run(0.01)
    assert [str(warning.message) for warning in caught] == [reference]
