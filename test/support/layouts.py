"""The plotting layouts in config/ read as PlotJuggler and Foxglove read them, against a bag.

Neither tool is installed here.  PlotJuggler names a ROS 2 message's series
``<topic>/<field>/<field>`` with ``[i]`` after an array's field, and a ``JointState``'s
``<topic>/<joint>/position`` (velocity, effort); its custom series (``customMathEquations``)
take a linked source series.  Foxglove's Plot panel takes message paths
``<topic>.<field>[i]`` (a ``{field=="value"}`` filter after the topic), and a user script
publishes its ``output`` topic from its ``inputs``.  :func:`bag_series` lists what PlotJuggler
makes of a bag, :func:`resolve` follows a Foxglove path into a message of the bag;
:func:`check_plotjuggler` and :func:`check_foxglove` assert that a layout plots only what a bag
holds, each status field under its own name, with the default configuration's constants.
"""

from contextlib import closing
import json
import re
import xml.etree.ElementTree as ElementTree

import numpy as np
from rosbags.rosbag2 import Reader
import yaml

from hydro_backstepping.core.control_loop import STATUS_FIELDS
from hydro_backstepping.nodes import topics
from hydro_backstepping.tools.installed_files import config_file
from hydro_backstepping.tools.report import TYPESTORE

PLOTJUGGLER = 'plotjuggler_trial.xml'
FOXGLOVE = 'foxglove_trial.json'
FOXGLOVE_PATH = re.compile(
    r'^(?P<topic>/[^.{]+)(\{(?P<filter>[^}]*)\})?(?P<fields>(\.\w+(\[\d+\])?)+)$')


def first_messages(bag):
    """Return ``{topic: first message}`` of every topic in ``bag``, deserialized by rosbags."""
    messages = {}
    with closing(Reader(bag)) as reader:
        reader.open()
        for connection, _, data in reader.messages():
            if connection.topic not in messages:
                messages[connection.topic] = TYPESTORE.deserialize_cdr(data, connection.msgtype)
    return messages


def _flatten(prefix, value):
    """Yield the series names PlotJuggler's generic parser makes of a message field."""
    if hasattr(value, '__dataclass_fields__'):
        for name in value.__dataclass_fields__:
            yield from _flatten(f'{prefix}/{name}', getattr(value, name))
    elif isinstance(value, (list, tuple, np.ndarray)):
        for index, element in enumerate(value):
            yield from _flatten(f'{prefix}[{index}]', element)
    elif not isinstance(value, str):
        yield prefix


def bag_series(messages):
    """Return the numeric series PlotJuggler makes of ``{topic: message}``."""
    series = set()
    for topic, message in messages.items():
        if type(message).__name__ == 'sensor_msgs__msg__JointState':
            for kind in ('position', 'velocity', 'effort'):
                series.update(f'{topic}/{name}/{kind}'
                              for name, _ in zip(message.name, getattr(message, kind),
                                                 strict=False))
        else:
            series.update(_flatten(topic, message))
    return series


def plotjuggler_layout():
    """Return (curve names, {custom series name: (function, linked source)}) of the layout."""
    root = ElementTree.parse(config_file(PLOTJUGGLER)).getroot()
    curves = [curve.get('name') for curve in root.iter('curve')]
    snippets = {snippet.get('name'): (snippet.findtext('function').strip(),
                                      snippet.findtext('linked_source').strip())
                for snippet in root.iter('snippet')}
    return curves, snippets


def foxglove_layout():
    """Return the Foxglove layout document."""
    return json.loads(config_file(FOXGLOVE).read_text())


def script_topics(source):
    """Return (inputs, output) a Foxglove user script declares."""
    inputs = json.loads(re.search(r'export const inputs = (\[[^\]]*\]);', source).group(1))
    output = re.search(r'export const output = "([^"]+)";', source).group(1)
    return inputs, output


def split_path(path):
    """Return (topic, filter or None, [field or index, ...]) of a Foxglove message path."""
    match = FOXGLOVE_PATH.match(path)
    if match is None:
        raise ValueError(f'not a Foxglove message path: {path!r}')
    steps = []
    for name, index in re.findall(r'\.(\w+)(?:\[(\d+)\])?', match['fields']):
        steps.append(name)
        if index:
            steps.append(int(index))
    return match['topic'], match['filter'], steps


