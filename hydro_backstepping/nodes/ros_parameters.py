"""Declare the package's parameter sets as ROS parameters with descriptors, and read them back.

Every field of :class:`~hydro_backstepping.core.parameters.ModelParameters` (and of any dataclass
whose fields carry ``unit``, ``range`` and ``doc`` metadata, see
:mod:`hydro_backstepping.core.specs`) becomes a parameter of the same name whose descriptor holds
the description with its unit, the allowed range and, where asked, ``read_only``.  Values that
are out of range, of the wrong type or inconsistent raise :class:`InvalidParameterError` with
one sentence naming the parameter and what is allowed; a node's ``main`` turns it into a
message on stderr and exit code 2 with :func:`startup_failure`.
"""

from contextlib import contextmanager
import difflib
import sys
from typing import NamedTuple, Optional

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.parameter import Parameter
from rclpy.utilities import remove_ros_args

from hydro_backstepping.core.control_loop import control_ratio
from hydro_backstepping.core.parameters import ModelParameters, parameter_table

STARTUP_EXIT_CODE = 2


class InvalidParameterError(ValueError):
    """A parameter value that the node cannot start or run with."""


class ParameterSpec(NamedTuple):
    """One ROS parameter: name, default, unit, allowed (low, high) or None, doc, read-only."""

    name: str
    default: object
    unit: str
    allowed: Optional[tuple]
    doc: str
    read_only: bool = False

    def describe(self):
        """Return the description shown by ``ros2 param describe``: doc, unit and range."""
        unit = f' [{self.unit}]' if self.unit else ''
        if self.allowed is None:
            return f'{self.doc}{unit}'
        low, high = self.allowed
        return f'{self.doc}{unit} Allowed: [{low:g}, {high:g}].'

    def descriptor(self):
        """Return the ParameterDescriptor: description, range and read-only flag."""
        descriptor = ParameterDescriptor(description=self.describe(), read_only=self.read_only)
        if self.allowed is not None:
            low, high = self.allowed
            if isinstance(self.default, int):
                descriptor.integer_range = [IntegerRange(from_value=low, to_value=high, step=1)]
            else:
                descriptor.floating_point_range = [
                    FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)]
        return descriptor


def specs_from(cls, read_only=False, prefix=''):
    """Return a ParameterSpec for every field of the dataclass ``cls``.

    With a ``prefix`` the parameters are named ``<prefix>.<field>`` (a YAML subsection).
    """
    start = f'{prefix}.' if prefix else ''
    return tuple(ParameterSpec(start + name, default, unit, allowed, doc, read_only)
                 for name, default, unit, allowed, doc in parameter_table(cls))


MODEL_SPECS = specs_from(ModelParameters, read_only=True)

LOCKSTEP, WALL = 'lockstep', 'wall'
TIME_MODES = (LOCKSTEP, WALL)
# The rig's clocks, in the shared section (/**) with the model: both nodes must agree on them.
CLOCK_SPECS = (
    ParameterSpec('time_mode', WALL, '', None,
                  'What drives the loop: lockstep (the plant is the clock: simulated time, '
                  'physics advanced once the command for each control period arrived) or wall '
                  '(steady-clock timers, as hardware runs).', read_only=True),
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
    if time_mode not in TIME_MODES:
        raise InvalidParameterError(f'time_mode {time_mode!r} is unknown; valid time modes '
                                    f'are: {", ".join(TIME_MODES)}')
    sensor_period, control_period = 1.0 / values['sensor_rate'], 1.0 / values['control_rate']
    try:
        control_every = control_ratio(control_period, sensor_period)
    except ValueError as error:
        if time_mode == LOCKSTEP:
            raise InvalidParameterError(f'time_mode lockstep: {error}') from None
        control_every = 1
    return RigClock(time_mode, sensor_period, control_period, control_every)


def declare_clock_parameters(node):
    """Declare the shared clock parameters (read-only); return the RigClock.

    In lockstep this also turns on ``use_sim_time``: the node's clock follows ``/clock``.
    """
    clock = rig_clock(declare(node, CLOCK_SPECS))
    if clock.lockstep:
        node.set_parameters([Parameter('use_sim_time', Parameter.Type.BOOL, True)])
    return clock


def _type_hint(default):
    if isinstance(default, bool):
        return 'true or false'
    if isinstance(default, int):
        return 'an integer'
    return 'a floating-point number (in YAML 20.0, not 20; 1.0e-6, not 1e-6)'


def declare(node, specs):
    """Declare ``specs`` on ``node`` and return their values, ``{name: value}``.

    Raises
    ------
    InvalidParameterError
        When a value given at start-up (``--params-file``, ``-p``) has the wrong type or lies
        outside the allowed range.
    """
    values = {}
    for spec in specs:
        try:
            values[spec.name] = node.declare_parameter(
                spec.name, spec.default, spec.descriptor()).value
        except InvalidParameterTypeException:
            raise InvalidParameterError(
                f'{spec.name} must be {_type_hint(spec.default)}') from None
        except InvalidParameterValueException:
            low, high = spec.allowed
            unit = f' {spec.unit}' if spec.unit else ''
            raise InvalidParameterError(
                f'{spec.name} is outside its allowed range [{low:g}, {high:g}]{unit} '
                f'({spec.doc})') from None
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
