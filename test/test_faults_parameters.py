"""Every parameter at and just beyond its range, wrong types, unknown names, bad parameter files.

In process, for every parameter of both nodes (the tables the nodes declare from): the value at
each limit is accepted, the value just beyond it is rejected naming the parameter and range, at
start-up (``declare``) and at runtime (``set_parameters``: rejected, value unchanged), and so
does the core validator of the option class behind it.  Over real processes, a representative
subset: start-up ends with exit code 2 and one line; a running node rejects a change with the
reason and keeps its value.
"""

import math
import re
import subprocess
import sys

import pytest
import rclpy
import rclpy.exceptions
from rclpy.parameter import Parameter
import yaml

from hydro_backstepping.core.backstepping import BacksteppingTuning
from hydro_backstepping.core.control_loop import STALE_PERIODS
from hydro_backstepping.core.estimation import EstimatorOptions
from hydro_backstepping.core.extensions import ExtensionGains
from hydro_backstepping.core.laws import LAWS
from hydro_backstepping.core.parameters import ModelParameters
from hydro_backstepping.core.pid import PidGains
from hydro_backstepping.core.reference import REFERENCE_KINDS
from hydro_backstepping.nodes import controller_parameters, plant_node
from hydro_backstepping.nodes.ros_parameters import (
    CLOCK_SPECS,
    MODEL_SPECS,
    InvalidParameterError,
    declare,
    declare_clock_parameters,
    reject_unknown,
    specs_from,
)
from hydro_backstepping.nodes.sensor_messages import AMBIENT_PRESSURE
from hydro_backstepping.sim.plant import PistonFriction, PlantOptions, PlantState, PlantTruth
from hydro_backstepping.sim.sensors import SensorOptions
from hydro_backstepping.tools.share import config_file

from support.nodes import start_plant
from support.ros_harness import parameter_nodes
from support.services import get_parameter, set_parameter

MODEL = ModelParameters()
CONTROLLER = controller_parameters.controller_groups(MODEL, 1.0e-3)
PLANT = plant_node.plant_groups()
# (group, specs, the core class validating them or None, prefix of the names in that class)
GROUPS = [
    ('model', MODEL_SPECS, ModelParameters, ''),
    ('clock', CLOCK_SPECS, None, ''),
    ('pressure reference', (AMBIENT_PRESSURE,), None, ''),
    ('plant', PLANT.plant.specs, PlantOptions, ''),
    ('truth', PLANT.truth.specs, PlantTruth, 'truth.'),
    ('friction', PLANT.friction.specs, PistonFriction, 'friction.'),
    ('sensors', PLANT.sensors.specs, SensorOptions, ''),
    ('plant node', PLANT.node.specs + plant_node.initial_pressure_specs(
        PlantState.at_rest(MODEL)), None, ''),
    ('controller loop', CONTROLLER.loop.specs, None, ''),
    ('backstepping', CONTROLLER.backstepping.specs, BacksteppingTuning, 'backstepping.'),
    ('pid', CONTROLLER.pid.specs, PidGains, 'pid.'),
    ('reference', CONTROLLER.reference.specs, None, ''),
    ('extension', CONTROLLER.extension.specs, ExtensionGains, 'extension.'),
    ('estimator', CONTROLLER.estimator.specs, EstimatorOptions, 'estimator.'),
]
# Scalars in a range: rclpy checks the range of the descriptor (lists: the node's check).
RANGED = [(group, spec, cls, prefix) for group, specs, cls, prefix in GROUPS for spec in specs
          if spec.allowed is not None and spec.min_length is None]
TYPED = [(group, spec) for group, specs, _, _ in GROUPS for spec in specs]


