"""A plant that departs from the shared model: truth factors and piston friction, by hand."""

import math

import numpy as np
import pytest

from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.sim.plant import (
    HydraulicPlant,
    PistonFriction,
    PlantOptions,
    PlantState,
    PlantTruth,
    pack_parameters,
    true_vector_field,
)

MODEL = ModelParameters()
V = 1  # index of the piston velocity


def test_default_truth_and_friction_change_nothing():
    assert PlantTruth().apply(MODEL) == MODEL
    plain = pack_parameters(MODEL, PlantOptions())
    assert np.array_equal(plain, pack_parameters(PlantTruth().apply(MODEL), PlantOptions(),
                                                 PistonFriction()))
    state = np.array([0.12, 0.03, 3.0e6, 3.2e6, 2e-4, 0.01, 0.1])
    assert np.array_equal(true_vector_field(state, 5.0, plain),
                          true_vector_field(state, 5.0, pack_parameters(
                              MODEL, PlantOptions(), PistonFriction())))


def test_truth_factors_scale_the_named_parameters_only():
    truth = PlantTruth(piston_flow_gain=1.2, rod_flow_gain=0.8, bulk_modulus=0.5,
                       load_mass=1.1, load_force=-2.0, internal_leakage=10.0)
    true = truth.apply(MODEL)
    assert true.piston_flow_gain == pytest.approx(1.2 * MODEL.piston_flow_gain)
    assert true.rod_flow_gain == pytest.approx(0.8 * MODEL.rod_flow_gain)
    assert true.bulk_modulus == pytest.approx(0.5e9)
    assert true.load_mass == pytest.approx(22.0)
    assert true.load_force == pytest.approx(-400.0)
    assert true.internal_leakage == pytest.approx(1e-12)
    assert true.external_leakage == MODEL.external_leakage
    assert true.supply_pressure == MODEL.supply_pressure
    plant = HydraulicPlant(MODEL, truth=truth)
    assert plant.model == MODEL and plant.true_model == true
    # it starts at rest against the true load: (8) balances -400 N
    state = plant.state
    assert (state.piston_pressure * MODEL.piston_area - state.rod_pressure
            * MODEL.rod_side_area) == pytest.approx(-400.0, rel=1e-9)


def test_a_heavier_true_load_accelerates_less_under_the_same_pressures():
    state = np.array([0.15, 0.0, 4.0e6, 3.0e6, 0.0, 0.0, 0.0])
    net = 4.0e6 * MODEL.piston_area - 3.0e6 * MODEL.rod_side_area - MODEL.load_force
    for factor in (0.8, 1.0, 1.25):
        packed = pack_parameters(PlantTruth(load_mass=factor).apply(MODEL), PlantOptions())
        acceleration = true_vector_field(state, 0.0, packed)[V]
        assert acceleration == pytest.approx(net / (factor * MODEL.load_mass), rel=1e-12)


def test_friction_by_hand_at_rest_sliding_and_near_breakaway():
    friction = PistonFriction(viscous=100.0, coulomb=100.0, breakaway=150.0,
                              stribeck_velocity=0.01, smoothing_velocity=1e-4)
    assert friction.force(0.0) == 0.0
    # sliding fast: F_C sign(v) + b_v v, the Stribeck term gone (exp(-100) ~ 4e-44)
    assert friction.force(0.1) == pytest.approx(100.0 + 10.0, rel=1e-12)
    assert friction.force(-0.1) == pytest.approx(-110.0, rel=1e-12)
    # just past the smoothing speed the peak towards F_S: tanh(20) = 1 - 8e-18
    assert friction.force(2e-3) == pytest.approx(
        0.2 + 100.0 + 50.0 * math.exp(-0.04), rel=1e-12)
    # odd and continuous through zero
    speeds = np.linspace(-1e-3, 1e-3, 2001)
    forces = np.array([friction.force(v) for v in speeds])
    assert np.allclose(forces, -forces[::-1], atol=1e-12)
    assert np.max(np.abs(np.diff(forces))) < 150.0 * 1e-6 / 1e-4 * 1.01


def test_a_net_force_below_coulomb_only_creeps():
    """Coulomb friction at rest: a net force F < F_C moves the piston at v_t artanh(F / F_C)."""
    friction = PistonFriction(coulomb=100.0, smoothing_velocity=1e-4)
    held = 60.0
    creep = 1e-4 * math.atanh(held / 100.0)
    assert friction.force(creep) == pytest.approx(held, rel=1e-12)
    # in the plant: pressures that push 60 N beyond the load, valve shut, no leakage, no bL
    model = MODEL.with_changes(internal_leakage=0.0, external_leakage=0.0, load_damping=0.0)
    packed = pack_parameters(model, PlantOptions(), friction)
    rest = PlantState.at_rest(model)
    pushing = rest._replace(piston_pressure=rest.piston_pressure + held / model.piston_area)
    at_creep = np.array(pushing._replace(piston_velocity=creep), dtype=float)
    assert true_vector_field(at_creep, 0.0, packed)[V] == pytest.approx(0.0, abs=1e-9)
    without = pack_parameters(model, PlantOptions())
    assert true_vector_field(at_creep, 0.0, without)[V] == pytest.approx(
        held / model.load_mass, rel=1e-3)


def test_friction_dissipates_coulomb_force_times_path_length():
    """Energy: over a to-and-fro motion the friction work is F_C times the distance slid."""
    friction = PistonFriction(coulomb=100.0, smoothing_velocity=1e-4)
    plant = HydraulicPlant(MODEL, friction=friction)
    period = 1e-4
    positions, work = [plant.state.piston_position], 0.0
    for k in range(4000):  # 0.4 s: two cycles of +-20 N solenoid force at 5 Hz
        force = 20.0 * math.copysign(1.0, math.sin(2.0 * math.pi * 5.0 * k * period))
        before = plant.state.piston_velocity
        plant.advance(force, period)
        after = plant.state.piston_velocity
        work += 0.5 * period * (friction.force(before) * before + friction.force(after) * after)
        positions.append(plant.state.piston_position)
    path = np.sum(np.abs(np.diff(positions)))
    assert path > 0.02  # it moved, both ways
    assert work == pytest.approx(100.0 * path, rel=2e-3)


def test_friction_slows_the_open_valve_by_its_force_over_the_flow_stiffness():
    """Steady motion with the valve held open: friction costs speed, never adds any."""
    speeds = {}
    for coulomb in (0.0, 300.0):
        plant = HydraulicPlant(MODEL, friction=PistonFriction(coulomb=coulomb))
        for _ in range(100):
            plant.advance(10.0, 1e-3)
        speeds[coulomb] = plant.state.piston_velocity
    assert 0.0 < speeds[300.0] < speeds[0.0]


def test_truth_and_friction_are_validated():
    with pytest.raises(ValueError, match='piston_flow_gain'):
        PlantTruth(piston_flow_gain=0.0)
    with pytest.raises(ValueError, match='breakaway'):
        PistonFriction(coulomb=100.0, breakaway=50.0)
    with pytest.raises(ValueError, match='smoothing_velocity'):
        PistonFriction(smoothing_velocity=0.0)
    with pytest.raises(ValueError, match='matched'):
        HydraulicPlant(MODEL, PlantOptions(matched=True), truth=PlantTruth(load_mass=1.2))
