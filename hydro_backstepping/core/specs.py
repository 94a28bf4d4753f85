"""Dataclass fields that carry their unit, allowed values and description.

The option sets of the plant, the sensors, the laws and the references declare their fields with
:func:`spec`, as :class:`~hydro_backstepping.core.model_parameters.ModelParameters` does, so that
:func:`constraints` lists them and the nodes build their ROS parameter descriptors from the same
table that validates the values (:func:`check_ranges`, :func:`check_value`).

A field is one of: a boolean (no limits), a number in a range (an integer if its default is
one), a string that must be one of ``choices``, or a sequence of numbers (a tuple default), each
element in the range, with at least ``min_length`` elements.
"""

from dataclasses import field, fields
import math
from typing import NamedTuple, Optional


class Allowed(NamedTuple):
    """What a field accepts: a range (closed unless open), choices, or a sequence's length."""

    low: Optional[float] = None  # None: a boolean, or a string with choices
    high: Optional[float] = None
    open_low: bool = False  # low itself is not allowed (-inf: the value is finite)
    open_high: bool = False
    choices: Optional[tuple] = None  # a string: one of these
    min_length: Optional[int] = None  # a sequence of numbers, at least this long

    @property
    def range(self):
        """(low, high), or None for a boolean or a choice."""
        return None if self.low is None else (self.low, self.high)

    def interval(self):
        """Return the range as text: ``[0, inf)``, ``(0, 1e+03]``."""
        return (f'{"(" if self.open_low else "["}{_shown(self.low)}, '
                f'{_shown(self.high)}{")" if self.open_high else "]"}')

    def describe(self):
        """Return the allowed values as a sentence for a parameter's description."""
        if self.choices is not None:
            return f'One of: {", ".join(self.choices)}.'
        if self.low is None:
            return ''
        if self.min_length is not None:
            length = (f' of at least {self.min_length} value{"s" * (self.min_length > 1)}'
                      if self.min_length else '')
            return f'A list{length}, each in {self.interval()}.'
        return f'Allowed: {self.interval()}.'


def spec(default, unit, low, high, doc, *, open_low=False, open_high=False, choices=None,
         min_length=None):
    """Declare one option: default, unit, range [low, high], description, and what else.

    Boolean options and choices pass ``None`` for both limits.  A closed infinite limit is an
    allowed value (a sensor range without clipping, for instance); an open one (``open_low``,
    ``open_high``) excludes the limit itself: ``0, math.inf, open_low=True`` is ``> 0``, finite.
    ``choices``: the tuple of strings the value must be one of.  A tuple ``default`` makes a
    sequence of numbers, each in the range, at least ``min_length`` (default 1) long.
    """
    if isinstance(default, tuple) and min_length is None:
        min_length = 1
    allowed = Allowed(low, high, open_low, open_high, choices, min_length)
    return field(default=default, metadata={'unit': unit, 'range': allowed.range, 'doc': doc,
                                            'allowed': allowed})


def constraints(f):
    """Return the :class:`Allowed` of a dataclass field declared with :func:`spec`."""
    return f.metadata.get('allowed') or Allowed(*(f.metadata['range'] or (None, None)))


def _check_number(name, value, unit, allowed, expected=(int, float)):
    if not isinstance(value, expected) or isinstance(value, bool):
        kind = 'an integer' if expected is int else 'a number'
        raise ValueError(f'{name} must be {kind}{unit and " in" + unit}, got {value!r}')
    low, high = allowed.low, allowed.high
    inside = ((low < value if allowed.open_low else low <= value)
              and (value < high if allowed.open_high else value <= high))
    if math.isnan(value) or not inside:
        raise ValueError(f'{name} = {value!r}{unit} is outside its allowed range '
                         f'{allowed.interval()}')


def _shown(bound):
    """Return a bound as text: an integer whole (a seed's 2147483647), a float as ``:g``."""
    return str(bound) if isinstance(bound, int) else f'{bound:g}'


def check_value(name, value, default, unit, allowed):
    """Raise ValueError, one sentence naming ``name``, unless ``value`` is ``allowed``.

    Parameters
    ----------
    name : str
        What the message calls the value (a field, or a ROS parameter with its prefix).
    value : object
    default : object
        The declared default: its type says whether an integer is expected.
    unit : str
    allowed : Allowed
    """
    unit = f' {unit}' if unit else ''
    if allowed.choices is not None:
        if value not in allowed.choices:
            raise ValueError(f'{name} {value!r} is unknown; valid values are: '
                             f'{", ".join(allowed.choices)}')
        return
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ValueError(f'{name} must be a string, got {value!r}')
        return
    if allowed.low is None:
        if not isinstance(value, bool):
            raise ValueError(f'{name} must be true or false, got {value!r}')
        return
    if allowed.min_length is not None:
        if isinstance(value, (str, bytes)) or not hasattr(value, '__len__') \
                or len(value) < allowed.min_length:
            raise ValueError(f'{name} must be a list of at least {allowed.min_length} '
                             f'number(s){unit and " in" + unit}, got {value!r}')
        for index, element in enumerate(value):
            _check_number(f'{name}[{index}]', element, unit, allowed)
        return
    _check_number(name, value, unit, allowed,
                  int if isinstance(default, int) and not isinstance(default, bool)
                  else (int, float))


def check_ranges(instance, owner=''):
    """Raise ValueError naming the first field of ``instance`` outside its type or range.

    ``owner`` starts the message (``Sine amplitude = ...``).
    """
    start = f'{owner} ' if owner else ''
    for f in fields(instance):
        if 'unit' in f.metadata and f.init:
            check_value(start + f.name, getattr(instance, f.name), f.default,
                        f.metadata['unit'], constraints(f))
