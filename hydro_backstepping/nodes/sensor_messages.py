"""The sensor topics' messages: what the plant publishes of one tick, what the controller reads.

Two ``JointState`` (joints ``spool`` and ``cylinder``: position, and velocity only where the
sensors measure it), two ``FluidPressure`` (the variance is the transducer noise squared) and
one ``Float64`` (the coil current, no header), in the order of ``SENSOR_TOPICS``: the sensor
table's (:mod:`~hydro_backstepping.core.sensor_table`), whose message type names
``MESSAGE_CLASSES`` maps onto the classes.  The plant publishes them, and the controller takes
them, as bytes (:mod:`~hydro_backstepping.nodes.cdr`).

``sensor_msgs/FluidPressure`` is *absolute* pressure by its definition, and its ``frame_id``
names the sensor.  The model, the sensors and the law work in gauge pressure (tank 0 Pa), so
the nodes convert at the edge with the shared ``ambient_pressure``: the plant publishes
``gauge + ambient``, the controller takes ``absolute - ambient``
(:class:`PressureReference`).  That round trip rounds (the sum has the coarser floating-point
spacing), so the offline twin reads its pressures through the same two operations
(:class:`WireSensors`) and stays equal to a lockstep trial bit for bit.  Each stamped sensor's
``header.frame_id`` is a plant parameter (``SENSOR_FRAMES``).
"""

import math
from typing import NamedTuple

from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Float64

from hydro_backstepping.core.sensor_table import FLOAT64, FLUID_PRESSURE, JOINT_STATE, SENSORS
from hydro_backstepping.nodes import cdr, topics
from hydro_backstepping.nodes.ros_parameters import InvalidParameterError, ParameterSpec, declare

# The message class of each message type the sensor table names.
MESSAGE_CLASSES = {JOINT_STATE: JointState, FLUID_PRESSURE: FluidPressure, FLOAT64: Float64}
SENSOR_TOPICS = tuple((topic, MESSAGE_CLASSES[topic.type]) for topic in topics.SENSORS)
JOINTS = tuple((topics.sensor_topic(sensor), sensor.joint) for sensor in SENSORS
               if sensor.joint is not None)

STANDARD_ATMOSPHERE = 101325.0  # [Pa]
# In the shared section (/**): the plant and the controller must convert with one value.
AMBIENT_PRESSURE = ParameterSpec(
    'ambient_pressure', STANDARD_ATMOSPHERE, 'Pa', (0.0, 2.0e5),
    'Ambient pressure: the pressure topics carry absolute pressure (sensor_msgs/FluidPressure), '
    'the model gauge pressure; the plant adds it, the controller subtracts it.', True)
# The controller's: what its pressure transducers read, to check against PT..PS at start.
PRESSURE_RANGE_SPECS = (
    ParameterSpec('pressure_range_low', -math.inf, 'Pa', (-math.inf, 1.0e8),
                  'Lowest pressure the transducers read (gauge, as the model); the controller '
                  'warns at start of a range that misses part of PT..PS (-.inf: not known).',
                  True),
    ParameterSpec('pressure_range_high', math.inf, 'Pa', (0.0, math.inf),
                  'Highest pressure the transducers read (gauge); .inf: not known.', True))
# The plant's parameter of each stamped sensor's header.frame_id, with its default.
SENSOR_FRAMES = {topics.sensor_topic(sensor): (f'sensor_frames.{sensor.name}',
                                               f'{sensor.name}_sensor')
                 for sensor in SENSORS if sensor.stamped}
SENSOR_FRAME_SPECS = tuple(
    ParameterSpec(name, default, '', None, f'header.frame_id of {topic.name}: where the '
                  'sensor sits.', True) for topic, (name, default) in SENSOR_FRAMES.items())


class PressureReference(NamedTuple):
    """Gauge pressure in the model, absolute pressure on the wire: ``ambient`` [Pa] apart."""

    ambient: float = STANDARD_ATMOSPHERE

    def absolute(self, gauge):
        """Return the absolute pressure [Pa] of a gauge pressure [Pa], as the plant sends it."""
        return gauge + self.ambient

    def gauge(self, absolute):
        """Return the gauge pressure [Pa] of an absolute one [Pa], as the controller takes it."""
        return absolute - self.ambient

    def received(self, gauge):
        """Return the gauge pressure [Pa] the controller takes when the plant sent ``gauge``."""
        return self.gauge(self.absolute(gauge))


def declare_pressure_reference(node):
    """Declare the shared ``ambient_pressure`` (read-only); return the PressureReference."""
    return PressureReference(declare(node, (AMBIENT_PRESSURE,))[AMBIENT_PRESSURE.name])


def declare_pressure_range(node):
    """Declare ``pressure_range_low`` and ``_high`` (read-only); return (low, high) [Pa]."""
    values = declare(node, PRESSURE_RANGE_SPECS)
    return tuple(values[spec.name] for spec in PRESSURE_RANGE_SPECS)


def bag_pressure_reference(settings_parameters):
    """Return the PressureReference of a bag's pressures from its controller settings.

    ``settings_parameters`` are the parameters of the bag's first ``controller/settings``
    message (None: the bag has none).  A controller that declares ``ambient_pressure`` took
    absolute pressures; a bag without it was recorded when the topics carried gauge pressure:
    ambient 0 Pa.
    """
    return PressureReference(float((settings_parameters or {}).get(AMBIENT_PRESSURE.name, 0.0)))


