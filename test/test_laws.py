"""The registry of laws: one record per law, and a new law is a record the controller runs."""

import math
import os
import subprocess
import sys

import numpy as np
import pytest

from hydro_backstepping.core.capability import RigFrequencies
from hydro_backstepping.core.laws import (
    DEFAULT_LAW,
    LAW_ENTRY_POINTS,
    LAWS,
    MODE_TURN_LIMIT,
    REGISTRY,
    UNRESOLVED_MODES_LAW,
    default_law,
    law_named,
)
from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.core.sensor_table import Measurement
from hydro_backstepping.nodes.status import decode
from hydro_backstepping.sim.simulation import Scenario
from hydro_backstepping.tools.installed_files import config_file

from support.half_law import HALF
from support.listener import Listener
from support.nodes import controller_parameter_file
from support.paths import TEST_DIR, python_path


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


def test_a_law_that_inverts_the_modes_names_those_its_rate_does_not_resolve():
    """Each mode it inverts turns at most 1 rad a period; the PID inverts none; one line."""
    model = ModelParameters()
    frequencies = RigFrequencies.of(model, 1.0)
    assert law_named('pid').sampling_problems(model, 1.0 / 100.0) == []
    for name in LAWS:
        if name != 'pid':
            law = law_named(name)
            assert law.sampling_problems(model, 1.0e-3) == []
            # The hydraulic mode is the faster: at its rate exactly nothing is beyond.
            assert law.sampling_problems(model, MODE_TURN_LIMIT / frequencies.hydraulic) == []
    between, = law_named('backstepping').sampling_problems(model, 1.0 / 700.0)
    assert between.startswith('law backstepping at 700 Hz inverts the hydraulic mode (832 '
                              'rad/s, 1.2 rad a period), beyond the 1 rad a period')
    assert 'spool' not in between and 'raise control_rate to 833 Hz or more' in between
    slow, = law_named('backstepping_predictive').sampling_problems(model, 1.0 / 250.0)
    assert 'hydraulic mode (832 rad/s, 3.3 rad a period) and the spool mode (632 rad/s, 2.5 ' \
           'rad a period)' in slow and 'raise control_rate to 833 Hz' in slow


def test_the_default_law_is_the_predictive_where_the_rate_resolves_its_modes_else_the_pid():
    """A rig's own frequencies decide, not the default rig's; a law given is the law run."""
    model = ModelParameters()
    hydraulic = RigFrequencies.of(model, 1.0).hydraulic
    assert (DEFAULT_LAW, UNRESOLVED_MODES_LAW) == ('backstepping_predictive', 'pid')
    assert not REGISTRY[UNRESOLVED_MODES_LAW].sampling_problems(model, 1.0)
    assert default_law(model, 1.0e-3) == DEFAULT_LAW
    assert default_law(model, MODE_TURN_LIMIT / hydraulic) == DEFAULT_LAW
    assert default_law(model, 1.01 * MODE_TURN_LIMIT / hydraulic) == UNRESOLVED_MODES_LAW
    light = ModelParameters(load_mass=0.25 * model.load_mass)  # omega_h doubles: 1664 rad/s
    assert default_law(light, 1.0e-3) == UNRESOLVED_MODES_LAW
    assert default_law(light, 0.5e-3) == DEFAULT_LAW
    assert Scenario().law_name == DEFAULT_LAW
    assert Scenario(control_period=1.0 / 250.0).law_name == UNRESOLVED_MODES_LAW
    assert Scenario(controller_model=light).law_name == UNRESOLVED_MODES_LAW
    assert Scenario(law='backstepping', control_period=1.0 / 250.0).law_name == 'backstepping'


def test_a_registered_law_runs_in_the_controller_and_offline(monkeypatch):
    monkeypatch.setitem(REGISTRY, 'half_backstepping', HALF)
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


def _law_package(folder, record='HALF'):
    """Write the metadata of a package whose entry point names ``support.half_law.<record>``."""
    metadata = folder / 'half_law-1.0.dist-info'
    metadata.mkdir()
    (metadata / 'METADATA').write_text('Metadata-Version: 2.1\nName: half-law\nVersion: 1.0\n')
    (metadata / 'entry_points.txt').write_text(
        f'[{LAW_ENTRY_POINTS}]\nhalf_backstepping = support.half_law:{record}\n')
    return {'PYTHONPATH': python_path(folder, TEST_DIR)}


@pytest.mark.parametrize(('record', 'expected'), [
    ('HALF', "'pid', 'backstepping_integral', 'backstepping_adaptive', 'backstepping_observer', "
             "'backstepping_predictive', 'half_backstepping')"),
    ('NOT_A_LAW', "ValueError: entry point 'half_backstepping' = 'support.half_law:NOT_A_LAW' "
                  "of group 'hydro_backstepping.laws' is a str, not a "
                  'hydro_backstepping.core.laws.Law record'),
    ('TAKEN', "registers the law 'pid', whose name is taken: give the record another name"),
])
def test_another_package_adds_a_law_through_its_entry_point(tmp_path, record, expected):
    result = subprocess.run(
        [sys.executable, '-c', 'from hydro_backstepping.core.laws import LAWS; print(LAWS)'],
        env=dict(os.environ, **_law_package(tmp_path, record)), capture_output=True, text=True,
        timeout=60)
    assert expected in result.stdout + result.stderr, result.stderr


@pytest.mark.timeout(90)
def test_a_law_from_another_package_runs_on_the_controller_node(tmp_path, node_process,
                                                                start_feed, ros_node):
    """Installed beside the package, the law is a choice of the node's law parameter."""
    listener = Listener(ros_node)
    node_process('hydro_backstepping.nodes.controller_node', '--ros-args', '--params-file',
                 config_file(), '--params-file',
                 controller_parameter_file(tmp_path, {'law': 'half_backstepping'}),
                 env=_law_package(tmp_path))
    start_feed()
    listener.wait_matched()
    message, values = listener.wait_for_state('running')
    assert values['law'] == 'half_backstepping'
    listener.wait('a force from the law', lambda: any(
        decode(item.msg)['law_force'] != 0.0 for item in listener.statuses), timeout=15.0)
