"""The true plant against closed forms, linearisation and a tight-tolerance reference solution."""

import math

from hypothesis import given, settings, strategies
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from hydro_backstepping.core.model import model_vector_field
from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.sim.plant import (
    HydraulicPlant,
    PlantOptions,
    PlantState,
    pack_parameters,
    true_vector_field,
)

MODEL = ModelParameters()
OPTIONS = PlantOptions()
PACKED = pack_parameters(MODEL, OPTIONS)
X, V, PP, PR, Z, W = range(6)  # state indices; 6 is the coil current


def field(state, force=0.0, model=MODEL, options=OPTIONS):
    return true_vector_field(np.array(state, dtype=float), force, pack_parameters(model, options))


def run(plant, force, duration, period=1e-3):
    """Advance in sensor periods and return the states after each period."""
    states = []
    for _ in range(round(duration / period)):
        plant.advance(force, period)
        states.append(plant.state)
    return np.array(states)


def test_rest_pressures_hold_the_load():
    state = PlantState.at_rest(MODEL)
    assert state.piston_position == pytest.approx(0.15)
    assert state.piston_pressure == pytest.approx(2.699e6, abs=1e3)
    assert state.rod_pressure == pytest.approx(3.054e6, abs=1e3)
    force = (state.piston_pressure * MODEL.piston_area
             - state.rod_pressure * MODEL.rod_side_area)
    assert force == pytest.approx(MODEL.load_force, rel=1e-12)  # (8) at rest
    assert field(state)[V] == pytest.approx(0.0, abs=1e-9)


def test_rest_is_an_equilibrium_without_leakage():
    model = MODEL.with_changes(internal_leakage=0.0, external_leakage=0.0)
    start = PlantState.at_rest(model)
    plant = HydraulicPlant(model, OPTIONS, start)
    run(plant, 0.0, 1.0)
    assert plant.state.piston_position == pytest.approx(start.piston_position, abs=1e-12)
    assert plant.state.piston_pressure == pytest.approx(start.piston_pressure, abs=1e-3)
    assert plant.state.rod_pressure == pytest.approx(start.rod_pressure, abs=1e-3)


def test_leaking_piston_creeps_at_the_quasi_static_rate():
    # With the valve centred the leakage (12)-(13) lets the loaded piston creep at the speed
    # that keeps PP AP - PR AR = FL: d/dt of the force balance is zero.
    plant = HydraulicPlant(MODEL, OPTIONS)
    run(plant, 0.0, 0.5)
    x, v, pp, pr = plant.state[:4]
    internal = MODEL.internal_leakage * (pp - pr)
    piston_volume = MODEL.piston_area * x
    rod_volume = MODEL.rod_side_area * (MODEL.cylinder_length - x)
    creep = ((-MODEL.piston_area / piston_volume * (internal + MODEL.external_leakage * pp)
              - MODEL.rod_side_area / rod_volume * (internal - MODEL.external_leakage * pr))
             / (MODEL.piston_area ** 2 / piston_volume + MODEL.rod_side_area ** 2 / rod_volume))
    assert abs(creep) > 1e-6  # the leakage is large enough to matter
    assert v == pytest.approx(creep, rel=0.02)


def numerical_jacobian(state, force=0.0):
    y = np.array(state, dtype=float)
    scales = np.array([0.1, 0.1, 1e6, 1e6, 1e-3, 0.1, 1.0]) * 1e-6
    jacobian = np.empty((7, 7))
    for j, delta in enumerate(scales):
        up, down = y.copy(), y.copy()
        up[j] += delta
        down[j] -= delta
        jacobian[:, j] = (field(up, force) - field(down, force)) / (2.0 * delta)
    return jacobian


@pytest.mark.parametrize('piston_position', [0.05, 0.15, 0.25])
def test_linearisation_gives_merritts_hydraulic_frequency(piston_position):
    eigenvalues = list(np.linalg.eigvals(numerical_jacobian(
        PlantState.at_rest(MODEL, piston_position))))
    # The spool (4) and the current loop decouple at z = 0: remove their known eigenvalues.
    spool = np.roots([MODEL.spool_mass, MODEL.spool_damping, MODEL.spool_stiffness])
    known = [*spool, -1.0 / OPTIONS.current_time_constant]
    for expected in known:
        nearest = min(eigenvalues, key=lambda value: abs(value - expected))
        assert abs(nearest - expected) < 1e-6 * abs(expected)
        eigenvalues.remove(nearest)
    oscillatory = [value for value in eigenvalues if value.imag > 0.0]
    assert len(oscillatory) == 1
    merritt = math.sqrt(MODEL.bulk_modulus / MODEL.load_mass * (
        MODEL.piston_area ** 2 / (MODEL.piston_area * piston_position)
        + MODEL.rod_side_area ** 2
        / (MODEL.rod_side_area * (MODEL.cylinder_length - piston_position))))
    assert abs(oscillatory[0]) == pytest.approx(merritt, rel=0.01)


