"""Start the package's nodes and the feeds as processes; read what they print.

Each ``start_*`` takes the ``node_process`` fixture (conftest.py), which stops what it started
at the end of the test.  The feeds run from this package (``python -m support.<feed>``): every
child process gets the test folder on its PYTHONPATH (``ros_harness.NodeProcess``).
"""

import json

import yaml

from hydro_backstepping.core.sensor_table import STAMPED_SENSORS
from hydro_backstepping.nodes import topics
from hydro_backstepping.tools.installed_files import config_file
from hydro_backstepping.tools.recorder import message_class
from hydro_backstepping.tools.trial import FAST_DDS_PROFILE_VARIABLE

from support.services import set_parameters

PLANT_MODULE = 'hydro_backstepping.nodes.plant_node'
CONTROLLER_MODULE = 'hydro_backstepping.nodes.controller_node'
FEED = '/sensor_feed'  # the node name of support/sensor_feed.py
# The stamped sensors (the plant's topics, or the feed's), by the sensor table's name of each:
# the feed's parameters <name>.value and <name>.fault.
SENSORS = {sensor.name: topics.sensor_topic(sensor) for sensor in STAMPED_SENSORS}
FEED_SENSORS = tuple(SENSORS)
SENSOR_TOPICS = {sensor: topic.name for sensor, topic in SENSORS.items()}
# A process the tests kill or stop has no shared memory (config/fastdds_loopback.xml): SIGKILLed
# or SIGSTOPped while it writes into a shared-memory port, its own or a peer's, it would leave
# that port's lock held, and every other writer into it (the plant's sensor samples to the test
# process) would wait about 1 s or more for it (a plant tick of 1001 ms seen), which is not the
# reaction such a test measures.  Under LOCALHOST, rmw_fastrtps would add shared memory back.
UDP_LOOPBACK_ENV = {FAST_DDS_PROFILE_VARIABLE: str(config_file('fastdds_loopback.xml')),
                    'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SYSTEM_DEFAULT'}
# What the plant publishes of the contract: the four sensors and the coil current.
PLANT_TOPICS = tuple(topic for topic in topics.CONTRACT_TOPICS
                     if topics.PLANT_NODE in topic.publishers)


def message_type(topic):
    """Return the message class of a ``hydro_backstepping.nodes.topics.Topic``."""
    return message_class(topic.type)


def start_plant(node_process, ros_node, tmp_path, **settings):
    """Start the plant on the default configuration with ``settings`` in its own section.

    A node's section beats ``-p`` (which applies to every node, like ``/**``), so settings go
    in a second parameter file.  Returns once the test node has discovered the plant's current
    publisher and its command subscription.
    """
    override = tmp_path / 'plant.yaml'
    override.write_text(yaml.safe_dump({'hydraulic_plant': {'ros__parameters': settings}}))
    process = node_process(PLANT_MODULE, '--ros-args', '--params-file', config_file(),
                           '--params-file', override, name='plant')
    ros_node.wait_for_publishers('solenoid/current', timeout=20.0)
    ros_node.wait_for_subscribers('solenoid/force_command', timeout=5.0)
    return process


def controller_parameter_file(directory, values):
    """Write ``values`` as the backstepping_controller section of a parameter file."""
    path = directory / 'controller_overrides.yaml'
    path.write_text(yaml.safe_dump({'backstepping_controller': {'ros__parameters': values}}))
    return path


def start_talker(node_process, value):
    """Start a process sending the force command ``value`` [N] at 1 kHz, over UDP."""
    return node_process('support.float64_talker', '--topic', 'solenoid/force_command',
                        '--rate', 1000, '--value', value, env=UDP_LOOPBACK_ENV)


def start_feed(node_process, rate=1000.0, name=None):
    """Start support/sensor_feed.py: the stamped sensors at ``rate`` [Hz], faults on demand."""
    return node_process('support.sensor_feed', '--rate', str(rate), name=name)


def set_fault(ros_node, fault, sensors=FEED_SENSORS):
    """Set the fault of the feed's ``sensors`` ('none' clears it)."""
    results = set_parameters(ros_node, {f'{sensor}.fault': fault for sensor in sensors}, FEED)
    assert all(result.successful for result in results), results


def recorder_summary(recorder):
    """Return the JSON line the recorder prints when it ends."""
    return json.loads(recorder.stdout_path.read_text().strip().splitlines()[-1])
