"""Write the parameter reference, ``docs/parameters.md``, from the specs the nodes declare.

    python -m hydro_backstepping.tools.parameter_reference            # print it
    python -m hydro_backstepping.tools.parameter_reference --write    # write docs/parameters.md
    python -m hydro_backstepping.tools.parameter_reference --check    # exit 1 if it differs

Every table row is one :class:`~hydro_backstepping.nodes.ros_parameters.ParameterSpec`: name,
unit, default, allowed values, whether it changes at runtime, and its description, taken from
the node's parameter groups (:func:`~hydro_backstepping.nodes.plant_node.plant_groups`,
:func:`~hydro_backstepping.nodes.controller_parameters.controller_groups`) and the shared and
real-time specs, in the order the nodes declare them.  Nothing here describes a parameter by
hand: a changed spec changes the page when it is written again.
"""

import argparse
from pathlib import Path
import re
import sys
from typing import NamedTuple

from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.nodes import topics
from hydro_backstepping.nodes.controller_parameters import controller_groups
from hydro_backstepping.nodes.managed import AUTOSTART
from hydro_backstepping.nodes.plant_node import (
    NODE_SPECS,
    initial_pressure_specs,
    plant_groups,
)
from hydro_backstepping.nodes.realtime import REALTIME_SPECS
from hydro_backstepping.nodes.ros_parameters import CLOCK_SPECS, MODEL_SPECS
from hydro_backstepping.nodes.sensor_messages import (
    AMBIENT_PRESSURE,
    PRESSURE_RANGE_SPECS,
    SENSOR_FRAME_SPECS,
)
from hydro_backstepping.sim.plant import PlantState, PlantTruth

REFERENCE = Path('docs') / 'parameters.md'
COMMAND = 'python -m hydro_backstepping.tools.parameter_reference --write'


class Section(NamedTuple):
    """One table of the reference: a title, what it is, its specs."""

    title: str
    about: str
    specs: tuple


def _default(specs, name):
    """Return the default of the spec called ``name`` among ``specs``."""
    return next(spec.default for spec in specs if spec.name == name)


def _rest_state(model):
    """Return the plant's state at rest at the default initial position, as the node does."""
    position = _default(NODE_SPECS, 'initial_piston_position')
    return PlantState.at_rest(PlantTruth().apply(model), position)


def _plain(text):
    """``text`` without Sphinx roles: ``:class:`~a.B``` becomes ```B```."""
    return re.sub(r':\w+:`~?(?:[\w.]+\.)?([^`.]+)`', r'`\1`', text)


def _group_sections(groups, node):
    """One Section per group of a node's groups (a NamedTuple of ParameterGroups)."""
    for name, group in zip(groups._fields, groups, strict=True):
        made = group.dataclass
        about = (f'`{made.__name__}`: {_plain(made.__doc__.strip().splitlines()[0])}' if made
                 else f'The `{name}` parameters of `{node}`.')
        yield Section(f'`{name}`', about, group.specs)


LIFECYCLE = Section('Lifecycle', '`autostart` and `realtime.*` are read when the node starts, '
                    'every other parameter when it is configured '
                    '([managed nodes](nodes.md#managed-nodes)).', (AUTOSTART,))


def sections():
    """Return ``{node section of the YAML: [Section, ...]}`` in the nodes' declaration order."""
    model = ModelParameters()
    period = 1.0 / _default(CLOCK_SPECS, 'control_rate')
    plant, controller = plant_groups(), controller_groups(model, period)
    return {
        '/**': [
            Section('Model', 'The valve, cylinder and load (`ModelParameters`), shared by both '
                    'nodes.', MODEL_SPECS),
            Section('Clock', 'What drives the loop, and its rates ([time modes](time-modes.md)).',
                    CLOCK_SPECS),
            Section('Pressures on the wire', 'The model is gauge, the pressure topics absolute.',
                    (AMBIENT_PRESSURE,))],
        topics.PLANT_NODE: [
            LIFECYCLE,
            *_group_sections(plant, topics.PLANT_NODE),
            Section('`realtime`', 'Scheduling of the node.', REALTIME_SPECS),
            Section('`sensor_frames`', "Each stamped sensor's `header.frame_id`.",
                    SENSOR_FRAME_SPECS),
            Section('Initial pressures', 'Declared after the rest; their defaults hold the '
                    'load at rest at `initial_piston_position`, here for the default model.',
                    initial_pressure_specs(_rest_state(model)))],
        topics.CONTROLLER_NODE: [
            LIFECYCLE,
            Section('Pressure transducers', 'What they read, checked against PT..PS at start '
                    '(a driver other than the simulated plant gets the check too).',
                    PRESSURE_RANGE_SPECS),
            *_group_sections(controller, topics.CONTROLLER_NODE),
            Section('`realtime`', 'Scheduling of the node.', REALTIME_SPECS)],
    }


