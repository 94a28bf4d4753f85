"""Declare the package's parameter sets as ROS parameters with descriptors, and read them back.

Every field of :class:`~hydro_backstepping.core.model_parameters.ModelParameters` (and of any
dataclass whose fields carry ``unit``, ``range`` and ``doc`` metadata, see
:mod:`hydro_backstepping.core.specs`) becomes a parameter of the same name whose descriptor holds
the description with its unit, the allowed range and, where asked, ``read_only``.  Values that
are out of range, of the wrong type or inconsistent raise :class:`InvalidParameterError` with
one sentence naming the parameter and what is allowed; a node's ``main`` turns it into a
message on stderr and exit code 2 with :func:`startup_failure`.

:class:`ParameterGroup` binds one group (a prefix and a dataclass, or a tuple of specs) to a
node, as control_toolbox's ``PidROS`` does a ``Pid``: both nodes declare, validate and read
their parameters through it.
"""

import array
from contextlib import contextmanager
from dataclasses import fields
import difflib
import sys
from typing import NamedTuple, Optional

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
)
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.parameter import Parameter
from rclpy.utilities import remove_ros_args

from hydro_backstepping.core.control_loop import control_ratio
from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.core.specs import Allowed, check_value, constraints

STARTUP_EXIT_CODE = 2


class InvalidParameterError(ValueError):
    """A parameter value that the node cannot start or run with."""


class ParameterSpec(NamedTuple):
    """One ROS parameter: name, default, unit, allowed (low, high) or None, doc, read-only.

    ``choices`` (a string parameter: the values it may take), ``open_bounds`` (whether low and
    high themselves are excluded) and ``min_length`` (a list of floats, each in the range) are
    those of :class:`~hydro_backstepping.core.specs.Allowed`.
    """

    name: str
    default: object
    unit: str
    allowed: Optional[tuple]
    doc: str
    read_only: bool = False
    choices: Optional[tuple] = None
    open_bounds: tuple = (False, False)
    min_length: Optional[int] = None

    @property
    def constraints(self):
        """The allowed values as :class:`~hydro_backstepping.core.specs.Allowed`."""
        low, high = self.allowed or (None, None)
        return Allowed(low, high, *self.open_bounds, self.choices, self.min_length)

    def describe(self):
        """Return the description shown by ``ros2 param describe``: doc, unit and range."""
        unit = f' [{self.unit}]' if self.unit else ''
        allowed = self.constraints.describe()
        return f'{self.doc}{unit} {allowed}' if allowed else f'{self.doc}{unit}'

    def descriptor(self):
        """Return the ParameterDescriptor: description, range and read-only flag.

        rclpy checks the (closed) range of a scalar; choices, open bounds and the elements of
        a list are checked by :meth:`check`.
        """
        descriptor = ParameterDescriptor(description=self.describe(), read_only=self.read_only)
        if self.allowed is not None and self.min_length is None:
            low, high = self.allowed
            if isinstance(self.default, int):
                descriptor.integer_range = [IntegerRange(from_value=low, to_value=high, step=1)]
            else:
                descriptor.floating_point_range = [
                    FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)]
        return descriptor

    def check(self, value):
        """Raise InvalidParameterError, one sentence naming this parameter, unless allowed."""
        try:
            check_value(self.name, value, self.default, self.unit, self.constraints)
        except ValueError as error:
            raise InvalidParameterError(str(error)) from None


def specs_from(cls, read_only=False, prefix=''):
    """Return a ParameterSpec for every field of the dataclass ``cls`` declared with ``spec``.

    With a ``prefix`` the parameters are named ``<prefix>.<field>`` (a YAML subsection).  A
    sequence's default becomes a list of floats, as ROS declares a double array.
    """
    start = f'{prefix}.' if prefix else ''
    specs = []
    for f in fields(cls):
        if 'unit' not in f.metadata or not f.init:
            continue
        allowed = constraints(f)
        default = ([float(value) for value in f.default] if allowed.min_length is not None
                   else f.default)
        specs.append(ParameterSpec(start + f.name, default, f.metadata['unit'], allowed.range,
                                   f.metadata['doc'], read_only, allowed.choices,
                                   (allowed.open_low, allowed.open_high), allowed.min_length))
    return tuple(specs)


