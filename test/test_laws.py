"""The registry of laws: one record per law, and a new law is a record the controller runs."""

import math

import numpy as np
import pytest

from hydro_backstepping.core.laws import LAWS, REGISTRY, Law, law_named
from hydro_backstepping.core.sensor_table import Measurement
from hydro_backstepping.sim.simulation import Scenario


def test_each_law_has_one_record_and_the_records_say_what_each_needs():
    assert LAWS == tuple(REGISTRY) and len(set(LAWS)) == len(LAWS) == 7
    assert all(REGISTRY[name].name == name for name in LAWS)
    assert {name for name in LAWS if REGISTRY[name].theorem_1} == {'backstepping',
                                                                   'backstepping_paper'}
    assert {name for name in LAWS if REGISTRY[name].paper_form} == {'backstepping_paper'}
    assert {name for name in LAWS if REGISTRY[name].positions_only} == {'pid'}
    assert {name for name in LAWS if REGISTRY[name].observed} == {'backstepping_observer',
                                                                  'backstepping_predictive'}
    assert {name for name in LAWS if REGISTRY[name].extended} == {
        name for name in LAWS if name.startswith('backstepping_') and name != 'backstepping_paper'}
    with pytest.raises(ValueError, match="unknown law 'nope'; valid laws are: backstepping, "):
        law_named('nope')


def _half_backstepping(inputs, estimates, state, reference, time):
    """Evaluate a law for the test: the weighted backstepping law's force, halved."""
    errors = inputs.compiled(state, reference)
    return errors._replace(force=0.5 * errors.force), None


def test_a_registered_law_runs_in_the_controller_and_offline(monkeypatch):
    monkeypatch.setitem(REGISTRY, 'half_backstepping',
                        Law('half_backstepping', _half_backstepping))
    full, _, _ = Scenario(law='backstepping').build()
    half, _, _ = Scenario(law='half_backstepping').build()
    assert half.law == 'half_backstepping'
    # A measurement off the reference, so that the law asks for a force.
    measurement = Measurement(0.152, 1e-5, 3.6e6, 3.4e6, 0.0)
    expected = full.step(0.0, measurement).law_force
    assert expected != 0.0
    assert half.step(0.0, measurement).law_force == pytest.approx(0.5 * expected, rel=1e-12)

    trajectory = Scenario(law='half_backstepping').run(0.5)
    error = trajectory.tracking_error
    assert np.all(np.isfinite(error)) and math.isfinite(float(np.max(np.abs(error))))
