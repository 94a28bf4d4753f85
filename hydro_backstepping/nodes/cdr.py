"""The loop's messages as bytes on the wire, which the plant and the controller publish and take.

rclpy builds a Python message from each sample it takes, field by field through the message
class's checking setters, and converts each one it publishes back the same way, at several
times the cost of this module's decoding and packing (measured in docs/nodes.md, "Topics:
history and bytes").  So the loop's nodes take these topics with ``raw=True`` and publish
``bytes``, through this module.

The encoding is what the rmw implementations send for a ROS 2 message: a 4-byte encapsulation
header (``00 01``: plain CDR, little-endian; ``00 00``: big-endian; then two option bytes) and
the fields in order, each primitive aligned to its size counted from the end of that header; a
string is a uint32 length that counts its NUL terminator, then its bytes; a sequence is a uint32
count, then its elements.
"""

import struct
from typing import NamedTuple

HEADER = 4  # [bytes] the encapsulation header; alignment counts from its end
LITTLE_ENDIAN = b'\x00\x01\x00\x00'  # what this package writes
BYTE_ORDERS = {b'\x00\x01': '<', b'\x00\x00': '>'}
NANOSECONDS = 1_000_000_000


class JointStateSample(NamedTuple):
    """A ``sensor_msgs/JointState`` as taken: stamp [ns], joint names, and their values."""

    stamp_ns: int
    name: tuple
    position: tuple
    velocity: tuple
    effort: tuple


class FluidPressureSample(NamedTuple):
    """A ``sensor_msgs/FluidPressure`` as taken: stamp [ns], pressure [Pa], variance [Pa²]."""

    stamp_ns: int
    fluid_pressure: float
    variance: float


_UINT32 = {order: struct.Struct(f'{order}I') for order in BYTE_ORDERS.values()}
_STAMP = {order: struct.Struct(f'{order}iI') for order in BYTE_ORDERS.values()}
_DOUBLES = {order: struct.Struct(f'{order}2d') for order in BYTE_ORDERS.values()}


def _byte_order(data, what):
    order = BYTE_ORDERS.get(bytes(data[:2]))
    if order is None:
        raise ValueError(f'a {what} must be plain CDR, encapsulation 0001 or 0000; got '
                         f'{bytes(data[:2]).hex() or "nothing"} ({len(data)} bytes)')
    return order


def _string(data, offset, uint32):
    """Return the string at ``offset`` and the offset after it, aligned for a uint32."""
    (length,), start = uint32.unpack_from(data, offset), offset + 4
    end = start + length
    if end > len(data):
        raise struct.error(f'a string of {length} bytes runs past the end at {start}')
    return bytes(data[start:max(start, end - 1)]).decode(), end + (-(end - HEADER) % 4)


def _doubles(data, offset, order, uint32):
    """Return the sequence of doubles at ``offset`` and the offset after it."""
    (count,), offset = uint32.unpack_from(data, offset), offset + 4
    if not count:
        return (), offset
    offset += -(offset - HEADER) % 8
    return struct.unpack_from(f'{order}{count}d', data, offset), offset + 8 * count


def _stamp_ns(data, order, uint32):
    """Return a message's header stamp [ns] and the offset after the header."""
    sec, nanosec = _STAMP[order].unpack_from(data, HEADER)
    return sec * NANOSECONDS + nanosec, _string(data, HEADER + 8, uint32)[1]


def header_stamp_ns(data):
    """Return the stamp [ns] of a serialized message whose first field is a ``std_msgs/Header``.

    Raises
    ------
    ValueError
        If ``data`` is not plain CDR or ends before the stamp.
    """
    order = _byte_order(data, 'stamped message')
    try:
        sec, nanosec = _STAMP[order].unpack_from(data, HEADER)
    except struct.error as error:
        raise ValueError(f'malformed stamped message: {error}') from None
    return sec * NANOSECONDS + nanosec


