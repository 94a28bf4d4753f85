"""The documentation: the README a map, its links alive, the parameter reference generated."""

import re

import pytest
from rcl_interfaces.srv import ListParameters
import yaml

from hydro_backstepping.nodes import topics
from hydro_backstepping.nodes.ros_parameters import InvalidParameterError
from hydro_backstepping.tools import parameter_reference
from hydro_backstepping.tools.installed_files import config_file
from hydro_backstepping.tools.twin import flat_parameters

from support.nodes import start_plant
from support.paths import REPO
from support.services import call

README_LIMIT = 350  # lines: the README is a map, docs/ holds the rest
# Pages that other branches add; the README links them already.
LINK = re.compile(r'\]\(([^)#\s]+)(?:#[^)]*)?\)')
# Declared by rclpy itself on every node, not by the package.
RCLPY_PARAMETERS = {'use_sim_time', 'start_type_description_service'}


def markdown_files():
    return [REPO / 'README.md', *sorted((REPO / 'docs').rglob('*.md'))]


def test_the_readme_is_a_map_of_at_most_350_lines():
    lines = (REPO / 'README.md').read_text().splitlines()
    assert len(lines) <= README_LIMIT, (
        f'README.md has {len(lines)} lines, at most {README_LIMIT}: move the details into docs/')
    assert 'scripts/trial' in lines[8] and 'scripts/test' in lines[9], 'the two commands first'


@pytest.mark.parametrize('page', markdown_files(), ids=lambda path: str(path.relative_to(REPO)))
def test_every_relative_link_names_a_file_of_the_repository(page):
    missing = []
    for target in LINK.findall(page.read_text()):
        if re.match(r'[a-z]+:', target):
            continue  # https:, mailto:
        path = (page.parent / target).resolve()
        if not path.exists():
            missing.append(target)
    assert not missing, f'{page.name} links to files that do not exist: {missing}'


def test_the_parameter_reference_is_the_generation_of_the_specs():
    written = (REPO / parameter_reference.REFERENCE).read_text()
    assert written == parameter_reference.render(), (
        f'docs/parameters.md differs from the specs: run `{parameter_reference.COMMAND}`')


def test_the_reference_command_writes_and_checks_the_page(tmp_path, capsys):
    page = tmp_path / 'parameters.md'
    with pytest.raises(SystemExit, match='differs from the parameter specs; run'):
        parameter_reference.main(['--check', '--output', str(page)])
    parameter_reference.main(['--write', '--output', str(page)])
    assert page.read_text() == parameter_reference.render()
    parameter_reference.main(['--check', '--output', str(page)])  # passes: no SystemExit
    assert f'wrote {page}' in capsys.readouterr().out


def test_every_key_of_the_default_yaml_is_a_declared_parameter_inside_its_range():
    config = yaml.safe_load(config_file().read_text())
    specs = parameter_reference.node_specs()
    assert set(config) <= set(specs), f'sections of no node: {set(config) - set(specs)}'
    for section, content in config.items():
        declared = {spec.name: spec for spec in specs[section]}
        for name, value in flat_parameters(content['ros__parameters']).items():
            assert name in declared, f'{section}: {name} is not a parameter of {section}'
            try:
                declared[name].check(value)
            except InvalidParameterError as error:
                pytest.fail(f'config/default.yaml, {section}: {error}')


@pytest.mark.dds
def test_the_reference_lists_what_the_nodes_declare(node_process, ros_node, tmp_path,
                                                     start_controller):
    start_plant(node_process, ros_node, tmp_path)
    start_controller()
    specs = parameter_reference.node_specs()
    shared = {spec.name for spec in specs['/**']}
    for node in (topics.PLANT_NODE, topics.CONTROLLER_NODE):
        answer = call(ros_node, ListParameters, f'/{node}/list_parameters',
                      ListParameters.Request(), timeout=30.0)
        declared = set(answer.result.names) - RCLPY_PARAMETERS
        assert declared == shared | {spec.name for spec in specs[node]}, node
