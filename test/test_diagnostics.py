"""Diagnostics as diagnostic_updater writes them, and the aggregator file that groups them.

The aggregator is not installed here: its analyzer file is read and its match rules
(``contains``, ``startswith``, ``expected``, ``name``) are applied as GenericAnalyzer applies
them, to the status names the nodes publish.
"""

import re

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import pytest
import yaml

from hydro_backstepping.core.control_loop import ControlLoop, seconds
from hydro_backstepping.core.sensor_table import STAMPED_SENSORS
from hydro_backstepping.nodes import controller_reporting, plant_reporting, topics
from hydro_backstepping.nodes.controller_node import DIAGNOSTICS_PERIOD
from hydro_backstepping.nodes.controller_reporting import LoopMonitor
from hydro_backstepping.nodes.diagnostics import (
    ERROR,
    LEVEL_NAMES,
    OK,
    STALE,
    WARN,
    find_status,
    status_name,
    status_node,
)
from hydro_backstepping.nodes.plant_node import NODE_SPECS
from hydro_backstepping.nodes.ros_parameters import rig_clock
from hydro_backstepping.sim.simulation import Scenario
from hydro_backstepping.tools.installed_files import config_file

ANALYZER_TYPES = ('diagnostic_aggregator/GenericAnalyzer', 'diagnostic_aggregator/AnalyzerGroup')
PLANT_DIAGNOSTICS_PERIOD = 1.0 / next(spec.default for spec in NODE_SPECS
                                      if spec.name == 'diagnostics_rate')  # [s]


class Named:
    """A node as status_name sees it: its fully qualified name."""

    def __init__(self, fully_qualified_name):
        self.fully_qualified_name = fully_qualified_name

    def get_fully_qualified_name(self):
        return self.fully_qualified_name


def published_names(namespace=''):
    """Return the status names the two nodes publish under ``namespace``, with each node."""
    return {status_name(Named(f'{namespace}/{topics.PLANT_NODE}'), plant_reporting.TASK):
            topics.PLANT_NODE,
            status_name(Named(f'{namespace}/{topics.CONTROLLER_NODE}'), controller_reporting.TASK):
            topics.CONTROLLER_NODE}


def generic_analyzers(section, path=''):
    """Yield (path, GenericAnalyzer parameters) of an analyzers section, groups flattened."""
    for name, analyzer in section.items():
        if not isinstance(analyzer, dict):
            continue  # the section's own path
        assert analyzer['type'] in ANALYZER_TYPES, (name, analyzer['type'])
        here = f'{path}/{analyzer["path"]}'
        if analyzer['type'].endswith('AnalyzerGroup'):
            yield from generic_analyzers(analyzer['analyzers'], here)
        else:
            yield here, analyzer


def matches(analyzer, name):
    """Whether a GenericAnalyzer takes the status ``name``."""
    return (any(part in name for part in analyzer.get('contains', ()))
            or any(name.startswith(start) for start in analyzer.get('startswith', ()))
            or name in analyzer.get('expected', ())
            or any(re.match(pattern, name) for pattern in analyzer.get('name', ())))


def test_a_status_is_named_node_colon_task_and_found_by_its_node_old_names_too():
    assert status_name(Named('/rig1/hydraulic_plant'), 'rig') == '/rig1/hydraulic_plant: rig'
    for name in ('/hydraulic_plant: rig', '/rig1/hydraulic_plant: rig', 'hydraulic_plant',
                 '/hydraulic_plant'):
        assert status_node(name) == 'hydraulic_plant'
    array = DiagnosticArray(status=[DiagnosticStatus(name='/backstepping_controller: control '
                                                          'loop', hardware_id='none')])
    assert find_status(array, 'backstepping_controller') is array.status[0]
    assert find_status(array, 'hydraulic_plant') is None
    assert topics.DIAGNOSTICS.name == '/diagnostics' == topics.DIAGNOSTICS.path('/rig1')
    assert plant_reporting.HARDWARE_ID and controller_reporting.HARDWARE_ID == 'none'
    assert LEVEL_NAMES == {b'\x00': 'OK', b'\x01': 'WARN', b'\x02': 'ERROR', b'\x03': 'STALE'}


@pytest.mark.parametrize('namespace', ['', '/rig1'])
def test_the_aggregator_file_groups_each_nodes_status_under_one_analyzer(namespace):
    document = yaml.safe_load(config_file('diagnostic_aggregator.yaml').read_text())
    analyzers = dict(generic_analyzers(document['analyzers']['ros__parameters']))
    assert set(analyzers) == {'/Hydraulic rig/Plant', '/Hydraulic rig/Controller'}
    for name, node in published_names(namespace).items():
        taken = [path for path, analyzer in analyzers.items() if matches(analyzer, name)]
        group = 'Plant' if node == topics.PLANT_NODE else 'Controller'
        assert taken == [f'/Hydraulic rig/{group}']
    for path, analyzer in analyzers.items():
        # Stale only after several periods without a status: 10 Hz plant, 5 Hz controller.
        assert analyzer['timeout'] >= 4 * max(DIAGNOSTICS_PERIOD, PLANT_DIAGNOSTICS_PERIOD), path
        assert set(analyzer['expected']) <= set(published_names()), path


class Log:
    """A logger that drops what it is told."""

    def info(self, line):
        pass

    def warning(self, line):
        pass


def test_the_controllers_levels_stale_waiting_ok_running_warn_coasting_error_holding():
    controller, plant, sensors = Scenario().build()
    loop = ControlLoop.around(controller)
    monitor = LoopMonitor(loop, Log(), controller.model, rig_clock(
        {'time_mode': 'wall', 'sensor_rate': 1000.0, 'control_rate': 1000.0}))
    levels = {}

    def step(tick, fed):
        now = seconds(tick * 1_000_000)
        if fed:
            measurement = sensors.measure(plant.state)
            for sensor in STAMPED_SENSORS:
                loop.sample(sensor.topic, now, now, getattr(measurement, sensor.measurement))
        output = loop.step(now)
        monitor.stepped(now, output)
        plant.advance(output.force, loop.period)
        level, message, _ = monitor.diagnostics()
        levels.setdefault(LEVEL_NAMES[level], message)

    step(0, fed=False)
    for tick in range(1, 200):
        step(tick, fed=True)
    for tick in range(200, 200 + round((loop.watch.stale_limit + loop.coast_limit) / 1e-3) + 5):
        step(tick, fed=False)  # silent sensors: late, then missing
    assert list(levels) == ['STALE', 'OK', 'WARN', 'ERROR']
    assert levels['STALE'].startswith('waiting for sensors')
    assert levels['OK'] == 'running'
    assert levels['WARN'].startswith('coasting')
    assert levels['ERROR'].startswith('holding')
    assert (OK, WARN, ERROR, STALE) == tuple(LEVEL_NAMES)