class _Layout(NamedTuple):
    """The bytes that every message of one layout shares, and where its doubles sit.

    Two messages of a type with the same length and the same bytes everywhere but in the stamp
    and the doubles decode alike, but for those: the strings, counts and offsets are the same.
    """

    constant: tuple  # (offset, bytes) of each run that is neither the stamp nor a double
    stamp: struct.Struct  # the stamp's sec and nanosec, in the message's byte order
    doubles: struct.Struct  # from the first double to the last, the runs between skipped
    start: int  # offset of the first double
    counts: tuple  # doubles of each sequence, in order
    names: tuple  # a JointState's joint names

    @classmethod
    def of(cls, data, order, spans, names=()):
        """Return the layout of ``data`` whose doubles are at ``spans``: (offset, count)."""
        constant, codes, end = [(0, bytes(data[:HEADER]))], [order], HEADER + 8
        for offset, count in spans:
            if count:
                if end < offset:
                    constant.append((end, bytes(data[end:offset])))
                codes.append(f'{offset - end}x{count}d' if codes[1:] else f'{count}d')
                end = offset + 8 * count
        if end < len(data):
            constant.append((end, bytes(data[end:])))
        start = next((offset for offset, count in spans if count), len(data))
        return cls(tuple(constant), _STAMP[order], struct.Struct(''.join(codes)), start,
                   tuple(count for _, count in spans), names)

    def matches(self, data):
        """Whether ``data`` (as long as the message this was made of) has this layout."""
        for offset, run in self.constant:
            if not data.startswith(run, offset):
                return False
        return True

    def stamp_ns(self, data):
        """Return the stamp [ns] of ``data``."""
        sec, nanosec = self.stamp.unpack_from(data, HEADER)
        return sec * NANOSECONDS + nanosec

    def doubles_of(self, data):
        """Return the doubles of ``data``, a tuple per sequence."""
        values, sequences, start = self.doubles.unpack_from(data, self.start), [], 0
        for count in self.counts:
            sequences.append(values[start:start + count])
            start += count
        return sequences


_LAYOUTS = {}  # (type, length) -> the _Layout of the latest message decoded of that length
_LAYOUT_LIMIT = 64  # layouts kept at most: a stream of ever new lengths is decoded in full


def _known_layout(kind, data):
    """Return the layout of a message of ``kind`` decoded before that ``data`` has, or None."""
    if not isinstance(data, bytes):
        return None
    layout = _LAYOUTS.get((kind, len(data)))
    return layout if layout is not None and layout.matches(data) else None


def _remember(kind, data, layout):
    key = (kind, len(data))
    if key in _LAYOUTS or len(_LAYOUTS) < _LAYOUT_LIMIT:
        _LAYOUTS[key] = layout


def joint_state(data):
    """Decode a serialized ``sensor_msgs/JointState``.

    A message laid out as one decoded before (the same joints and frame, as every sample of
    a topic is) reads its stamp and doubles only.

    Raises
    ------
    ValueError
        If ``data`` is not a JointState in plain CDR, saying what is wrong with it.
    """
    layout = _known_layout(JointStateSample, data)
    if layout is not None:
        return JointStateSample(layout.stamp_ns(data), layout.names,
                                *layout.doubles_of(data))
    order = _byte_order(data, 'JointState')
    uint32 = _UINT32[order]
    try:
        stamp_ns, offset = _stamp_ns(data, order, uint32)
        (count,), offset = uint32.unpack_from(data, offset), offset + 4
        names = []
        for _ in range(count):
            name, offset = _string(data, offset, uint32)
            names.append(name)
        spans, sequences = [], []
        for _ in range(3):  # position, velocity, effort
            values, offset = _doubles(data, offset, order, uint32)
            spans.append((offset - 8 * len(values), len(values)))
            sequences.append(values)
    except (struct.error, UnicodeDecodeError) as error:
        raise ValueError(f'malformed JointState: {error}') from None
    _remember(JointStateSample, data, _Layout.of(data, order, spans, tuple(names)))
    return JointStateSample(stamp_ns, tuple(names), *sequences)


def fluid_pressure(data):
    """Decode a serialized ``sensor_msgs/FluidPressure``; ValueError as :func:`joint_state`.

    As there, a message laid out as one decoded before reads its stamp and doubles only.
    """
    layout = _known_layout(FluidPressureSample, data)
    if layout is not None:
        return FluidPressureSample(layout.stamp_ns(data), *layout.doubles_of(data)[0])
    order = _byte_order(data, 'FluidPressure')
    try:
        stamp_ns, offset = _stamp_ns(data, order, _UINT32[order])
        offset += -(offset - HEADER) % 8
        sample = FluidPressureSample(stamp_ns, *_DOUBLES[order].unpack_from(data, offset))
    except (struct.error, UnicodeDecodeError) as error:
        raise ValueError(f'malformed FluidPressure: {error}') from None
    _remember(FluidPressureSample, data, _Layout.of(data, order, [(offset, 2)]))
    return sample