MODEL_SPECS = specs_from(ModelParameters, read_only=True)

LOCKSTEP, WALL = 'lockstep', 'wall'
TIME_MODES = (LOCKSTEP, WALL)
# The rig's clocks, in the shared section (/**) with the model: both nodes must agree on them.
CLOCK_SPECS = (
    ParameterSpec('time_mode', WALL, '', None,
                  'What drives the loop: lockstep (the plant is the clock: simulated time, '
                  'physics advanced once the command for each control period arrived) or wall '
                  '(steady-clock timers, as hardware runs).', read_only=True, choices=TIME_MODES),
    ParameterSpec('sensor_rate', 1000.0, 'Hz', (10.0, 1e4),
                  'Rate of the sensor topics; the physics advances one period per tick.', True),
    ParameterSpec('control_rate', 1000.0, 'Hz', (10.0, 1e4),
                  'Rate of the control loop and the force command; in lockstep sensor_rate '
                  'or sensor_rate / N.', True),
)


class RigClock(NamedTuple):
    """The clock parameters of both nodes, checked."""

    time_mode: str  # LOCKSTEP or WALL
    sensor_period: float  # [s]
    control_period: float  # [s]
    control_every: int  # sensor periods per control period (1 in wall mode unless a multiple)

    @property
    def lockstep(self):
        """Whether the rig runs in simulated time."""
        return self.time_mode == LOCKSTEP


def rig_clock(values):
    """Check the CLOCK_SPECS values ``{name: value}``; return the RigClock.

    Raises
    ------
    InvalidParameterError
        For an unknown time mode, or in lockstep a control period that is not a whole
        multiple of the sensor period.
    """
    time_mode = values['time_mode']
    CLOCK_SPECS[0].check(time_mode)
    sensor_period, control_period = 1.0 / values['sensor_rate'], 1.0 / values['control_rate']
    try:
        control_every = control_ratio(control_period, sensor_period)
    except ValueError as error:
        if time_mode == LOCKSTEP:
            raise InvalidParameterError(f'time_mode lockstep: {error}') from None
        control_every = 1
    return RigClock(time_mode, sensor_period, control_period, control_every)


USE_SIM_TIME = 'use_sim_time'  # rclpy's own parameter: the node's clock follows /clock


def declare_clock_parameters(node):
    """Declare the shared clock parameters (read-only); return the RigClock.

    ``use_sim_time`` follows the time mode: true in lockstep (the node's clock follows
    ``/clock``), false in wall; it is then read-only, so a change while running is refused.

    Raises
    ------
    InvalidParameterError
        When a start-up ``use_sim_time`` contradicts the time mode.
    """
    clock = rig_clock(declare(node, CLOCK_SPECS))
    given = node.get_parameter(USE_SIM_TIME).value
    # rclpy has no public accessor for the overrides given to this node.
    if USE_SIM_TIME in node._parameter_overrides and given != clock.lockstep:
        raise InvalidParameterError(
            f'{USE_SIM_TIME} {str(given).lower()} contradicts time_mode {clock.time_mode}: '
            f'the clock follows the time mode (lockstep: simulated time from /clock, wall: '
            f'the system clock); leave {USE_SIM_TIME} out, or set time_mode')
    if node.describe_parameter(USE_SIM_TIME).read_only:
        return clock  # set by an earlier configure of this managed node
    node.set_parameters([Parameter(USE_SIM_TIME, Parameter.Type.BOOL, clock.lockstep)])
    node.set_descriptor(USE_SIM_TIME, ParameterDescriptor(
        type=ParameterType.PARAMETER_BOOL, read_only=True,
        description='Whether the node runs on simulated time from /clock: follows time_mode '
                    '(true in lockstep, false in wall).'))
    return clock