def test_hydraulic_frequency_at_mid_stroke_is_about_130_hz():
    eigenvalues = np.linalg.eigvals(numerical_jacobian(PlantState.at_rest(MODEL)))
    frequencies = sorted(abs(value) / (2 * math.pi) for value in eigenvalues if value.imag > 0)
    assert frequencies == pytest.approx([100.7, 132.6], abs=0.5)  # spool, hydraulic


def test_without_command_the_spool_centres_and_the_piston_stops():
    model = MODEL.with_changes(internal_leakage=0.0, external_leakage=0.0)
    plant = HydraulicPlant(model, OPTIONS)
    run(plant, 15.0, 0.05)
    assert plant.state.piston_velocity > 0.05
    run(plant, 0.0, 2.0)
    held = plant.state
    assert abs(held.spool_position) < 1e-12
    assert abs(held.coil_current) < 1e-12
    assert abs(held.piston_velocity) < 1e-7
    run(plant, 0.0, 0.1)
    assert plant.state.piston_position == pytest.approx(held.piston_position, abs=1e-9)


@pytest.mark.parametrize('spool_position', [5e-4, -5e-4])
def test_reverse_flow_into_supply_above_supply_pressure(spool_position):
    # The edge open to supply sees a chamber above PS: the oil flows back into the supply.
    excess = 1.0e6
    state = PlantState.at_rest(MODEL)._replace(
        piston_pressure=MODEL.supply_pressure + excess,
        rod_pressure=MODEL.supply_pressure + excess, spool_position=spool_position)
    rates = field(state)
    x = state.piston_position
    if spool_position > 0:  # (14): supply -> piston side reverses, chamber drains into supply
        volume, area, gain = MODEL.piston_area * x, MODEL.piston_area, MODEL.piston_flow_gain
        rate = rates[PP]
    else:  # (15): supply -> rod side reverses
        volume = MODEL.rod_side_area * (MODEL.cylinder_length - x)
        area, gain, rate = MODEL.rod_side_area, MODEL.rod_flow_gain, rates[PR]
    leakage = MODEL.external_leakage * (MODEL.supply_pressure + excess)
    reverse = -gain * abs(spool_position) * math.sqrt(excess)
    expected = MODEL.bulk_modulus / volume * (reverse - leakage)
    assert area > 0 and rate < 0
    # The laminar blend changes sqrt(1 MPa) by (1 + (dp_lam / dp)^2)^(-1/4) - 1 = -6e-4.
    assert rate == pytest.approx(expected, rel=1e-3)


def test_pressure_above_supply_relaxes_to_supply():
    state = PlantState.at_rest(MODEL)._replace(piston_pressure=MODEL.supply_pressure + 1.0e6)
    plant = HydraulicPlant(MODEL, OPTIONS, state)
    states = run(plant, 30.0, 0.2)
    assert np.all(np.isfinite(states))
    assert states[:, PP].max() <= MODEL.supply_pressure + 1.0e6
    assert states[-1, PP] < MODEL.supply_pressure


@pytest.mark.parametrize('force', [60.0, -60.0])
def test_full_force_into_an_end_stop_stays_finite_and_inside_the_stroke(force):
    plant = HydraulicPlant(MODEL, OPTIONS)
    states = run(plant, force, 5.0)
    low, high = MODEL.stroke_limits
    assert np.all(np.isfinite(states))
    assert states[:, X].min() > low - 1e-4
    assert states[:, X].max() < high + 1e-4
    assert states[:, [PP, PR]].min() >= OPTIONS.cavitation_pressure
    assert states[:, [PP, PR]].max() < 1.5 * MODEL.supply_pressure
    end = plant.state
    assert end.piston_position == pytest.approx(high if force > 0 else low, abs=2e-5)
    assert abs(end.piston_velocity) < 1e-6
    # Against the stop with the valve wide open the chambers sit at supply and tank.
    supply_side, tank_side = ((end.piston_pressure, end.rod_pressure) if force > 0
                              else (end.rod_pressure, end.piston_pressure))
    assert supply_side == pytest.approx(MODEL.supply_pressure, rel=1e-3)
    assert tank_side == pytest.approx(MODEL.tank_pressure, abs=1e4)
    assert abs(end.spool_position) == pytest.approx(MODEL.spool_travel_limit, rel=0.01)


