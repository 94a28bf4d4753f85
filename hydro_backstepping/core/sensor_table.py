"""The rig's sensors: one record each, and the Measurement that holds one reading of them all.

Everything that names a sensor reads it here: the topics and their messages (the nodes map
the message type names onto the message classes), the controller's subscriptions, the
plant's frame parameters, the control loop's channels and their ranges, the offline
simulation's samples, the benchmarks and the tests' feeds.  :data:`SENSORS` is in the order
the plant publishes a tick; :class:`Measurement` in the order the estimator and the
trajectories read it.

Ranges: spool position within +-z_max, piston position within the cylinder [0, L], chamber
pressures within [PT, 2 PS], coil current within +-F_max / K_i.  The rod side of a
single-rod cylinder is intensified by AP/AR above PS when the load decelerates, hence 2 PS (PS
itself bounds only the model's domain (27), which the controller checks).
"""

from collections.abc import Callable
from typing import NamedTuple, Optional


class Sensor(NamedTuple):
    """One sensor: where it is published, in what, what it measures and its physical range.

    Parameters
    ----------
    name : str
        Its name in parameters: the plant's ``sensor_frames.<name>`` of a stamped sensor, the
        tests' feed's ``<name>.value`` and ``<name>.fault``.
    topic : str
        Relative topic name; the control loop names the sensor by it.
    message : str
        Message type as rosbag2 spells it (``package/msg/Type``).
    field : str
        The message field that holds the value.
    joint : str or None
        The joint of a ``sensor_msgs/JointState``: its ``name`` entry; None for other types.
    measurement : str
        The :class:`Measurement` field of the value.
    velocity : str or None
        The :class:`Measurement` field of its time derivative, where the sensor measures
        one (``JointState.velocity``); None when it never does.
    unit : str
        Unit of the value, for messages.
    span : callable
        ``span(model) -> (low, high)``: the nominal physical range [unit] of a
        :class:`~hydro_backstepping.core.model_parameters.ModelParameters`.
    required : bool
        Whether the control loop holds when this sensor is not usable.
    stamped : bool
        Whether its messages carry the tick's stamp in a header (a tick is complete once
        every stamped sensor's sample of it came).
    doc : str
        What the topic carries, for the topic tables.
    """

    name: str
    topic: str
    message: str
    field: str
    joint: Optional[str]
    measurement: str
    velocity: Optional[str]
    unit: str
    span: Callable
    required: bool
    stamped: bool
    doc: str


def _spool_span(model):
    return -model.spool_travel_limit, model.spool_travel_limit


def _stroke_span(model):
    return 0.0, model.cylinder_length


def _chamber_span(model):
    return model.tank_pressure, 2.0 * model.supply_pressure


def _current_span(model):
    current_limit = model.solenoid_force_limit / model.solenoid_force_constant
    return -current_limit, current_limit


JOINT_STATE = 'sensor_msgs/msg/JointState'
FLUID_PRESSURE = 'sensor_msgs/msg/FluidPressure'
FLOAT64 = 'std_msgs/msg/Float64'

SPOOL_POSITION = Sensor(
    name='spool_position', topic='spool/position', message=JOINT_STATE, field='position',
    joint='spool', measurement='spool_position', velocity='spool_velocity', unit='m',
    span=_spool_span, required=True, stamped=True,
    doc='LVDT: joint spool, position z [m] (velocity only in matched mode)')
CYLINDER_POSITION = Sensor(
    name='cylinder_position', topic='cylinder/position', message=JOINT_STATE,
    field='position', joint='cylinder', measurement='piston_position',
    velocity='piston_velocity', unit='m', span=_stroke_span, required=True, stamped=True,
    doc='encoder: joint cylinder, position x [m] (velocity only in matched mode)')
PISTON_PRESSURE = Sensor(
    name='piston_pressure', topic='cylinder/piston_pressure', message=FLUID_PRESSURE,
    field='fluid_pressure', joint=None, measurement='piston_pressure', velocity=None,
    unit='Pa', span=_chamber_span, required=True, stamped=True,
    doc='piston-side pressure PP [Pa]')
ROD_PRESSURE = Sensor(
    name='rod_pressure', topic='cylinder/rod_pressure', message=FLUID_PRESSURE,
    field='fluid_pressure', joint=None, measurement='rod_pressure', velocity=None, unit='Pa',
    span=_chamber_span, required=True, stamped=True, doc='rod-side pressure PR [Pa]')
SOLENOID_CURRENT = Sensor(
    name='solenoid_current', topic='solenoid/current', message=FLOAT64, field='data',
    joint=None, measurement='coil_current', velocity=None, unit='A', span=_current_span,
    required=False, stamped=False, doc='coil current [A]')

SENSORS = (SPOOL_POSITION, CYLINDER_POSITION, PISTON_PRESSURE, ROD_PRESSURE, SOLENOID_CURRENT)
STAMPED_SENSORS = tuple(sensor for sensor in SENSORS if sensor.stamped)


class Measurement(NamedTuple):
    """One reading of every sensor (SI units): the values, then the velocities measured.

    A velocity is None unless its sensor measures it.
    """

    piston_position: float  # x [m], encoder
    spool_position: float  # z [m], LVDT
    piston_pressure: float  # PP [Pa]
    rod_pressure: float  # PR [Pa]
    coil_current: float  # i [A]
    piston_velocity: Optional[float] = None  # x-dot [m/s]
    spool_velocity: Optional[float] = None  # z-dot [m/s]


def _index(field):
    return None if field is None else Measurement._fields.index(field)


# Per sensor, in SENSORS order: (topic, index of its value in a Measurement, index of its
# velocity or None).
READINGS = tuple((sensor.topic, _index(sensor.measurement), _index(sensor.velocity))
                 for sensor in SENSORS)


def measurement_of(samples):
    """Return the Measurement of the samples of a SensorWatch, ``{topic: Sample or None}``.

    The value of a sensor without a sample (an optional one) is None.
    """
    fields = [None] * len(Measurement._fields)
    for topic, value, velocity in READINGS:
        sample = samples[topic]
        if sample is not None:
            fields[value] = sample.value
            if velocity is not None:
                fields[velocity] = sample.velocity
    return Measurement._make(fields)