def _type_hint(default):
    if isinstance(default, bool):
        return 'true or false'
    if isinstance(default, int):
        return 'an integer'
    if isinstance(default, str):
        return 'a string'
    if isinstance(default, list):
        return 'a list of floating-point numbers (in YAML [0.5, 2.0], not [0.5, 2])'
    return 'a floating-point number (in YAML 20.0, not 20; 1.0e-6, not 1e-6)'


def declare(node, specs):
    """Declare ``specs`` on ``node`` and return their values, ``{name: value}``.

    A parameter declared already (a managed node configured again after a cleanup) keeps its
    declaration: its current value is returned, checked as a start-up value is.

    Raises
    ------
    InvalidParameterError
        When a value given at start-up (``--params-file``, ``-p``) has the wrong type or lies
        outside the allowed range.
    """
    values = {}
    for spec in specs:
        if node.has_parameter(spec.name):
            values[spec.name] = node.get_parameter(spec.name).value
            spec.check(values[spec.name])
            continue
        try:
            values[spec.name] = node.declare_parameter(
                spec.name, spec.default, spec.descriptor()).value
        except InvalidParameterTypeException:
            raise InvalidParameterError(
                f'{spec.name} must be {_type_hint(spec.default)}') from None
        except InvalidParameterValueException:
            unit = f' {spec.unit}' if spec.unit else ''
            raise InvalidParameterError(
                f'{spec.name} is outside its allowed range {spec.constraints.interval()}{unit} '
                f'({spec.doc})') from None
        spec.check(values[spec.name])
    return values


@contextmanager
def parameter_errors():
    """Treat a ValueError raised inside the ``with`` block as an InvalidParameterError."""
    try:
        yield
    except InvalidParameterError:
        raise
    except ValueError as error:
        raise InvalidParameterError(str(error)) from None


def build(cls, values, prefix=''):
    """Return ``cls(**values)``, its validation error raised as InvalidParameterError.

    With a ``prefix`` the names in ``values`` are ``<prefix>.<field>`` (see :func:`specs_from`).
    """
    if prefix:
        values = {name.removeprefix(f'{prefix}.'): value for name, value in values.items()}
    with parameter_errors():
        return cls(**values)