def limits(spec):
    """(limit, value just beyond it, side) for each finite limit of ``spec``.

    Just beyond: 1e-5 of the span or of the limit past it.  rclpy accepts a double within
    ``Node.PARAM_REL_TOL`` (1e-6, relative) of a limit as on it; the core validators do not.
    """
    low, high = spec.allowed
    if isinstance(spec.default, int) and not isinstance(spec.default, bool):
        return [(low, low - 1, 'low'), (high, high + 1, 'high')]
    step = 1e-5 * (high - low) if math.isfinite(high - low) else 1e-5 * max(abs(low), 1.0)
    return [(limit, limit + sign * max(step, 1e-5 * abs(limit)), side)
            for limit, sign, side, is_open in ((low, -1.0, 'low', spec.open_bounds[0]),
                                               (high, 1.0, 'high', spec.open_bounds[1]))
            if math.isfinite(limit) and not is_open]


CASES = [pytest.param(spec, cls, prefix, limit, beyond, id=f'{spec.name}-{side}')
         for group, spec, cls, prefix in RANGED for limit, beyond, side in limits(spec)]


@pytest.fixture(scope='module')
def parameter_context():
    """One context for the module's nodes: an rclpy context takes a while to start."""
    with parameter_nodes('parameter_faults') as nodes:
        yield nodes


@pytest.fixture
def make_node(parameter_context):
    """Make nodes with overrides; the test's nodes are destroyed when it ends."""
    yield parameter_context.make
    parameter_context.destroy_nodes()


@pytest.mark.parametrize('time_mode', ['wall', 'lockstep'])
def test_use_sim_time_follows_the_time_mode_and_a_change_while_running_is_refused(
        make_node, time_mode):
    node = make_node(time_mode=time_mode)
    lockstep = declare_clock_parameters(node).lockstep
    assert node.get_parameter('use_sim_time').value is lockstep
    assert node.describe_parameter('use_sim_time').read_only
    (result,) = node.set_parameters([Parameter('use_sim_time', value=not lockstep)])
    assert not result.successful and 'read-only' in result.reason
    assert node.get_parameter('use_sim_time').value is lockstep


@pytest.mark.parametrize('time_mode, given', [('wall', True), ('lockstep', False)])
def test_a_start_up_use_sim_time_against_the_time_mode_is_refused(make_node, time_mode, given):
    node = make_node(time_mode=time_mode, use_sim_time=given)
    with pytest.raises(InvalidParameterError,
                       match=f'use_sim_time {str(given).lower()} contradicts time_mode '
                             f'{time_mode}: the clock follows the time mode'):
        declare_clock_parameters(node)
    # Given as the time mode has it, it is taken.
    agreeing = make_node(time_mode=time_mode, use_sim_time=not given)
    assert declare_clock_parameters(agreeing).lockstep is (not given)


def test_every_group_has_ranged_parameters_and_every_ranged_one_is_checked():
    assert {group for group, *_ in RANGED} == {group for group, *_ in GROUPS}
    assert len(CASES) >= 2 * len(RANGED) - sum(
        not math.isfinite(bound) or is_open for _, spec, _, _ in RANGED
        for bound, is_open in zip(spec.allowed, spec.open_bounds, strict=True))


def test_every_parameter_of_both_nodes_is_in_a_group_here():
    names = {spec.name for _, specs, _, _ in GROUPS for spec in specs}
    assert {spec.name for spec in CONTROLLER.specs} <= names
    assert {spec.name for group in PLANT for spec in group.specs} <= names


OPEN_LIMITS = [pytest.param(spec, limit, id=f'{spec.name}-{side}')
               for _, specs, _, _ in GROUPS for spec in specs if spec.allowed is not None
               for limit, is_open, side in zip(spec.allowed, spec.open_bounds, ('low', 'high'),
                                               strict=True)
               if is_open and math.isfinite(limit)]


@pytest.mark.parametrize('spec, limit', OPEN_LIMITS)
def test_an_open_limit_is_rejected_with_the_range(make_node, spec, limit):
    """The descriptors' ranges are closed: the limit passes rclpy, not the spec."""
    value = [limit] * max(1, spec.min_length or 0) if spec.min_length is not None else limit
    name = f'{spec.name}[0]' if spec.min_length is not None else spec.name
    with pytest.raises(InvalidParameterError, match=re.escape(
            f'{name} = {limit!r} {spec.unit} is outside its allowed range (')):
        declare(make_node(**{spec.name: value}), [spec])


