"""The sensor topics' messages: what the plant publishes of one tick, what the controller reads.

Two ``JointState`` (joints ``spool`` and ``cylinder``: position, and velocity only where the
sensors measure it), two ``FluidPressure`` (the variance is the transducer noise squared) and
one ``Float64`` (the coil current, no header), in the order of ``SENSOR_TOPICS``.  The plant
publishes them, and the controller takes them, as bytes (:mod:`~hydro_backstepping.nodes.cdr`).
"""

from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Float64

from hydro_backstepping.nodes import cdr, topics

SENSOR_TOPICS = ((topics.SPOOL_POSITION, JointState), (topics.CYLINDER_POSITION, JointState),
                 (topics.PISTON_PRESSURE, FluidPressure), (topics.ROD_PRESSURE, FluidPressure),
                 (topics.SOLENOID_CURRENT, Float64))
JOINTS = ((topics.SPOOL_POSITION, 'spool'), (topics.CYLINDER_POSITION, 'cylinder'))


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
    """

    def __init__(self, publishers):
        self._publishers = publishers
        # Each joint's message with and without a velocity.
        self._joints = tuple({measured: cdr.joint_state_template([joint], 1, int(measured))
                              for measured in (False, True)} for _, joint in JOINTS)
        self._pressure = cdr.fluid_pressure_template()
        self._messages = ()

    def publish(self, measurement, stamp_ns, options):
        """Publish a :class:`~hydro_backstepping.core.estimation.Measurement`, stamped [ns].

        ``options`` are the SensorOptions: whether velocities are measured, the pressure noise.
        """
        spool, cylinder = (joint[options.measure_velocities] for joint in self._joints)
        variance = options.pressure_noise ** 2
        velocities = options.measure_velocities
        self._messages = (
            spool.pack(stamp_ns, measurement.spool_position,
                       *((measurement.spool_velocity,) if velocities else ())),
            cylinder.pack(stamp_ns, measurement.piston_position,
                          *((measurement.piston_velocity,) if velocities else ())),
            self._pressure.pack(stamp_ns, measurement.piston_pressure, variance),
            self._pressure.pack(stamp_ns, measurement.rod_pressure, variance),
            cdr.float64_bytes(measurement.coil_current))
        self.publish_again()

    def publish_again(self):
        """Publish the messages of the latest tick again."""
        for publisher, msg in zip(self._publishers, self._messages, strict=True):
            publisher.publish(msg)
