"""Option groups declared under a prefix: names ``<prefix>.<field>``, built back by field."""

import pytest

from hydro_backstepping.nodes.ros_parameters import InvalidParameterError, build, specs_from
from hydro_backstepping.sim.plant import PistonFriction, PlantTruth


def test_prefixed_specs_name_every_field_and_build_strips_the_prefix():
    specs = specs_from(PlantTruth, read_only=True, prefix='truth')
    assert [spec.name for spec in specs][:2] == ['truth.piston_flow_gain', 'truth.rod_flow_gain']
    assert all(spec.read_only for spec in specs)
    values = {spec.name: spec.default for spec in specs}
    assert build(PlantTruth, values, prefix='truth') == PlantTruth()
    values['truth.load_mass'] = 1.2
    assert build(PlantTruth, values, prefix='truth').load_mass == 1.2


def test_a_prefixed_value_the_class_rejects_names_the_field():
    values = {spec.name: spec.default for spec in specs_from(PistonFriction, prefix='friction')}
    values.update({'friction.coulomb': 100.0, 'friction.breakaway': 50.0})
    with pytest.raises(InvalidParameterError, match='breakaway'):
        build(PistonFriction, values, prefix='friction')
