"""The time modes: one driver per mode and node, and nodes that never ask which mode runs."""

import ast
import inspect

import pytest

from hydro_backstepping.nodes import controller_node, plant_node
from hydro_backstepping.nodes.ros_parameters import LOCKSTEP, TIME_MODES, WALL
from hydro_backstepping.nodes.time_modes import DRIVERS, drivers
from hydro_backstepping.nodes.time_modes.controller_driver import ControllerDriver

PLANT_INTERFACE = ('start', 'pause', 'flush', 'report')
CONTROLLER_INTERFACE = ('new_run', 'start', 'stop', 'receive_time', 'took', 'final_zero',
                        'silence')
MODE_WORDS = {'lockstep', LOCKSTEP, WALL, 'LOCKSTEP', 'WALL'}


def test_every_time_mode_has_a_driver_for_each_node():
    assert set(DRIVERS) == set(TIME_MODES)
    for mode in TIME_MODES:
        plant, controller = drivers(mode)
        assert plant.SENSOR_QOS is not None, mode
        assert all(callable(getattr(plant, name, None)) for name in PLANT_INTERFACE), mode
        assert issubclass(controller, ControllerDriver), mode
        assert controller.READER_QOS is not None and controller.WRITER_QOS is not None, mode
        assert isinstance(controller.JUDGES_RATE, bool), mode
        assert all(callable(getattr(controller, name, None))
                   for name in CONTROLLER_INTERFACE), mode


def test_the_drivers_of_a_node_take_the_same_arguments():
    plants = {inspect.signature(drivers(mode).plant) for mode in TIME_MODES}
    controllers = {inspect.signature(drivers(mode).controller) for mode in TIME_MODES}
    assert len(plants) == 1 and len(controllers) == 1


def test_a_mode_without_drivers_is_refused_with_the_modes_there_are():
    with pytest.raises(ValueError, match='time_mode .realtime. has no drivers; the modes with '
                                         'drivers are wall, lockstep'):
        drivers('realtime')


def mode_tests(source):
    """Return where the code ``source`` names a time mode or asks for ``.lockstep``.

    Docstrings and the strings of log lines do not count: names, attributes and comparisons
    with a mode's name do.
    """
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Attribute) and node.attr in MODE_WORDS:
            found.append(f'line {node.lineno}: .{node.attr}')
        elif isinstance(node, ast.Name) and node.id in MODE_WORDS:
            found.append(f'line {node.lineno}: {node.id}')
        elif isinstance(node, ast.Compare):
            constants = [part for part in (node.left, *node.comparators)
                         if isinstance(part, ast.Constant)]
            found.extend(f'line {node.lineno}: == {part.value!r}' for part in constants
                         if part.value in MODE_WORDS)
    return found


@pytest.mark.parametrize('module', [controller_node, plant_node], ids=lambda m: m.__name__)
def test_a_node_never_asks_which_time_mode_runs(module):
    assert mode_tests(inspect.getsource(module)) == [], (
        'the driver of nodes.time_modes decides what differs between the modes')


def test_a_mode_test_is_found_and_a_log_line_is_not():
    source = ('"""In lockstep the plant is the clock."""\n'
              'if clock.lockstep:\n    log(f"lockstep: {mode}")\n'
              'if mode == "wall" or mode is LOCKSTEP:\n    pass\n')
    assert mode_tests(source) == ['line 2: .lockstep', "line 4: == 'wall'", 'line 4: LOCKSTEP']