def test_open_limits_include_the_reference_frequencies_and_times():
    names = {param.values[0].name for param in OPEN_LIMITS}
    assert {'reference.frequency', 'reference.frequencies', 'reference.move_time'} <= names


@pytest.mark.parametrize('name, value, reason', [
    ('law', 'fuzzy', "law 'fuzzy' is unknown; valid values are: backstepping, "),
    ('reference.kind', 'square', "reference.kind 'square' is unknown; valid values are: sine, "
                                 'multisine, point_to_point, hold, excitation'),
    ('reference.amplitudes', [0.01, -0.02], 'reference.amplitudes[1] = -0.02 m is outside its '
                                            'allowed range [0, inf)'),
    ('reference.waypoints', [0.1], 'reference.waypoints must be a list of at least 2 number(s) '
                                   'in m, got [0.1]'),
    ('reference.phase', math.inf, 'reference.phase = inf rad is outside its allowed range '
                                  '(-inf, inf)'),
    ('reference.frequency', 0.0, 'reference.frequency = 0.0 Hz is outside its allowed range '
                                 '(0, inf)'),
])
def test_a_group_rejects_a_change_with_the_reason_naming_the_parameter(
        make_node, name, value, reason):
    node = make_node()
    groups = controller_parameters.controller_groups(MODEL, 1.0e-3)
    for group in groups:
        group.declare(node)
    group = next(group for group in groups if name in group)
    with pytest.raises(InvalidParameterError) as error:
        group.candidate({name: value})
    assert str(error.value).startswith(reason)
    assert group.candidate({}) == group.build(group.current())  # the node's values stand


def test_the_descriptions_show_the_choices_and_the_element_range():
    specs = {spec.name: spec for spec in CONTROLLER.specs}
    assert specs['law'].describe().endswith(f'One of: {", ".join(LAWS)}.')
    assert specs['reference.kind'].describe().endswith(
        'One of: sine, multisine, point_to_point, hold, excitation.')
    assert specs['reference.frequencies'].describe().endswith(
        '[Hz] A list of at least 1 value, each in (0, inf).')
    assert specs['reference.amplitude'].describe().endswith('[m] Allowed: [0, inf).')
    assert specs['reference.amplitude'].descriptor().floating_point_range[0].from_value == 0.0


def test_a_field_two_reference_kinds_share_has_one_spec():
    for kind, cls in REFERENCE_KINDS.items():
        declared = {spec.name: spec for spec in CONTROLLER.reference.specs}
        for spec in specs_from(cls, prefix='reference'):
            assert declared[spec.name]._replace(default=None) == spec._replace(default=None), (
                kind, spec.name)


@pytest.mark.parametrize('spec, cls, prefix, limit, beyond', CASES)
def test_at_the_limit_accepted_just_beyond_rejected_at_start_and_at_runtime(
        make_node, spec, cls, prefix, limit, beyond):
    assert declare(make_node(**{spec.name: limit}), [spec]) == {spec.name: limit}
    with pytest.raises(InvalidParameterError, match=f'^{spec.name} is outside its allowed '
                                                    r'range \['):
        declare(make_node(**{spec.name: beyond}), [spec])
    node = make_node()
    declare(node, [spec._replace(read_only=False)])
    assert node.set_parameters([Parameter(spec.name, value=limit)])[0].successful
    result = node.set_parameters([Parameter(spec.name, value=beyond)])[0]
    assert not result.successful and spec.name in result.reason
    assert node.get_parameter(spec.name).value == limit  # unchanged
    if cls is not None:  # the core validator agrees
        field = spec.name.removeprefix(prefix)
        try:
            cls(**{field: limit})
        except ValueError as error:  # only a consistency rule may reject a limit
            assert 'outside its allowed range' not in str(error)
        with pytest.raises(ValueError, match=f'{field} = .* is outside its allowed range'):
            cls(**{field: beyond})