def resolve(message, steps):
    """Follow field names and indices into ``message``; return the value (KeyError: none)."""
    value = message
    for step in steps:
        if isinstance(step, int):
            if step >= len(value):
                raise KeyError(f'index {step} beyond the {len(value)} elements')
            value = value[step]
        elif not hasattr(value, step):
            raise KeyError(f'no field {step!r} in {type(value).__name__}')
        else:
            value = getattr(value, step)
    return value


SHARED = yaml.safe_load(config_file().read_text())['/**']['ros__parameters']
STATUS = topics.CONTROLLER_STATUS.path()
STATUS_INDEX = re.compile(rf'^{STATUS}(?:/|\.)data\[(\d+)\]$')
# What every layout must show of a trial (the report's plots).
SHOWN = {'reference_position', 'tracking_error', 'piston_pressure', 'rod_pressure',
         'supply_pressure', 'tank_pressure', 'force', 'period', 'compute_time',
         'sensor_latency'}


def check_plotjuggler(messages):
    """Assert the PlotJuggler layout's series exist in the bag ``{topic: message}``."""
    available = bag_series(messages)
    curves, snippets = plotjuggler_layout()
    assert curves and len(set(curves)) == len(curves)
    for curve in curves:
        assert curve in snippets or curve in available, f'{curve} is not in the bag'
    for name, (function, source) in snippets.items():
        assert source in available, f'{name}: linked source {source} is not in the bag'
        status_index = STATUS_INDEX.match(source)
        if status_index:  # a status field, under its own name
            assert (name, function) == (STATUS_FIELDS[int(status_index[1])], 'return value')
        elif function.startswith('return value - '):  # a gauge pressure of a pressure topic
            assert float(function.split(' - ')[1]) == SHARED['ambient_pressure']
            assert source == f'/cylinder/{name}/fluid_pressure'
        else:  # a model constant
            assert float(function.removeprefix('return ')) == SHARED[name]
    assert SHOWN <= set(curves)
    assert {'/cylinder/position/cylinder/position', '/spool/position/spool/position',
            '/solenoid/current/data'} <= set(curves)


def check_foxglove(messages):
    """Assert the Foxglove layout's message paths exist in the bag ``{topic: message}``."""
    layout = foxglove_layout()
    scripts = {}
    for script in layout['userNodes'].values():
        inputs, output = script_topics(script['sourceCode'])
        assert set(inputs) <= set(messages), f'{script["name"]} reads a topic not in the bag'
        # The fields its Output type declares.
        fields = re.search(r'type Output = \{([^}]*)\}', script['sourceCode']).group(1)
        scripts[output] = set(re.findall(r'(\w+): ', fields))
    labels = []
    panels = layout['configById']
    for key, panel in panels.items():
        if key.startswith('DiagnosticSummary!'):
            assert panel['topicToRender'] == topics.DIAGNOSTICS.name
            continue
        assert key.startswith('Plot!'), key
        for path in panel['paths']:
            topic, condition, steps = split_path(path['value'])
            labels.append(path['label'])
            if topic in scripts:
                assert steps[0] in scripts[topic], path
                if condition:
                    assert condition.split('==')[0] in scripts[topic], path
                continue
            assert topic in messages, f'{topic} is not in the bag'
            resolve(messages[topic], steps)
            status_index = STATUS_INDEX.match(path['value'])
            if status_index:
                assert path['label'] == STATUS_FIELDS[int(status_index[1])], path
    assert len(set(labels)) == len(labels) and SHOWN <= set(labels)
    named = set(_leaves(layout['layout']))
    assert named == set(panels), 'every panel is placed in the layout, and only those'
    script = next(iter(layout['userNodes'].values()))['sourceCode']
    for constant, name in (('AMBIENT_PRESSURE', 'ambient_pressure'),
                           ('SUPPLY_PRESSURE', 'supply_pressure'),
                           ('TANK_PRESSURE', 'tank_pressure')):
        value = re.search(rf'const {constant} = ([-+.\deE]+);', script).group(1)
        assert float(value) == SHARED[name]


def _leaves(node):
    if isinstance(node, str):
        yield node
    else:
        yield from _leaves(node['first'])
        yield from _leaves(node['second'])
