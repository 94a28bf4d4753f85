"""The loop's messages as bytes: decoded and packed as rclpy's typesupport and rosbags do.

Two independent implementations of CDR stand beside the codec: rclpy's (the rmw typesupport
the nodes would otherwise use) and rosbags' (pure Python, strict about a message's length).
"""

import math

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Float64, Float64MultiArray

from hydro_backstepping.core.control_loop import STATUS_FIELDS
from hydro_backstepping.nodes import cdr
from hydro_backstepping.nodes.status import decode, status_template

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
JOINT_STATE, FLUID_PRESSURE = 'sensor_msgs/msg/JointState', 'sensor_msgs/msg/FluidPressure'
NAMES = st.text(st.characters(exclude_characters='\x00', exclude_categories=('Cs',)),
                max_size=12)
DOUBLES = st.lists(st.floats(allow_nan=False), max_size=4)
STAMPS = st.tuples(st.integers(0, 2**31 - 1), st.integers(0, 999_999_999))


def stamped(message, stamp):
    message.header.stamp.sec, message.header.stamp.nanosec = stamp
    return message


def stamp_ns(stamp):
    return stamp[0] * 1_000_000_000 + stamp[1]


def rosbags_joint_state(stamp, frame_id, names, position, velocity, effort):
    types = TYPESTORE.types
    header = types['std_msgs/msg/Header'](
        stamp=types['builtin_interfaces/msg/Time'](sec=stamp[0], nanosec=stamp[1]),
        frame_id=frame_id)
    return types[JOINT_STATE](header=header, name=names, position=np.array(position),
                              velocity=np.array(velocity), effort=np.array(effort))


@settings(max_examples=200, deadline=None)
@given(STAMPS, NAMES, st.lists(NAMES, max_size=3), DOUBLES, DOUBLES, DOUBLES)
def test_a_joint_state_decodes_as_rclpy_and_rosbags_wrote_it(stamp, frame_id, names, position,
                                                             velocity, effort):
    message = stamped(JointState(name=names, position=position, velocity=velocity,
                                 effort=effort), stamp)
    message.header.frame_id = frame_id
    expected = cdr.JointStateSample(stamp_ns(stamp), tuple(names), tuple(position),
                                    tuple(velocity), tuple(effort))
    assert cdr.joint_state(bytes(serialize_message(message))) == expected
    fields = (stamp, frame_id, names, position, velocity, effort)
    for little_endian in (True, False):
        data = TYPESTORE.serialize_cdr(rosbags_joint_state(*fields), JOINT_STATE,
                                       little_endian=little_endian)
        assert cdr.joint_state(bytes(data)) == expected


def test_a_message_laid_out_as_one_before_decodes_from_its_own_bytes_only():
    """Same length: what differs (stamp, values, joint, frame, byte order) is read anew."""
    spool = cdr.joint_state_template(['spool'], 1, 1, 0, 'lvdt')
    first, second = spool.pack(1, 0.5, 2.0), spool.pack(2, -0.5, 3.0)
    valve = cdr.joint_state_template(['valve'], 1, 1, 0, 'lvdt').pack(3, 1.5, 4.0)
    framed = cdr.joint_state_template(['spool'], 1, 1, 0, 'base').pack(4, 2.5, 5.0)
    big_endian = TYPESTORE.serialize_cdr(
        rosbags_joint_state((0, 5), 'lvdt', ['spool'], [3.5], [6.0], []), JOINT_STATE,
        little_endian=False)
    assert len({len(first), len(valve), len(framed), len(big_endian)}) == 1
    assert cdr.joint_state(first) == cdr.JointStateSample(1, ('spool',), (0.5,), (2.0,), ())
    assert cdr.joint_state(second) == cdr.JointStateSample(2, ('spool',), (-0.5,), (3.0,), ())
    assert cdr.joint_state(valve) == cdr.JointStateSample(3, ('valve',), (1.5,), (4.0,), ())
    assert cdr.joint_state(framed) == cdr.JointStateSample(4, ('spool',), (2.5,), (5.0,), ())
    assert cdr.joint_state(bytes(big_endian)) == cdr.JointStateSample(
        5, ('spool',), (3.5,), (6.0,), ())
    assert cdr.joint_state(bytearray(first)) == cdr.joint_state(first)
    for frame_id in ('a', 'piston_pressure_sensor'):
        template = cdr.fluid_pressure_template(frame_id)
        for stamp, pressure in ((5, 1.0e5), (6, 2.0e5)):
            assert cdr.fluid_pressure(template.pack(stamp, pressure, 9.0)) == \
                cdr.FluidPressureSample(stamp, pressure, 9.0)


@settings(max_examples=200, deadline=None)
@given(STAMPS, NAMES, st.lists(NAMES, max_size=3), st.integers(0, 3), st.integers(0, 3),
       st.integers(0, 3), st.data())
