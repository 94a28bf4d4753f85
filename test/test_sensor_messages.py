"""The sensor topics as the message definitions mean them: absolute pressure, each sensor's frame.

The plant publishes ``gauge + ambient``, the controller takes ``absolute - ambient``; the twin
reads its sensors through the same two operations, and these tests hold the three together.
"""

from hypothesis import given
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import FluidPressure, JointState

from hydro_backstepping.core.sensor_table import Measurement
from hydro_backstepping.nodes import cdr, topics
from hydro_backstepping.nodes.sensor_messages import (
    AMBIENT_PRESSURE,
    SENSOR_FRAMES,
    SENSOR_TOPICS,
    STANDARD_ATMOSPHERE,
    PressureReference,
    SensorMessages,
    WireSensors,
    bag_pressure_reference,
)
from hydro_backstepping.sim.sensors import SensorOptions

FRAMES = {topic: default for topic, (_, default) in SENSOR_FRAMES.items()}
# Gauge pressures a chamber reads: the cavitation floor to beyond the transducer range.
GAUGE = st.floats(-1.0e5, 2.0e7)


class Fixed:
    """A sensor model that reads ``measurement`` whatever the state."""

    def __init__(self, measurement):
        self.measurement = measurement

    def measure(self, state):
        return self.measurement


class Recorder:
    """A publisher that keeps what it was given."""

    def __init__(self):
        self.published = []

    def publish(self, data):
        self.published.append(data)


def published_tick(measurement, reference):
    """Return the five messages SensorMessages publishes of ``measurement``, as bytes."""
    publishers = [Recorder() for _ in SENSOR_TOPICS]
    SensorMessages(publishers, FRAMES, reference).publish(
        measurement, 2_000_000, SensorOptions())
    return [publisher.published[-1] for publisher in publishers]


def test_the_ambient_pressure_is_one_atmosphere_and_read_only():
    assert (AMBIENT_PRESSURE.default, AMBIENT_PRESSURE.unit) == (101325.0, 'Pa')
    assert AMBIENT_PRESSURE.read_only and PressureReference().ambient == STANDARD_ATMOSPHERE


@given(GAUGE, GAUGE)
def test_the_pressures_go_out_absolute_with_each_sensors_frame_and_come_back_as_the_twin_reads(
        piston, rod):
    reference = PressureReference()
    measurement = Measurement(0.15, 1e-4, piston, rod, 0.01)
    messages = dict(zip((topic for topic, _ in SENSOR_TOPICS),
                        published_tick(measurement, reference), strict=True))
    twin = WireSensors(Fixed(measurement), reference).measure(None)
    for topic, gauge in ((topics.PISTON_PRESSURE, piston), (topics.ROD_PRESSURE, rod)):
        message = deserialize_message(messages[topic], FluidPressure)
        assert message.header.frame_id == FRAMES[topic]
        assert message.fluid_pressure == gauge + STANDARD_ATMOSPHERE  # absolute
        # What the controller node takes off the wire is what the twin reads, to the bit.
        taken = reference.gauge(cdr.fluid_pressure(messages[topic]).fluid_pressure)
        assert taken == getattr(twin, topic.name.split('/')[1])
    for topic in (topics.SPOOL_POSITION, topics.CYLINDER_POSITION):
        assert deserialize_message(messages[topic], JointState).header.frame_id == FRAMES[topic]
    assert twin._replace(piston_pressure=piston, rod_pressure=rod) == measurement


def test_the_round_trip_rounds_so_the_twin_must_round_as_the_wire_does():
    """Adding an atmosphere coarsens the spacing of small pressures: the wire is not exact."""
    reference = PressureReference()
    assert reference.received(0.1) != 0.1
    assert reference.received(3.0e6) == 3.0e6  # the sum stays in the same binade


def test_a_bag_says_absolute_by_its_controllers_ambient_pressure_and_an_old_one_is_gauge():
    assert bag_pressure_reference({'ambient_pressure': 9.5e4, 'law': 'pid'}).ambient == 9.5e4
    assert bag_pressure_reference({'law': 'pid'}).ambient == 0.0  # settings before the change
    assert bag_pressure_reference(None).ambient == 0.0  # a bag without controller/settings
    assert bag_pressure_reference(None).gauge(2.5e6) == 2.5e6
