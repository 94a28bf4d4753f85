"""The nodes' new parameters over DDS: the plant's truth and friction, the extended laws."""

import time

import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.srv import GetParameters
from rclpy.parameter import Parameter

from hydro_backstepping.nodes.ros_parameters import specs_from
from hydro_backstepping.sim.plant import PistonFriction, PlantTruth

from support.nodes import start_plant
from support.services import call, get_parameter, set_parameter


def plant_parameters(ros_node, names):
    """Return ``{name: value}`` of the plant node's parameters ``names``."""
    response = call(ros_node, GetParameters, 'hydraulic_plant/get_parameters',
                    GetParameters.Request(names=names))
    return {name: Parameter.from_parameter_msg(ParameterMsg(name=name, value=value)).value
            for name, value in zip(names, response.values, strict=True)}


@pytest.mark.timeout(60)
def test_extended_laws_and_their_gains_change_while_running(running, ros_node):
    _, listener = running()
    for law in ('backstepping_integral', 'backstepping_adaptive', 'backstepping_observer'):
        result = set_parameter(ros_node, 'law', law)
        assert result.successful, result.reason
    result = set_parameter(ros_node, 'extension.integral', 2.0e4)
    assert result.successful, result.reason
    assert get_parameter(ros_node, 'extension.integral') == 2.0e4
    start = time.monotonic()
    listener.wait('steps of the observer law', lambda: len(listener.statuses_since(start)) > 20)
    assert all(status['fault'] == 0.0 for status in listener.statuses_since(start))
    result = set_parameter(ros_node, 'extension.flow_ratio_min', 2.0)
    assert not result.successful and 'extension.flow_ratio_min' in result.reason
    result = set_parameter(ros_node, 'extension.integral', -1.0)
    assert not result.successful and 'extension.integral' in result.reason


@pytest.mark.timeout(60)
def test_the_plant_declares_its_truth_and_friction_read_only(node_process, ros_node,
                                                              tmp_path):
    start_plant(node_process, ros_node, tmp_path, **{'truth.piston_flow_gain': 1.2,
                                                     'friction.coulomb': 100.0})
    names = {spec.name for spec in specs_from(PlantTruth, prefix='truth')
             + specs_from(PistonFriction, prefix='friction')}
    found = plant_parameters(ros_node, sorted(names))
    assert found['truth.piston_flow_gain'] == 1.2 and found['friction.coulomb'] == 100.0
    assert found['truth.load_mass'] == 1.0 and found['friction.breakaway'] == 0.0
    result = set_parameter(ros_node, 'truth.load_mass', 1.1, node='hydraulic_plant')
    assert not result.successful