def float64(data):
    """Decode a serialized ``std_msgs/Float64``; ValueError as :func:`joint_state`."""
    order = _byte_order(data, 'Float64')
    try:
        return struct.unpack_from(f'{order}d', data, HEADER)[0]
    except struct.error as error:
        raise ValueError(f'malformed Float64: {error}') from None


class _Writer:
    """Writes plain-CDR fields in order, little-endian; notes where each value went."""

    def __init__(self):
        self.buffer = bytearray(LITTLE_ENDIAN)

    def values(self, code, *values):
        """Append ``values`` of struct ``code``, each aligned; return the offset of the first."""
        if values:
            self.buffer += bytes(-(len(self.buffer) - HEADER) % struct.calcsize(code))
        offset = len(self.buffer)
        self.buffer += struct.pack(f'<{len(values)}{code}', *values)
        return offset

    def sequence(self, code, values):
        self.values('I', len(values))
        return self.values(code, *values)

    def string(self, text):
        encoded = text.encode() + b'\x00'
        self.values('I', len(encoded))
        self.buffer += encoded

    def header(self, frame_id=''):
        """Append a ``std_msgs/Header`` of ``frame_id`` stamped 0; return the stamp's offset."""
        offset = self.values('i', 0)
        self.values('I', 0)
        self.string(frame_id)
        return offset


class _Template:
    """The bytes of one message shape, with the offsets of the values that change.

    Publishing packs the stamp and the values into a copy of the template: a few struct calls
    instead of rclpy's conversion of a whole message.
    """

    def __init__(self, writer, stamp, fields):
        self._template = bytes(writer.buffer)
        self._stamp = stamp
        self._fields = tuple((offset, count, struct.Struct(f'<{count}d'))
                             for offset, count in fields)

    def pack(self, stamp_ns, *values):
        """Return the message stamped ``stamp_ns`` [ns] holding ``values``.

        ``values`` are the doubles of the shape's fields in order, flat; ``stamp_ns`` is
        ignored by a message without a header.
        """
        buffer = bytearray(self._template)
        if self._stamp is not None:
            struct.pack_into('<iI', buffer, self._stamp, *divmod(stamp_ns, NANOSECONDS))
        start = 0
        for offset, count, layout in self._fields:
            layout.pack_into(buffer, offset, *values[start:start + count])
            start += count
        return bytes(buffer)


def joint_state_template(names, positions=0, velocities=0, efforts=0, frame_id=''):
    """Return the template of JointStates of ``names`` with so many values of each kind.

    Its ``pack(stamp_ns, *positions, *velocities, *efforts)`` gives a message's bytes.
    """
    writer = _Writer()
    stamp = writer.header(frame_id)
    writer.values('I', len(names))
    for name in names:
        writer.string(name)
    fields = [(writer.sequence('d', (0.0,) * count), count)
              for count in (positions, velocities, efforts)]
    return _Template(writer, stamp, [field for field in fields if field[1]])


def fluid_pressure_template(frame_id=''):
    """Return the template of a FluidPressure: ``pack(stamp_ns, pressure, variance)``."""
    writer = _Writer()
    stamp = writer.header(frame_id)
    return _Template(writer, stamp, [(writer.values('d', 0.0, 0.0), 2)])


def float64_array_template(count, label):
    """Return the template of a ``std_msgs/Float64MultiArray`` of ``count`` doubles.

    Its one dimension is named ``label`` (size and stride ``count``, data offset 0);
    ``pack(None, *data)`` gives a message's bytes.
    """
    writer = _Writer()
    writer.values('I', 1)
    writer.string(label)
    writer.values('I', count, count, 0)
    return _Template(writer, None, [(writer.sequence('d', (0.0,) * count), count)])


FLOAT64 = struct.Struct('<4sd')
CLOCK = struct.Struct('<4siI')


def float64_bytes(value):
    """Return a ``std_msgs/Float64`` holding ``value``."""
    return FLOAT64.pack(LITTLE_ENDIAN, value)


def clock_bytes(stamp_ns):
    """Return a ``rosgraph_msgs/Clock`` holding the time ``stamp_ns`` [ns]."""
    return CLOCK.pack(LITTLE_ENDIAN, *divmod(stamp_ns, NANOSECONDS))
