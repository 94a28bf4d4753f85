"""Parameter declaration with descriptors and start-up errors, on an in-process rclpy node."""

import array
import io

import pytest

from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.core.specs import Allowed
from hydro_backstepping.nodes.ros_parameters import (
    MODEL_SPECS,
    InvalidParameterError,
    ParameterSpec,
    build,
    declare,
    declare_model_parameters,
    plain,
    startup_failure,
)
from hydro_backstepping.sim.sensors import SensorOptions

from support.ros_harness import parameter_nodes


@pytest.fixture
def make_node():
    with parameter_nodes('parameter_test') as make:
        yield make


def test_model_section_is_declared_read_only_with_unit_and_range(make_node):
    node = make_node(load_force=150.0)
    model = declare_model_parameters(node)
    assert model == ModelParameters(load_force=150.0)
    assert len(MODEL_SPECS) == len(ModelParameters.__dataclass_fields__)
    descriptor = node.describe_parameter('supply_pressure')
    assert descriptor.read_only
    assert descriptor.description.endswith('[Pa] Allowed: [10000, 1e+08].')
    assert (descriptor.floating_point_range[0].from_value,
            descriptor.floating_point_range[0].to_value) == (1e4, 1e8)


def test_out_of_range_type_and_consistency_errors_name_the_parameter(make_node):
    with pytest.raises(InvalidParameterError,
                       match=r'^bulk_modulus is outside its allowed range \[1e\+06, 1e\+11\] Pa'):
        declare_model_parameters(make_node(bulk_modulus=1.0))
    with pytest.raises(InvalidParameterError, match='^load_mass must be a floating-point'):
        declare_model_parameters(make_node(load_mass='heavy'))
    with pytest.raises(InvalidParameterError, match='must be above tank_pressure'):
        declare_model_parameters(make_node(tank_pressure=8.0e6))


def test_integer_and_boolean_specs_get_their_descriptors(make_node):
    node = make_node(seed=7)
    specs = (ParameterSpec('seed', 1, '', (0, 100), 'Noise seed.', True),
             ParameterSpec('matched', False, '', None, 'Matched model.'))
    assert declare(node, specs) == {'seed': 7, 'matched': False}
    seed = node.describe_parameter('seed')
    assert seed.read_only and seed.integer_range[0].to_value == 100
    assert not node.describe_parameter('matched').floating_point_range
    with pytest.raises(InvalidParameterError, match=r'^seed is outside .* \[0, 100\]'):
        declare(make_node(seed=101), specs[:1])
    with pytest.raises(InvalidParameterError, match='^matched must be true or false'):
        declare(make_node(matched=1), specs[1:])


def test_build_reports_dataclass_validation_as_a_parameter_error():
    with pytest.raises(InvalidParameterError, match='must be below pressure_range_high'):
        build(SensorOptions, {'pressure_range_low': 2e7})


def test_startup_failure_prints_one_line_and_returns_2():
    stream = io.StringIO()
    code = startup_failure('hydraulic_plant', InvalidParameterError('x is wrong'), stream)
    assert code == 2
    assert stream.getvalue() == 'hydraulic_plant: invalid parameter: x is wrong\n'


def test_integer_ranges_print_whole_and_arrays_as_lists():
    """A seed's range is [0, 2147483647], not [0, 2.14748e+09]; a change logs a list."""
    assert Allowed(0, 2147483647).interval() == '[0, 2147483647]'
    assert Allowed(0.0, 1e8).interval() == '[0, 1e+08]'
    assert plain(array.array('d', [0.5, 2.0])) == [0.5, 2.0]
    assert plain(3.0) == 3.0