def wrong_type(default):
    if isinstance(default, bool):
        return 1
    if isinstance(default, int):
        return float(default)
    if isinstance(default, float):
        return round(default) if math.isfinite(default) else 1
    return 1.5  # strings and arrays


@pytest.mark.parametrize('spec', [pytest.param(spec, id=spec.name) for _, spec in TYPED])
def test_a_value_of_the_wrong_type_is_rejected_naming_the_type(make_node, spec):
    with pytest.raises(InvalidParameterError, match=f'^{spec.name} must be '):
        declare(make_node(**{spec.name: wrong_type(spec.default)}), [spec])
    node = make_node()
    declare(node, [spec._replace(read_only=False)])
    result = node.set_parameters([Parameter(spec.name, value=wrong_type(spec.default))])[0]
    assert not result.successful
    assert node.get_parameter(spec.name).value == spec.default


def test_an_unknown_name_is_rejected_with_the_closest_declared_one(make_node):
    specs = plant_node.NODE_SPECS
    node = make_node(comand_timeout=0.1)
    declare(node, specs)
    with pytest.raises(InvalidParameterError, match=r'unknown parameter\(s\) comand_timeout '
                                                    r'\(did you mean command_timeout\?\)'):
        reject_unknown(node)
    spelt_right = make_node(command_timeout=0.1)
    declare(spelt_right, specs)
    reject_unknown(spelt_right)  # no error
    with pytest.raises(rclpy.exceptions.ParameterNotDeclaredException):
        spelt_right.set_parameters([Parameter('comand_timeout', value=0.1)])


# Over real processes ------------------------------------------------------------------------

MODEL_CONTRADICTIONS = {'supply_pressure': 1.0e6, 'tank_pressure': 2.0e6}
# (node, file content, the message).  A value of another type than the same parameter's in an
# earlier parameter file is dropped by rcl without a word (the earlier value stays): the
# wrong-type cases therefore come as the only parameter file.
START_CASES = [
    ('plant', {'/**': MODEL_CONTRADICTIONS}, 'supply_pressure (1e+06 Pa) must be above'),
    ('controller', {'/**': MODEL_CONTRADICTIONS}, 'supply_pressure (1e+06 Pa) must be above'),
    ('controller', {'/**': {'rod_side_area': 2.0e-3}}, 'must be smaller than piston_area'),
    ('plant', {'hydraulic_plant': {'initial_piston_position': 0.29}},
     'initial piston position 0.29 m is outside the stroke [0.025, 0.275] m'),
    ('controller', {'backstepping_controller': {'reference.offset': 0.25}},
     'the reference reaches x_d = 0.3 m, above [0.03, 0.27] m'),
    ('plant', {'hydraulic_plant': {'command_timeout': 9.0e-4}},
     'command_timeout is outside its allowed range [0.001, 10] s'),
    ('controller', {'backstepping_controller': {'stale_periods': 1001}},
     'stale_periods is outside its allowed range [1, 1000]'),
    ('controller', {'backstepping_controller': {'stale_periods': 5.0}},
     'stale_periods must be an integer'),
    ('plant', {'/**': {'sensor_rate': 1000}},
     'sensor_rate must be a floating-point number'),
    ('plant', {'/**': {'time_mode': 'lockstep', 'control_rate': 300.0}},
     'time_mode lockstep: the control period (3.33333 ms) must be the sensor period (1 ms) '
     'or a whole multiple of it: choose control_rate = sensor_rate / N'),
    ('controller', {'/**': {'time_mode': 'lockstep', 'control_rate': 2000.0}},
     'time_mode lockstep: the control period (0.5 ms) must be the sensor period (1 ms) '
     'or a whole multiple of it: choose control_rate = sensor_rate / N'),
    ('controller', {'/**': {'time_mode': 'simulated'}},
     "time_mode 'simulated' is unknown; valid values are: lockstep, wall"),
    ('plant', {'hydraulic_plant': {'watchdog_timeout': 0.05}},
     'unknown parameter(s) watchdog_timeout'),
    ('controller', {'backstepping_controller': {'backstepping.k5': 1.0}},
     'unknown parameter(s) backstepping.k5'),
    ('plant', 'hydraulic_plant:\n  ros__parameters:\n    command_timeout: [0.05\n',
     "invalid ROS arguments (a malformed parameter file?): Failed to parse ROS arguments: "
     "Couldn't parse params file"),
    ('controller', 'backstepping_controller:\n  ros__parameters:\n  law: pid\n   x: 1\n',
     "invalid ROS arguments (a malformed parameter file?): Failed to parse ROS arguments: "
     "Couldn't parse params file"),
]
NODES = {'plant': ('hydro_backstepping.nodes.plant_node', 'hydraulic_plant'),
         'controller': ('hydro_backstepping.nodes.controller_node', 'backstepping_controller')}


