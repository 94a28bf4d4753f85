"""The sensor table: one record per sensor, read by the loop, the simulator and the nodes."""

import math

from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.core.sensor_table import (
    CYLINDER_POSITION,
    READINGS,
    SENSORS,
    SOLENOID_CURRENT,
    STAMPED_SENSORS,
    Measurement,
    measurement_of,
)
from hydro_backstepping.core.sensor_watch import RANGE_MARGIN, Sample, sensor_channels
from hydro_backstepping.nodes import topics
from hydro_backstepping.nodes.sensor_messages import (
    JOINTS,
    MESSAGE_CLASSES,
    SENSOR_FRAMES,
    SENSOR_TOPICS,
)

MEASUREMENT = Measurement(0.15, 1e-4, 2.7e6, 3.05e6, 0.02, 0.01, -0.2)


def test_every_sensor_has_its_own_name_topic_and_measurement_field():
    for field in ('name', 'topic', 'measurement'):
        values = [getattr(sensor, field) for sensor in SENSORS]
        assert len(set(values)) == len(values), (field, values)


def test_a_measurement_holds_each_sensors_value_first_then_the_velocities_measured():
    values = Measurement._fields[:len(SENSORS)]
    assert set(values) == {sensor.measurement for sensor in SENSORS}
    assert set(Measurement._fields[len(SENSORS):]) == {
        sensor.velocity for sensor in SENSORS if sensor.velocity is not None}


def test_only_joint_states_carry_a_joint_and_a_velocity():
    for sensor in SENSORS:
        assert (sensor.joint is not None) == (sensor.message == 'sensor_msgs/msg/JointState')
        assert sensor.velocity is None or sensor.joint is not None


def test_the_readings_index_each_sensors_fields_of_a_measurement():
    assert [topic for topic, _, _ in READINGS] == [sensor.topic for sensor in SENSORS]
    for sensor, (_, value, velocity) in zip(SENSORS, READINGS, strict=True):
        assert MEASUREMENT[value] == getattr(MEASUREMENT, sensor.measurement)
        assert (velocity is None if sensor.velocity is None
                else MEASUREMENT[velocity] == getattr(MEASUREMENT, sensor.velocity))


def test_a_measurement_of_samples_takes_each_value_and_velocity_and_none_where_missing():
    samples = {sensor.topic: Sample(getattr(MEASUREMENT, sensor.measurement),
                                    sensor.velocity and getattr(MEASUREMENT, sensor.velocity),
                                    1.0, 1.0)
               for sensor in SENSORS}
    assert measurement_of(samples) == MEASUREMENT
    samples[SOLENOID_CURRENT.topic] = None
    assert measurement_of(samples) == MEASUREMENT._replace(coil_current=None)
    samples[CYLINDER_POSITION.topic] = Sample(0.15, None, 1.0, 1.0)
    assert measurement_of(samples).piston_velocity is None


def test_the_loops_channels_are_the_sensors_ranges_widened():
    model = ModelParameters()
    channels = sensor_channels(model)
    assert [channel.name for channel in channels] == [sensor.topic for sensor in SENSORS]
    for sensor, channel in zip(SENSORS, channels, strict=True):
        low, high = sensor.span(model)
        assert low < high
        assert math.isclose(channel.high - channel.low, (1 + 2 * RANGE_MARGIN) * (high - low))
        assert (channel.unit, channel.required) == (sensor.unit, sensor.required)


def test_the_nodes_topics_messages_and_frames_come_from_the_table():
    assert [(topic.name, topic.type, topic.doc) for topic in topics.SENSORS] == [
        (sensor.topic, sensor.message, sensor.doc) for sensor in SENSORS]
    assert topics.STAMPED_SENSORS == tuple(map(topics.sensor_topic, STAMPED_SENSORS))
    assert topics.CONTRACT_TOPICS[:len(SENSORS)] == topics.SENSORS
    assert [cls.__name__ for _, cls in SENSOR_TOPICS] == [
        sensor.message.rsplit('/', 1)[1] for sensor in SENSORS]
    assert set(MESSAGE_CLASSES) >= {sensor.message for sensor in SENSORS}
    assert [joint for _, joint in JOINTS] == [sensor.joint for sensor in SENSORS if sensor.joint]
    assert [name for name, _ in SENSOR_FRAMES.values()] == [
        f'sensor_frames.{sensor.name}' for sensor in STAMPED_SENSORS]


def test_the_contract_is_the_rigs_five_sensor_topics():
    assert [topic.name for topic in topics.SENSORS] == [
        'spool/position', 'cylinder/position', 'cylinder/piston_pressure',
        'cylinder/rod_pressure', 'solenoid/current']
    assert [topic.name for topic in topics.STAMPED_SENSORS] == [
        topic.name for topic in topics.SENSORS if topic != topics.SOLENOID_CURRENT]