def test_leakage_decay_matches_its_closed_form():
    # External leakage only, valve centred, no load, and the piston where both chambers have
    # the same volume per area: PP AP = PR AR holds while both decay as exp(-beta Cep t / V).
    leakage = 1.0e-11
    model = MODEL.with_changes(internal_leakage=0.0, external_leakage=leakage, load_force=0.0)
    x = model.rod_side_area * model.cylinder_length / (model.piston_area + model.rod_side_area)
    piston_pressure = 3.0e6
    rod_pressure = piston_pressure * model.piston_area / model.rod_side_area
    start = PlantState(x, 0.0, piston_pressure, rod_pressure, 0.0, 0.0, 0.0)
    plant = HydraulicPlant(model, OPTIONS, start)
    time_constant = model.piston_area * x / (model.bulk_modulus * leakage)
    for _ in range(3):
        run(plant, 0.0, time_constant)
        decay = math.exp(-plant.time / time_constant)
        assert plant.state.piston_pressure == pytest.approx(piston_pressure * decay, rel=1e-7)
        assert plant.state.rod_pressure == pytest.approx(rod_pressure * decay, rel=1e-7)
        assert plant.state.piston_position == pytest.approx(x, abs=1e-12)


def test_a_pulled_closed_cylinder_cavitates_but_stays_finite():
    model = MODEL.with_changes(load_force=-6000.0)  # pulls the rod out, valve closed
    plant = HydraulicPlant(model, OPTIONS, PlantState.at_rest(MODEL))
    states = run(plant, 0.0, 1.0)
    assert np.all(np.isfinite(states))
    assert states[:, PP].min() == pytest.approx(OPTIONS.cavitation_pressure, abs=1.0)
    assert states[:, [PP, PR]].min() >= OPTIONS.cavitation_pressure


@pytest.mark.parametrize('load', [9000.0, -7500.0])
def test_a_load_beyond_the_cylinder_wins_against_the_open_valve_into_an_end_stop(load):
    model = MODEL.with_changes(load_force=load)
    low, high = model.holding_force_range
    assert not low <= load <= high and 'end stop' in model.unholdable_load(0.15)
    start = PlantState.at_rest(model)
    pushing_in = load > 0.0
    expected = ((MODEL.supply_pressure, MODEL.tank_pressure) if pushing_in
                else (MODEL.tank_pressure, MODEL.supply_pressure))
    assert (start.piston_pressure, start.rod_pressure) == expected
    against = MODEL.solenoid_force_limit if pushing_in else -MODEL.solenoid_force_limit
    states = run(HydraulicPlant(model, OPTIONS, start), against, 1.0)  # valve fully open
    assert np.all(np.isfinite(states))
    stroke_low, stroke_high = MODEL.stroke_limits
    stop = stroke_low if pushing_in else stroke_high
    # The stop carries what the chambers cannot: the load less PS on one side, PT on the other.
    depth = (abs(load) - (high if pushing_in else -low)) / OPTIONS.end_stop_stiffness
    assert states[-100:, X] == pytest.approx(stop + (-depth if pushing_in else depth),
                                             rel=0.0, abs=0.05 * depth)
    assert np.abs(states[-100:, V]).max() < 1e-4
    assert states[:, [PP, PR]].min() >= OPTIONS.cavitation_pressure


def test_current_follows_its_first_order_lag_exactly():
    plant = HydraulicPlant(MODEL, OPTIONS)
    tau = OPTIONS.current_time_constant
    plant.advance(10.0, tau)
    target = 10.0 / MODEL.solenoid_force_constant
    assert plant.state.coil_current == pytest.approx(target * (1 - math.exp(-1)), rel=1e-12)


def test_solenoid_force_is_limited():
    state = PlantState.at_rest(MODEL)._replace(coil_current=100.0)
    assert field(state)[W] == pytest.approx(MODEL.solenoid_force_limit / MODEL.spool_mass)


def test_flow_force_follows_eq_7():
    options = PlantOptions(flow_force=True)
    state = PlantState.at_rest(MODEL)._replace(spool_position=4e-4, spool_velocity=0.2)
    difference = (field(state, options=options)[W] - field(state)[W]) * MODEL.spool_mass
    orifice = MODEL.piston_flow_gain * math.sqrt(options.fluid_density / 2)  # Cd w
    drops = (MODEL.supply_pressure - state.piston_pressure,
             state.rod_pressure - MODEL.tank_pressure)
    jet = 2 * orifice * state.spool_position * sum(drops) * math.cos(math.radians(69.0))
    transient = (orifice * options.damping_length * state.spool_velocity
                 * sum(math.sqrt(2 * options.fluid_density * drop) for drop in drops))
    assert difference < 0
    assert difference == pytest.approx(-jet - transient, rel=1e-3)  # laminar blend: 1e-4