@pytest.mark.dds
@pytest.mark.parametrize('node, content, message', START_CASES)
def test_a_bad_parameter_file_ends_the_start_with_one_line_and_exit_2(
        tmp_path, node, content, message):
    module, name = NODES[node]
    override = tmp_path / 'override.yaml'
    override.write_text(content if isinstance(content, str) else yaml.safe_dump(
        {section: {'ros__parameters': values} for section, values in content.items()}))
    files = [] if 'must be a' in message else ['--params-file', str(config_file())]
    result = subprocess.run([sys.executable, '-m', module, '--ros-args', *files,
                             '--params-file', str(override)],
                            capture_output=True, text=True, timeout=60)
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode == 2, result.stderr
    assert len(lines) == 1 and lines[0].startswith(f'{name}: invalid ')
    assert message in lines[0]


@pytest.mark.timeout(60)
def test_the_running_plant_rejects_bad_changes_with_a_reason_and_keeps_its_value(
        node_process, ros_node, tmp_path):
    start_plant(node_process, ros_node, tmp_path)
    node = '/hydraulic_plant'
    for value, reason in [(10.001, 'out of range'), (1, 'wrong parameter type'),
                          (-math.inf, 'out of range'), (math.nan, 'out of range')]:
        result = set_parameter(ros_node, 'command_timeout', value, node)
        assert not result.successful and reason in result.reason.lower().replace('_', ' ')
        assert get_parameter(ros_node, 'command_timeout', node) == 0.02
    # rclpy's reason does not name the parameter ('... undeclared parameter(s): []').
    result = set_parameter(ros_node, 'command_timeot', 0.05, node)
    assert not result.successful and 'undeclared parameter' in result.reason
    assert set_parameter(ros_node, 'command_timeout', 10.0, node).successful  # the limit
    assert get_parameter(ros_node, 'command_timeout', node) == 10.0


@pytest.mark.timeout(60)
def test_the_running_controller_rejects_bad_changes_with_a_reason_and_keeps_its_value(
        node_process, ros_node):
    process = node_process('hydro_backstepping.nodes.controller_node', '--ros-args',
                           '--params-file', config_file())
    ros_node.wait_for_publishers('solenoid/force_command', timeout=20.0)
    default = get_parameter(ros_node, 'backstepping.k2')
    for name, value, reason in [
            ('backstepping.k2', 1.0001e5, 'out of range'),
            ('backstepping.k2', 300, 'wrong parameter type'),
            ('backstepping.k2', math.nan, 'out of range'),
            ('backstepping.k5', 300.0, 'undeclared parameter'),
            ('reference.offset', 0.26, 'the reference reaches x d = 0.31 m, above'),
            ('stale_periods', 1001, 'read-only')]:
        result = set_parameter(ros_node, name, value)
        assert not result.successful, (name, value)
        assert reason in result.reason.lower().replace('_', ' '), result.reason
    assert get_parameter(ros_node, 'backstepping.k2') == default
    assert get_parameter(ros_node, 'stale_periods') == STALE_PERIODS
    assert process.poll() is None
