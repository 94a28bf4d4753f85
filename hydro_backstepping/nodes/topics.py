"""Node names, topic names and message types: the contract and what a trial records.

Names are relative, so a namespace or a remapping moves them all; only ``/clock`` and
``/diagnostics`` sit at the root, where ROS time and the diagnostics tools look for them (two
rigs in one domain remap ``/clock``; their diagnostics differ by the status names).  Types are
spelled as rosbag2 stores them (``package/msg/Type``).  The recorder, the launch file's
``ros2 bag record`` and the report all take their topic list from ``TRIAL_TOPICS``.  A trial
bag also carries the trial's parameter file in its metadata under ``CUSTOM_DATA_PARAMETERS``.
The sensor topics are those of the sensor table (:mod:`~hydro_backstepping.core.sensor_table`),
in its order; ``SENSORS`` holds all of them, ``STAMPED_SENSORS`` those whose samples of one tick
carry one stamp (the tick is complete once each came).
"""

from typing import NamedTuple

from hydro_backstepping.core import sensor_table

PLANT_NODE = 'hydraulic_plant'
CONTROLLER_NODE = 'backstepping_controller'


class Topic(NamedTuple):
    """One topic: relative name, message type, the nodes that publish it, what it carries."""

    name: str
    type: str
    publishers: tuple
    doc: str

    def path(self, namespace='/'):
        """Return the fully qualified name under ``namespace`` (an absolute name stays)."""
        return self.name if self.name.startswith('/') else f'{namespace.rstrip("/")}/{self.name}'


def sensor_topic(sensor):
    """Return the Topic of a :class:`~hydro_backstepping.core.sensor_table.Sensor`."""
    return Topic(sensor.topic, sensor.message, (PLANT_NODE,), sensor.doc)


SENSORS = tuple(sensor_topic(sensor) for sensor in sensor_table.SENSORS)
STAMPED_SENSORS = tuple(sensor_topic(sensor) for sensor in sensor_table.STAMPED_SENSORS)
SPOOL_POSITION = sensor_topic(sensor_table.SPOOL_POSITION)
CYLINDER_POSITION = sensor_topic(sensor_table.CYLINDER_POSITION)
PISTON_PRESSURE = sensor_topic(sensor_table.PISTON_PRESSURE)
ROD_PRESSURE = sensor_topic(sensor_table.ROD_PRESSURE)
SOLENOID_CURRENT = sensor_topic(sensor_table.SOLENOID_CURRENT)

FORCE_COMMAND = Topic(
    'solenoid/force_command', 'std_msgs/msg/Float64', (CONTROLLER_NODE,),
    'solenoid force command u [N]')
FORCE_COMMAND_STAMPED = Topic(
    'solenoid/force_command_stamped', 'sensor_msgs/msg/JointState', (CONTROLLER_NODE,),
    'lockstep only: joint spool, effort u [N], stamped with the sensor tick it answers')
CLOCK = Topic(
    '/clock', 'rosgraph_msgs/msg/Clock', (PLANT_NODE,),
    'lockstep only: the simulated time of the newest sensor tick')
RECORDER_CONFIRMED = Topic(
    'recorder/confirmed', 'rosgraph_msgs/msg/Clock', ('trial_recorder',),
    'lockstep only: the newest sensor tick the recorder has taken on every stamped sensor '
    'topic; the plant runs at most lockstep_recorder_window ahead of it')
CONTROLLER_STATUS = Topic(
    'controller/status', 'std_msgs/msg/Float64MultiArray', (CONTROLLER_NODE,),
    'one control step: layout.dim[0].label holds the comma-separated field names')
CONTROLLER_SETTINGS = Topic(
    'controller/settings', 'std_msgs/msg/String', (CONTROLLER_NODE,),
    'the effective parameters as JSON, at the start and after every accepted change (latched)')
DIAGNOSTICS = Topic(
    '/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', (PLANT_NODE, CONTROLLER_NODE),
    'node health and counters (watchdog trips, rejected commands, missed periods); status '
    '"<node>: rig" and "<node>: control loop", as diagnostic_updater names them')

CONTRACT_TOPICS = SENSORS + (FORCE_COMMAND,)
TRIAL_TOPICS = CONTRACT_TOPICS + (CONTROLLER_STATUS, CONTROLLER_SETTINGS, DIAGNOSTICS)
# The trial topics that stream at the loop's rate (the settings come once per change).
STREAMING_TOPICS = tuple(topic for topic in TRIAL_TOPICS if topic != CONTROLLER_SETTINGS)

# rosbag2 custom_data keys: names of what they hold, not of a module.
CUSTOM_DATA_PARAMETERS = 'hydro_backstepping.parameter_file'
# The key of the parameter file in the bags recorded before it had its own name.
CUSTOM_DATA_PARAMETERS_EARLIER = 'hydro_backstepping.core.parameters'
# The recorder's count of messages the middleware reported lost, per topic, as JSON.
CUSTOM_DATA_LOST = 'hydro_backstepping.recorder.lost'