def command_sequence():
    """(hold [ms], u [N]): rest, small steps, a 20 Hz sine, spool into both stops, release."""
    sequence = [(20, 0.0), (40, 8.0), (30, -12.0)]
    sequence += [(5, 15.0 * math.sin(2 * math.pi * 20 * 5e-3 * k)) for k in range(10)]
    return sequence + [(40, 45.0), (30, -45.0), (40, 0.0)]


def test_integrator_matches_a_tight_tolerance_reference():
    """The plant against LSODA at rtol 1e-10.

    Radau at the same tolerances, 50 times slower, agrees with LSODA to 0.1 % of each bound
    below, to 11 % of the current's.
    """
    plant = HydraulicPlant(MODEL, OPTIONS)
    reference = np.array(plant.state)
    errors = []
    for hold_ms, force in command_sequence():
        samples = np.arange(1, hold_ms + 1) * 1e-3
        solution = solve_ivp(lambda t, y, u=force: true_vector_field(y, u, PACKED),
                             (0.0, samples[-1]), reference, method='LSODA', rtol=1e-10,
                             atol=[1e-12, 1e-10, 1e-6, 1e-6, 1e-13, 1e-10, 1e-12],
                             t_eval=samples)
        assert solution.success
        for k in range(hold_ms):
            plant.advance(force, 1e-3)
            errors.append(np.array(plant.state) - solution.y[:, k])
        reference = solution.y[:, -1]
    worst = np.abs(errors).max(axis=0)
    # Measured: 1.1 nm, 0.44 um/s, 2.7 Pa, 3.8 Pa, 4.1 nm, 18 um/s, 8e-11 A.
    tolerance = np.array([1e-8, 5e-6, 30.0, 40.0, 4e-8, 2e-4, 1e-9])
    assert np.all(worst < tolerance), f'largest errors {worst}'


@settings(max_examples=15, deadline=None)
@given(strategies.lists(
    strategies.tuples(strategies.integers(1, 60),
                      strategies.floats(-500.0, 500.0, allow_nan=False)),
    min_size=1, max_size=12))
def test_any_command_sequence_keeps_the_state_physical(sequence):
    plant = HydraulicPlant(MODEL, OPTIONS)
    low, high = MODEL.stroke_limits
    for hold_ms, force in sequence:
        states = run(plant, force, hold_ms * 1e-3)
        assert np.all(np.isfinite(states))
        assert states[:, X].min() > low - 2e-4 and states[:, X].max() < high + 2e-4
        assert states[:, [PP, PR]].min() >= OPTIONS.cavitation_pressure
        limit = MODEL.spool_travel_limit
        assert np.abs(states[:, Z]).max() < 1.1 * limit


def test_matched_plant_integrates_the_controller_model():
    options = PlantOptions(matched=True)
    plant = HydraulicPlant(MODEL, options)
    start = PlantState.at_rest(MODEL)
    force = 4.0
    run(plant, force, 0.05)
    solution = solve_ivp(lambda t, y: model_vector_field(MODEL, y, force), (0.0, 0.05),
                         np.array(start[:6]), method='LSODA', rtol=1e-11,
                         atol=[1e-13, 1e-11, 1e-5, 1e-5, 1e-14, 1e-11])
    # RK4 at the default 0.1 ms step: measured relative error 2e-6 on x-dot, 4e-6 on z-dot.
    assert np.array(plant.state[:6]) == pytest.approx(solution.y[:, -1], rel=2e-5, abs=1e-10)
    assert plant.state.coil_current == force / MODEL.solenoid_force_constant
    # The true plant differs from the model: the same command gives another state.
    true_plant = HydraulicPlant(MODEL, OPTIONS)
    run(true_plant, force, 0.05)
    assert abs(true_plant.state.piston_pressure - plant.state.piston_pressure) > 1e3


def test_advance_rejects_non_finite_commands_and_negative_durations():
    plant = HydraulicPlant(MODEL, OPTIONS)
    for force in (math.nan, math.inf):
        with pytest.raises(ValueError, match='force command must be finite'):
            plant.advance(force, 1e-3)
    with pytest.raises(ValueError, match='duration'):
        plant.advance(0.0, -1e-3)
    assert plant.time == 0.0 and plant.state == PlantState.at_rest(MODEL)


def test_options_are_validated():
    with pytest.raises(ValueError, match=r'integration_step = 0.0 s is outside'):
        PlantOptions(integration_step=0.0)
    with pytest.raises(ValueError, match='matched must be true or false'):
        PlantOptions(matched=1)
    with pytest.raises(ValueError, match='outside the stroke'):
        PlantState.at_rest(MODEL, 0.29)