def node_specs():
    """Return ``{YAML section: (ParameterSpec, ...)}``: every parameter of every section."""
    return {node: tuple(spec for section in node_sections for spec in section.specs)
            for node, node_sections in sections().items()}


def _value(value):
    """Return a default as YAML writes it."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(_value(element) for element in value) + ']'
    if isinstance(value, float):  # a double YAML reads as one: 20.0, 1.0e-06
        text = f'{value:.6g}'
        mantissa, _, exponent = text.partition('e')
        if '.' not in mantissa and mantissa.lstrip('-').isdigit():
            mantissa += '.0'
        return mantissa + (f'e{exponent}' if exponent else '')
    return str(value)


def _allowed(spec):
    """Return the allowed values of ``spec`` as a table cell."""
    allowed = spec.constraints
    if allowed.choices is not None:
        return ', '.join(f'`{choice}`' for choice in allowed.choices)
    if allowed.low is None:
        return 'true, false'
    if allowed.min_length is not None:
        length = f', at least {allowed.min_length}' if allowed.min_length else ''
        return f'a list, each in {allowed.interval()}{length}'
    return allowed.interval()


def _cell(text):
    return str(text).replace('|', '\\|')


def _row(spec):
    return '| ' + ' | '.join(_cell(cell) for cell in (
        f'`{spec.name}`', spec.unit, f'`{_value(spec.default)}`', _allowed(spec),
        'read-only' if spec.read_only else 'runtime', spec.doc)) + ' |'


def render():
    """Return the text of ``docs/parameters.md``."""
    lines = ['# Parameter reference', '',
             f'Generated from the parameter specs by `{COMMAND}`; do not edit by hand. '
             'Ranges are closed `[ ]` or open `( )`; "runtime" parameters change with '
             '`ros2 param set` (validated), the others are read at start-up. Units are SI. '
             '`config/default.yaml` sets them by these names (a dotted name is a YAML '
             'subsection), and `ros2 param describe` shows the same description, unit and '
             "range. Where a default follows from the model (the controller's gains, the "
             'initial pressures), the table gives it for the default model and control rate; '
             'a node derives it from the model it is given.', '']
    for node, node_sections in sections().items():
        lines += [f'## Both nodes: `{node}`' if node == '/**' else f'## `{node}`', '']
        for section in node_sections:
            lines += [f'### {section.title}', '', section.about, '',
                      '| name | unit | default | allowed | changes | description |',
                      '|---|---|---|---|---|---|',
                      *(_row(spec) for spec in section.specs), '']
    return '\n'.join(lines).rstrip('\n') + '\n'


def main(argv=None):
    """Print the reference, or write or check ``docs/parameters.md``."""
    parser = argparse.ArgumentParser(
        prog='python -m hydro_backstepping.tools.parameter_reference',
        description=__doc__.splitlines()[0])
    action = parser.add_mutually_exclusive_group()
    action.add_argument('--write', action='store_true', help='write the file')
    action.add_argument('--check', action='store_true',
                        help='exit 1 when the file differs from the specs')
    parser.add_argument('--output', type=Path, default=REFERENCE,
                        help=f'the file to write or check (default {REFERENCE})')
    options = parser.parse_args(argv)
    text = render()
    if options.write:
        options.output.write_text(text)
        print(f'wrote {options.output}')
    elif options.check:
        if not options.output.is_file() or options.output.read_text() != text:
            sys.exit(f'{options.output} differs from the parameter specs; run `{COMMAND}`')
    else:
        sys.stdout.write(text)


if __name__ == '__main__':
    main()
