"""The package's layers import in one direction: core <- sim <- nodes <- tools.

``core`` and ``sim`` are plain Python: no rclpy, no message package, no ament or bag library,
so the paper's law, the plant and the offline closed loop run and test without ROS.  Every
import is read from the source (function-level ones too), not by importing the modules.
"""

import ast
from pathlib import Path

import pytest

PACKAGE = 'hydro_backstepping'
PACKAGE_ROOT = Path(__file__).resolve().parents[1] / PACKAGE
LAYERS = ('core', 'sim', 'nodes', 'tools')  # each may import only those before it
ROS_FREE = ('core', 'sim')
ROS_MODULES = ('rclpy', 'rosidl_runtime_py', 'ament_index_python', 'launch', 'launch_ros',
               'rosbags', 'mcap', 'mcap_ros2')


def imported_modules(source, module):
    """Return the absolute names of the modules ``source`` (module ``module``) imports."""
    package = module.rsplit('.', 1)[0]
    names = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names.extend(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ''
            if node.level:
                parent = package.rsplit('.', node.level - 1)[0] if node.level > 1 else package
                base = f'{parent}.{base}' if base else parent
            if base in (PACKAGE, *(f'{PACKAGE}.{layer}' for layer in LAYERS)):
                names.extend(f'{base}.{alias.name}' for alias in node.names)
            else:
                names.append(base)
    return names


def layer_of(module):
    """Return the layer of a ``hydro_backstepping`` module name, or None above the layers."""
    parts = module.split('.')
    return parts[1] if len(parts) > 1 and parts[1] in LAYERS else None


def violations(source, module):
    """Return one line per import of ``source`` that breaks the layer rules for ``module``."""
    layer = layer_of(module)
    allowed = LAYERS[:LAYERS.index(layer) + 1]
    problems = []
    for name in imported_modules(source, module):
        top = name.split('.')[0]
        if top == PACKAGE:
            target = layer_of(name)
            if target is not None and target not in allowed:
                problems.append(f'{module} ({layer}) imports {name} ({target})')
        elif layer in ROS_FREE and (top in ROS_MODULES or top.endswith('_msgs')):
            problems.append(f'{module} ({layer}) imports the ROS module {name}')
    return problems


def package_modules():
    """Return ``(module name, path)`` of every module in the package."""
    modules = []
    for path in sorted(PACKAGE_ROOT.rglob('*.py')):
        parts = path.relative_to(PACKAGE_ROOT.parent).with_suffix('').parts
        modules.append(('.'.join(parts[:-1] if parts[-1] == '__init__' else parts), path))
    return modules


def test_every_module_lives_in_a_layer():
    stray = [name for name, path in package_modules()
             if name != PACKAGE and layer_of(name) is None]
    assert stray == [], f'modules outside {LAYERS}: {stray}'
    assert {layer_of(name) for name, _ in package_modules()} - {None} == set(LAYERS)


@pytest.mark.parametrize('module, path', package_modules(), ids=lambda value: str(value))
def test_imports_follow_the_layers(module, path):
    if layer_of(module) is None:
        return
    assert violations(path.read_text(), module) == []


@pytest.mark.parametrize('module, source, expected', [
    ('hydro_backstepping.core.model', 'from hydro_backstepping.sim import plant',
     'imports hydro_backstepping.sim.plant (sim)'),
    ('hydro_backstepping.core.model', 'from ..nodes.topics import CLOCK',
     'imports hydro_backstepping.nodes.topics (nodes)'),
    ('hydro_backstepping.sim.plant', 'def f():\n    import rclpy\n',
     'imports the ROS module rclpy'),
    ('hydro_backstepping.sim.plant', 'from std_msgs.msg import Float64',
     'imports the ROS module std_msgs.msg'),
    ('hydro_backstepping.nodes.status', 'import hydro_backstepping.tools.report',
     'imports hydro_backstepping.tools.report (tools)'),
])
def test_a_wrong_import_is_caught(module, source, expected):
    problems = violations(source, module)
    assert len(problems) == 1 and problems[0].endswith(expected), problems


def test_allowed_imports_pass():
    assert violations('import numpy\nfrom hydro_backstepping.core import model\n'
                      'from . import specs', 'hydro_backstepping.sim.plant') == []
    assert violations('import rclpy\nfrom hydro_backstepping.sim.plant import HydraulicPlant',
                      'hydro_backstepping.nodes.plant_node') == []