class ParameterGroup:
    """A group of parameters bound to a node: declare, validate a change, give the values.

    As control_toolbox's ``PidROS`` maps a prefix onto a ``Pid``'s gains, a group maps a
    prefix onto the fields of a dataclass declared with :func:`~hydro_backstepping.core.specs
    .spec` (:meth:`of`), or holds a tuple of :class:`ParameterSpec`.  ``make`` turns the
    group's values, by field name (the name without ``<prefix>.``), into what the node uses
    (by default the dataclass; for a tuple of specs the values themselves); a ValueError it
    raises is a consistency rule broken.

    Every value is checked by its spec (:meth:`ParameterSpec.check`: type, range, choices, the
    elements of a list), at start-up by :meth:`declare` and for a change by :meth:`candidate`,
    which builds the group whole from the current values and the changed ones.
    """

    def __init__(self, specs, make=None, prefix=''):
        self.specs = tuple(specs)
        self.prefix = prefix
        self._make = make
        self._specs = {spec.name: spec for spec in self.specs}
        self._node = None

    @classmethod
    def of(cls, dataclass, prefix='', read_only=False, runtime=None, make=None, defaults=None):
        """Group the fields of ``dataclass`` under ``prefix``.

        ``runtime``: the field names that stay writable when ``read_only`` is true.
        ``defaults``: an instance of ``dataclass`` whose values are declared as the defaults
        (a rig's model defaults) instead of the fields' own.
        """
        specs = specs_from(dataclass, read_only, prefix)
        if defaults is not None:
            specs = tuple(spec._replace(default=getattr(defaults, spec.name.rpartition('.')[2]))
                          for spec in specs)
        if runtime is not None:
            start = f'{prefix}.' if prefix else ''
            specs = tuple(spec._replace(read_only=spec.name.removeprefix(start) not in runtime)
                          for spec in specs)
        return cls(specs, make or dataclass, prefix)

    @property
    def dataclass(self):
        """The dataclass the group builds (made by :meth:`of`), else None."""
        return self._make if isinstance(self._make, type) else None

    @property
    def names(self):
        """The parameter names, in declaration order."""
        return tuple(self._specs)

    def __contains__(self, name):
        return name in self._specs

    def values(self, given=None):
        """``{name: value}`` of the group from ``given`` (a larger mapping), else the defaults.

        The offline twin of a trial reads a parameter file this way.
        """
        given = given or {}
        return {name: given.get(name, spec.default) for name, spec in self._specs.items()}

    def build(self, values):
        """Return what ``values`` (``{name: value}``, the group's names) make; no checks first.

        Raises
        ------
        InvalidParameterError
            When the values break a consistency rule of ``make``.
        """
        start = len(self.prefix) + 1 if self.prefix else 0
        fields = {name[start:]: values[name] for name in self._specs}
        if self._make is None:
            return fields
        with parameter_errors():
            return self._make(**fields)

    def checked(self, values):
        """Check every value of ``values`` (the group's names) by its spec; return the build."""
        for name, value in values.items():
            self._specs[name].check(value)
        return self.build(values)

    def declare(self, node):
        """Declare the group on ``node``; return what the start-up values make."""
        self._node = node
        return self.build(declare(node, self.specs))

    def current(self):
        """``{name: value}`` of the group on the node, as it stands."""
        return {name: self._node.get_parameter(name).value for name in self._specs}

    def candidate(self, changes):
        """Check the changes among ``changes`` (``{name: value}``); return what they make.

        Raises
        ------
        InvalidParameterError
            One sentence naming the parameter: a changed value its spec does not allow, or a
            consistency rule broken by the group's values with the changes.
        """
        mine = {name: value for name, value in changes.items() if name in self._specs}
        for name, value in mine.items():
            self._specs[name].check(value)
        return self.build({**self.current(), **mine})


def plain(value):
    """Return a parameter value as the YAML of a parameter file writes it (a list, not array)."""
    return list(value) if isinstance(value, (array.array, tuple)) else value


def declare_model_parameters(node):
    """Declare the shared model section (read-only) and return it as ModelParameters."""
    return build(ModelParameters, declare(node, MODEL_SPECS))


def reject_unknown(node):
    """Raise InvalidParameterError for a start-up value of a parameter ``node`` never declared.

    rclpy keeps such values (a misspelt name in a parameter file, ``-p``) without a word; a
    node calls this after its last ``declare`` so that a typo cannot leave a default in force.
    """
    # rclpy has no public accessor for the overrides given to this node.
    unknown = sorted(set(node._parameter_overrides) - set(node._parameters))
    if unknown:
        declared = list(node._parameters)
        names = ', '.join(
            name + ''.join(f' (did you mean {match}?)'
                           for match in difflib.get_close_matches(name, declared, n=1))
            for name in unknown)
        raise InvalidParameterError(
            f'unknown parameter(s) {names} for node {node.get_name()}; '
            f'`ros2 param list` on a running node shows the declared ones')


def non_ros_arguments(node_name, argv):
    """Return ``argv`` without its ROS arguments; exit 2 with one line when they do not parse.

    A malformed parameter file (YAML syntax) fails here, inside rcl, before any node exists.
    """
    try:
        return remove_ros_args(argv)
    except RuntimeError as error:  # rclpy's RCLInvalidROSArgsError
        print(f'{node_name}: invalid ROS arguments (a malformed parameter file?): {error}',
              file=sys.stderr)
        sys.exit(STARTUP_EXIT_CODE)


def startup_failure(node_name, error, stream=None):
    """Print ``<node>: invalid parameter: <message>`` to stderr; return the exit code, 2."""
    print(f'{node_name}: invalid parameter: {error}', file=stream or sys.stderr)
    return STARTUP_EXIT_CODE