class WireSensors:
    """A sensor model whose pressures read as the controller takes them off the wire.

    The offline twin's sensors: ``measure`` gives what ``sensors.measure`` gives, each chamber
    pressure passed through :meth:`PressureReference.received`.
    """

    def __init__(self, sensors, reference):
        self.sensors = sensors
        self._received = reference.received

    def measure(self, state):
        """Return the Measurement of ``state`` as the controller reads it."""
        measurement = self.sensors.measure(state)
        return measurement._replace(
            piston_pressure=self._received(measurement.piston_pressure),
            rod_pressure=self._received(measurement.rod_pressure))


def declare_sensor_frames(node):
    """Declare each stamped sensor's frame parameter (read-only); return ``{topic: frame_id}``.

    Raises
    ------
    InvalidParameterError
        For a frame that is not a non-empty name without spaces or a leading ``/`` (tf2's rule).
    """
    frames, values = {}, declare(node, SENSOR_FRAME_SPECS)
    for topic, (name, default) in SENSOR_FRAMES.items():
        value = values[name]
        if not isinstance(value, str) or not value or value.startswith('/') \
                or any(character.isspace() for character in value):
            raise InvalidParameterError(
                f'{name} must be a frame name without spaces or a leading "/" (as tf2 '
                f'wants), e.g. {default!r}; got {value!r}')
        frames[topic] = value
    return frames


class TickAssembly:
    """Whether the samples of one tick are all in: the stamped sensors' latest stamps agree.

    The plant stamps the samples of one tick alike (``topics.STAMPED_SENSORS``); the coil
    current has no header and is not waited for.
    """

    def __init__(self):
        self._stamps = dict.fromkeys(topic.name for topic in topics.STAMPED_SENSORS)

    def complete(self, name, stamp_ns):
        """Take sensor ``name``'s sample of tick ``stamp_ns`` [ns]; True if it completes it."""
        stamps = self._stamps
        stamps[name] = stamp_ns
        return all(stamp == stamp_ns for stamp in stamps.values())


def stamp_nanoseconds(stamp):
    """Return a ``builtin_interfaces/Time`` as integer nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def joint_reading(msg, joint):
    """Return ``(position, velocity)`` of ``joint`` in a JointState (velocity None: absent).

    ``msg`` is a ``sensor_msgs/JointState`` or a decoded
    :class:`~hydro_backstepping.nodes.cdr.JointStateSample`.

    Raises
    ------
    ValueError
        Naming what the message lacks: the joint, or its position.
    """
    if joint not in msg.name:
        raise ValueError(f'no joint {joint!r} in the message (joints: {list(msg.name)})')
    index = msg.name.index(joint)
    if index >= len(msg.position):
        raise ValueError(f'joint {joint!r} has no position')
    return msg.position[index], msg.velocity[index] if index < len(msg.velocity) else None


class SensorMessages:
    """The five messages of one sensor tick, as bytes (:mod:`~hydro_backstepping.nodes.cdr`).

    Parameters
    ----------
    publishers : sequence of rclpy.publisher.Publisher
        One per topic of ``SENSOR_TOPICS``, in its order.
    frames : dict of Topic to str
        The ``header.frame_id`` of each stamped sensor (:func:`declare_sensor_frames`).
    reference : PressureReference
        The ambient pressure the pressures go out above.
    """

    def __init__(self, publishers, frames, reference):
        self._publishers = publishers
        # Each joint's message with and without a velocity.
        self._joints = tuple({measured: cdr.joint_state_template([joint], 1, int(measured),
                                                                 frame_id=frames[topic])
                              for measured in (False, True)} for topic, joint in JOINTS)
        self._pressures = tuple(cdr.fluid_pressure_template(frames[topic])
                                for topic in (topics.PISTON_PRESSURE, topics.ROD_PRESSURE))
        self._absolute = reference.absolute
        self._messages = ()

    def publish(self, measurement, stamp_ns, options):
        """Publish a :class:`~hydro_backstepping.core.estimation.Measurement`, stamped [ns].

        ``options`` are the SensorOptions: whether velocities are measured, the pressure noise.
        """
        spool, cylinder = (joint[options.measure_velocities] for joint in self._joints)
        piston, rod = self._pressures
        absolute = self._absolute
        variance = options.pressure_noise ** 2
        velocities = options.measure_velocities
        self._messages = (
            spool.pack(stamp_ns, measurement.spool_position,
                       *((measurement.spool_velocity,) if velocities else ())),
            cylinder.pack(stamp_ns, measurement.piston_position,
                          *((measurement.piston_velocity,) if velocities else ())),
            piston.pack(stamp_ns, absolute(measurement.piston_pressure), variance),
            rod.pack(stamp_ns, absolute(measurement.rod_pressure), variance),
            cdr.float64_bytes(measurement.coil_current))
        self.publish_again()

    def publish_again(self):
        """Publish the messages of the latest tick again."""
        for publisher, msg in zip(self._publishers, self._messages, strict=True):
            publisher.publish(msg)
