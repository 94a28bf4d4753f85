"""Sampled closed loop on the true plant: the offline simulator and the law against the PID.

Default plant with realistic sensors, 1 kHz zero-order hold, 0.05 m / 0.5 Hz sine about mid
stroke (the default trial).  The errors are the true ones, x_d - x, after the 1 s ramp.
"""

from dataclasses import replace

import numpy as np
import pytest

from hydro_backstepping.core.capability import within_capability
from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.core.pid import PidGains, feedforward_gains
from hydro_backstepping.core.reference import Sine
from hydro_backstepping.core.tracking_controller import FAULT_CONDITION_27
from hydro_backstepping.sim.plant import PlantOptions
from hydro_backstepping.sim.sensors import SensorOptions
from hydro_backstepping.sim.simulation import RigWarning, Scenario

DURATION = 4.0
SETTLED = 2.0  # [s]: after the ramp and the start-up transient


def _errors(scenario):
    trajectory = scenario.run(DURATION)
    settled = trajectory.time >= SETTLED
    error = trajectory.tracking_error[settled]
    assert np.all(np.isfinite(trajectory.status)), 'non-finite controller signal'
    return trajectory, float(np.sqrt(np.mean(error ** 2))), float(np.max(np.abs(error)))


@pytest.fixture(scope='module')
def runs():
    model = ModelParameters()
    laws = {
        'backstepping': Scenario(law='backstepping'),
        'pid': Scenario(law='pid', pid_gains=PidGains.for_model(model, 1.0e-3,
                                                                 model_feedforward=False)),
        'pid_feedforward': Scenario(law='pid', pid_gains=replace(PidGains(),
                                                                 **feedforward_gains(model))),
    }
    return {name: _errors(scenario) for name, scenario in laws.items()}


def test_backstepping_converges_and_stays_bounded(runs):
    """The tracking error falls from its start-up size and stays within a few tens of um."""
    trajectory, rms, largest = runs['backstepping']
    assert rms < 15e-6 and largest < 50e-6
    faults = trajectory.status_signal('fault')
    assert np.count_nonzero(faults) == 0
    assert trajectory.status_signal('pressure_margin').min() > 0.1  # condition (27) held


def test_backstepping_beats_the_tuned_pid_without_feedforward(runs):
    """Same plant, sensors and reference: the law's RMS error is below the PID's."""
    _, backstepping, _ = runs['backstepping']
    _, pid, _ = runs['pid']
    _, pid_feedforward, _ = runs['pid_feedforward']
    print(f'\nRMS error: backstepping {backstepping * 1e6:.2f} um, PID {pid * 1e6:.2f} um '
          f'(ratio {pid / backstepping:.2f}), PID with feedforward {pid_feedforward * 1e6:.2f} um '
          f'(ratio {pid_feedforward / backstepping:.2f})')
    assert backstepping < pid


def test_matched_plant_tracks_to_the_um():
    """On the controller's own model with ideal sensors the sampled law tracks to a few um."""
    scenario = Scenario(plant=PlantOptions(matched=True), sensors=SensorOptions.ideal())
    _, rms, largest = _errors(scenario)
    assert rms < 5e-6 and largest < 1e-5


def test_simulator_is_repeatable():
    """A seeded scenario gives the same trajectory twice."""
    first = Scenario().run(0.3)
    second = Scenario().run(0.3)
    assert np.array_equal(first.plant, second.plant)
    assert np.array_equal(first.status, second.status)


@pytest.mark.parametrize('load', [9000.0, -7500.0])
def test_a_load_beyond_the_cylinder_is_flagged_as_27_and_nothing_goes_non_finite(load):
    """The load wins into an end stop; the law runs on guarded pressures and says (27)."""
    model = ModelParameters(load_force=load)
    with pytest.warns(RigWarning, match='beyond what the cylinder can hold'):
        trajectory = Scenario(model=model).run(3.0)
    assert np.all(np.isfinite(trajectory.plant)) and np.all(np.isfinite(trajectory.status))
    low, high = model.stroke_limits
    x = trajectory.plant_signal('piston_position')
    assert abs(x[-1] - (low if load > 0.0 else high)) < 1e-5  # in the end stop
    from_the_stop = x - x[-1] < 1e-5 if load > 0.0 else x[-1] - x < 1e-5
    faults = trajectory.status_signal('fault')[from_the_stop]
    assert np.all(faults == FAULT_CONDITION_27)
    assert np.abs(trajectory.status_signal('force')).max() <= model.solenoid_force_limit


def test_a_reference_faster_than_the_valve_saturates_the_force_and_stays_finite():
    """A 2 Hz, 50 mm sine asks 0.63 m/s of a valve that gives about 0.4: the force limits."""
    model = ModelParameters()
    reference = Sine(frequency=2.0)
    assert not within_capability(model, reference)
    with pytest.warns(RigWarning, match='asks for 1.. % of what the valve can give'):
        trajectory = Scenario(reference=reference).run(2.0)
    assert np.all(np.isfinite(trajectory.plant)) and np.all(np.isfinite(trajectory.status))
    force, law_force = (trajectory.status_signal(name) for name in ('force', 'law_force'))
    assert np.abs(force).max() == model.solenoid_force_limit
    assert np.mean(law_force != force) > 0.05
    low, high = model.stroke_limits
    x = trajectory.plant_signal('piston_position')
    assert low < x.min() and x.max() < high
