"""Dataclass fields that carry their unit, allowed range and description.

The option sets of the plant and the sensors declare their fields with :func:`spec`, as
:class:`~hydro_backstepping.core.parameters.ModelParameters` does, so that
:func:`~hydro_backstepping.core.parameters.parameter_table` lists them and the nodes build their
ROS parameter descriptors from the same table that validates the values.
"""

from dataclasses import field, fields
import math


def spec(default, unit, low, high, doc):
    """Declare one option: default, unit, closed range [low, high] and a description.

    Boolean options pass ``None`` for both limits.  A limit may be infinite, which then is an
    allowed value (a sensor range without clipping, for instance).
    """
    allowed = None if low is None else (low, high)
    return field(default=default, metadata={'unit': unit, 'range': allowed, 'doc': doc})


def check_ranges(instance):
    """Raise ValueError naming the first field of ``instance`` outside its type or range."""
    for f in fields(instance):
        value = getattr(instance, f.name)
        allowed = f.metadata['range']
        if allowed is None:
            if not isinstance(value, bool):
                raise ValueError(f'{f.name} must be true or false, got {value!r}')
            continue
        unit = f' {f.metadata["unit"]}' if f.metadata['unit'] else ''
        expected = int if isinstance(f.default, int) else (int, float)
        if not isinstance(value, expected) or isinstance(value, bool):
            kind = 'an integer' if expected is int else 'a number'
            raise ValueError(f'{f.name} must be {kind}{unit and " in" + unit}, got {value!r}')
        low, high = allowed
        if math.isnan(value) or not low <= value <= high:
            raise ValueError(f'{f.name} = {value!r}{unit} is outside its allowed range '
                             f'[{low:g}, {high:g}]')