def test_a_packed_joint_state_is_what_rclpy_and_rosbags_read(stamp, frame_id, names, positions,
                                                             velocities, efforts, data):
    values = [data.draw(st.lists(st.floats(allow_nan=False), min_size=count, max_size=count))
              for count in (positions, velocities, efforts)]
    template = cdr.joint_state_template(names, positions, velocities, efforts, frame_id)
    packed = template.pack(stamp_ns(stamp), *(value for field in values for value in field))
    message = deserialize_message(packed, JointState)
    assert (message.header.stamp.sec, message.header.stamp.nanosec) == stamp
    assert message.header.frame_id == frame_id and list(message.name) == names
    assert [list(message.position), list(message.velocity), list(message.effort)] == values
    # rosbags insists on the exact length: no padding is missing or extra.
    expected = TYPESTORE.serialize_cdr(rosbags_joint_state(stamp, frame_id, names, *values),
                                       JOINT_STATE)
    assert packed == bytes(expected)


@given(STAMPS, NAMES, st.floats(allow_nan=False), st.floats(allow_nan=False))
def test_a_fluid_pressure_packs_and_decodes_as_rclpy_does(stamp, frame_id, pressure, variance):
    """The frame id's length moves the doubles and their alignment padding."""
    packed = cdr.fluid_pressure_template(frame_id).pack(stamp_ns(stamp), pressure, variance)
    assert cdr.header_stamp_ns(packed) == stamp_ns(stamp)
    message = deserialize_message(packed, FluidPressure)
    assert ((message.header.stamp.sec, message.header.stamp.nanosec), message.header.frame_id,
            message.fluid_pressure, message.variance) == (stamp, frame_id, pressure, variance)
    written = stamped(FluidPressure(fluid_pressure=pressure, variance=variance), stamp)
    written.header.frame_id = frame_id
    assert (cdr.fluid_pressure(bytes(serialize_message(written)))
            == cdr.FluidPressureSample(stamp_ns(stamp), pressure, variance))
    assert len(packed) == len(TYPESTORE.serialize_cdr(
        TYPESTORE.deserialize_cdr(packed, FLUID_PRESSURE), FLUID_PRESSURE))


def test_a_float64_and_the_status_are_what_rclpy_reads_and_a_short_float64_is_malformed():
    for value in (0.0, -2.5, 1e300, math.inf):
        assert deserialize_message(cdr.float64_bytes(value), Float64).data == value
        assert cdr.float64(bytes(serialize_message(Float64(data=value)))) == value
    assert math.isnan(cdr.float64(cdr.float64_bytes(math.nan)))
    with pytest.raises(ValueError, match='malformed Float64'):
        cdr.float64(cdr.float64_bytes(1.0)[:11])
    values = [float(index) for index, _ in enumerate(STATUS_FIELDS)]
    status = deserialize_message(status_template().pack(None, *values), Float64MultiArray)
    assert decode(status) == dict(zip(STATUS_FIELDS, values, strict=True))
    assert (status.layout.dim[0].size, status.layout.dim[0].stride) == (len(values),) * 2


@given(STAMPS)
def test_a_clock_is_what_rclpy_writes_and_reads(stamp):
    written = Clock()
    written.clock.sec, written.clock.nanosec = stamp
    assert cdr.clock_bytes(stamp_ns(stamp)) == bytes(serialize_message(written))
    assert deserialize_message(cdr.clock_bytes(stamp_ns(stamp)), Clock) == written


@pytest.mark.parametrize('decode_bytes, template', [
    (cdr.joint_state, cdr.joint_state_template(['spool', 'cylinder'], 2, 2, 0, 'base')),
    (cdr.fluid_pressure, cdr.fluid_pressure_template()),
    (cdr.fluid_pressure, cdr.fluid_pressure_template('piston_pressure_sensor')),
])
def test_every_truncation_and_a_foreign_encapsulation_raise_a_value_error_naming_the_type(
        decode_bytes, template):
    whole = template.pack(123, *range(4 if decode_bytes is cdr.joint_state else 2))
    kind = 'JointState' if decode_bytes is cdr.joint_state else 'FluidPressure'
    decode_bytes(whole)
    for length in range(len(whole)):
        with pytest.raises(ValueError, match=kind):
            decode_bytes(whole[:length])
    with pytest.raises(ValueError, match=f'a {kind} must be plain CDR, encapsulation 0001 or '
                                         '0000; got 0007'):
        decode_bytes(b'\x00\x07' + whole[2:])
    with pytest.raises(ValueError, match='malformed stamped message'):
        cdr.header_stamp_ns(whole[:11])


def test_a_string_longer_than_the_message_and_bad_utf8_are_malformed():
    whole = bytearray(cdr.joint_state_template(['spool'], 1).pack(0, 1.0))
    name_length = 24  # encapsulation 4, stamp 8, frame id 4 + 1 and 3 of padding, count 4
    assert whole[name_length:name_length + 4] == (6).to_bytes(4, 'little')
    whole[name_length:name_length + 4] = (1000).to_bytes(4, 'little')
    with pytest.raises(ValueError, match='malformed JointState: a string of 1000 bytes runs'):
        cdr.joint_state(bytes(whole))
    whole[name_length:name_length + 4] = (6).to_bytes(4, 'little')
    whole[name_length + 4] = 0xFF
    with pytest.raises(ValueError, match='malformed JointState'):
        cdr.joint_state(bytes(whole))
