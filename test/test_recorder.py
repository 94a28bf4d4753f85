"""The recorder over real DDS: nothing lost at 1 kHz per topic, a Jazzy bag, clean endings."""

from collections import Counter, defaultdict
import signal
import subprocess
import sys
import time

from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader
import pytest
import rclpy
from rclpy.duration import Duration, Infinite
from rclpy.event_handler import QoSSubscriptionEventType
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import QosDurability, QosHistory, QosReliability, QosTime
from rosbags.rosbag2 import Reader
from std_msgs.msg import Float64
import yaml

from hydro_backstepping.nodes.qos import SETTINGS_QOS
from hydro_backstepping.nodes.topics import (
    CONTROLLER_SETTINGS,
    CUSTOM_DATA_LOST,
    CUSTOM_DATA_PARAMETERS,
    DIAGNOSTICS,
    STREAMING_TOPICS,
    TRIAL_TOPICS,
)
from hydro_backstepping.tools.recorder import (
    TYPESTORE,
    BagWriter,
    Recorder,
    bag_qos,
    message_class,
)

from support.nodes import recorder_summary
from support.polling import wait_for

# Publisher history: reliable, keep last 1000 (1 s at 1 kHz).  A subscriber the scheduler
# starves gets what it missed resent from this history; with 10 it has only 10 ms to catch up.
PUBLISHER_DEPTH = 1000


def indexed_message(msgtype, index):
    """Return a message of ``msgtype`` that carries ``index`` (read back by ``message_index``)."""
    msg = message_class(msgtype)()
    if msgtype.endswith('JointState'):
        msg.name, msg.position = ['cylinder'], [float(index)]
    elif msgtype.endswith('FluidPressure'):
        msg.fluid_pressure = float(index)
    elif msgtype.endswith('Float64MultiArray'):
        msg.data = [float(index)] * 22
    elif msgtype.endswith('Float64'):
        msg.data = float(index)
    elif msgtype.endswith('String'):
        msg.data = str(index)
    else:
        msg.header.stamp.sec = index
    return msg


def message_index(msgtype, msg):
    if msgtype.endswith('JointState'):
        return int(msg.position[0])
    if msgtype.endswith('FluidPressure'):
        return int(msg.fluid_pressure)
    if msgtype.endswith('Float64MultiArray'):
        return int(msg.data[0])
    if msgtype.endswith(('Float64', 'String')):
        return int(msg.data)
    return msg.header.stamp.sec


def start_recorder(node_process, bag, *args):
    return node_process('hydro_backstepping.tools.recorder', '--output', bag, *args,
                        name='recorder')


def publish_indexed(ros_node, recorder, topics, count, rate_hz=1000.0):
    """Publish ``count`` indexed messages per topic at ``rate_hz`` once the recorder matched.

    Matched means both ends: each publisher counts the recorder's subscription, and the
    recorder printed that its subscription matched the publisher.  Returns once the recorder
    acknowledged every message, with the number published per topic name.
    """
    publishers = [ros_node.node.create_publisher(
        message_class(t.type), t.name,
        SETTINGS_QOS if t == CONTROLLER_SETTINGS else PUBLISHER_DEPTH) for t in topics]
    expected = {f'matched {t.path()}:' for t in topics}
    wait_for('the recorder to match the publishers', lambda: all(
        p.get_subscription_count() > 0 for p in publishers) and all(
        line in recorder.stdout_path.read_text() for line in expected), 10.0,
        seen=recorder.output)
    start = time.monotonic()
    for index in range(count):
        time.sleep(max(0.0, start + index / rate_hz - time.monotonic()))
        for topic, publisher in zip(topics, publishers, strict=True):
            publisher.publish(indexed_message(topic.type, index))
    for publisher in publishers:
        assert publisher.wait_for_all_acked(Duration(seconds=10.0)), publisher.topic_name
    return {t.path(): count for t in topics}


def read_indices(bag):
    """Return the indices per topic in bag order, through rosbags."""
    indices = defaultdict(list)
    with Reader(bag) as reader:
        for connection, _, data in reader.messages():
            msg = TYPESTORE.deserialize_cdr(data, connection.msgtype)
            indices[connection.topic].append(message_index(connection.msgtype, msg))
    return indices


@pytest.mark.timeout(120)
def test_every_message_published_at_1khz_is_recorded_in_order_or_reported_lost(
        node_process, ros_node, tmp_path):
    """8 topics x 1 kHz for 5 s: every message is in the bag once, in order, or reported lost.

    The recorder gets SIGINT right after the last message was acknowledged: what its
    subscriptions and its queue still hold must be written before the bag closes.  A
    recorder starved on a busy machine loses what overflows its shared-memory port and says
    so; what it records on a quiet one (all of it) is the recorder benchmark's figure.
    """
    bag = tmp_path / 'bag'
    recorder = start_recorder(node_process, bag)
    published = publish_indexed(ros_node, recorder, STREAMING_TOPICS, 5000)
    ended = recorder.terminate(signal.SIGINT)
    assert (ended.returncode, ended.killed) == (0, False), recorder.output()
    indices = read_indices(bag)
    report = recorder_summary(recorder)
    lost = report['lost']
    print(f'recorded {sum(map(len, indices.values()))} of {sum(published.values())}, '
          f'reported lost {lost}')
    assert set(indices) == set(published)
    for topic, values in indices.items():
        assert values == sorted(set(values)), f'{topic} reordered or duplicated'
        missing = sorted(set(range(5000)) - set(values))
        assert len(missing) <= lost.get(topic, 0), \
            f'{topic}: missing {missing} silently\n{recorder.output()}'
    # Every topic is subscribed; only the streaming ones were published here.
    assert report['counts'] == {CONTROLLER_SETTINGS.path(): 0,
                                **{topic: len(values) for topic, values in indices.items()}}


@pytest.mark.timeout(60)
def test_bag_is_a_jazzy_rosbag2_mcap_bag_with_the_advertised_type_hashes(
        node_process, ros_node, tmp_path):
    """Metadata version 9, MCAP storage, the type hashes the publishers advertise, QoS.

    Diagnostics gets no publisher here: it is still listed, with 0 messages.  The parameter
    file given with --params-file is in custom_data.
    """
    bag = tmp_path / 'bag'
    params = tmp_path / 'params.yaml'
    params.write_text('/**:\n  ros__parameters:\n    load_mass: 20.0\n')
    recorder = start_recorder(node_process, bag, '--params-file', params)
    topics = [t for t in TRIAL_TOPICS if t != DIAGNOSTICS]
    published = publish_indexed(ros_node, recorder, topics, 100)
    advertised = {t.path(): ros_node.node.get_publishers_info_by_topic(t.name)[0]
                  for t in topics}
    assert recorder.terminate(signal.SIGINT).returncode == 0, recorder.output()
    metadata = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert metadata['version'] == 9
    assert metadata['storage_identifier'] == 'mcap'
    assert metadata['relative_file_paths'] == ['bag.mcap']
    assert metadata['custom_data'] == {CUSTOM_DATA_PARAMETERS: params.read_text(),
                                       CUSTOM_DATA_LOST: '{}'}  # nothing lost
    listed = {entry['topic_metadata']['name']: entry for entry in
              metadata['topics_with_message_count']}
    assert set(listed) == {t.path() for t in TRIAL_TOPICS}
    assert listed['/diagnostics']['message_count'] == 0
    for name, info in advertised.items():
        topic = listed[name]['topic_metadata']
        assert listed[name]['message_count'] == published[name]
        assert topic['type'] == info.topic_type
        assert topic['type_description_hash'] == str(info.topic_type_hash)
        assert topic['serialization_format'] == 'cdr'
        (offered,) = topic['offered_qos_profiles']
        durability = 'transient_local' if name == CONTROLLER_SETTINGS.path() else 'volatile'
        assert (offered['reliability'], offered['durability']) == ('reliable', durability)
        assert offered['deadline'] == {'sec': 9223372036, 'nsec': 854775807}  # infinite


def test_sigterm_closes_the_bag_like_sigint(node_process, ros_node, tmp_path):
    bag = tmp_path / 'bag'
    recorder = start_recorder(node_process, bag)
    published = publish_indexed(ros_node, recorder, TRIAL_TOPICS[:2], 500)
    ended = recorder.terminate(signal.SIGTERM)
    assert not ended.killed, recorder.output()
    assert {topic: len(v) for topic, v in read_indices(bag).items()} == published


@pytest.mark.timeout(60)
def test_after_sigkill_the_completed_chunks_read_back_in_order(node_process, ros_node, tmp_path):
    """SIGKILL leaves no summary and no metadata.yaml; the MCAP stream still reads.

    4 s of 8 topics at 1 kHz fill several 1 MiB chunks; each topic then reads back in order,
    from its first message on, none twice, at least the first chunk's worth.  On a loaded
    machine the middleware loses some, and a SIGKILL can come before the recorder said so
    (beside two CPU hogs: 693 of a topic's unreported): that every loss is told is the
    SIGINT test's claim.
    """
    bag = tmp_path / 'bag'
    recorder = start_recorder(node_process, bag)
    published = publish_indexed(ros_node, recorder, STREAMING_TOPICS, 4000)
    time.sleep(0.5)
    recorder.kill()
    assert not (bag / 'metadata.yaml').exists()
    channels, indices = {}, defaultdict(list)
    with open(bag / 'bag.mcap', 'rb') as stream:
        try:
            for record in StreamReader(stream).records:
                if isinstance(record, Channel):
                    channels[record.id] = (record.topic, record.schema_id)
                elif isinstance(record, Message):
                    topic, _ = channels[record.channel_id]
                    msgtype = next(t.type for t in TRIAL_TOPICS if t.path() == topic)
                    msg = TYPESTORE.deserialize_cdr(record.data, msgtype)
                    indices[topic].append(message_index(msgtype, msg))
        except Exception as truncated:  # the stream ends inside the chunk being written
            assert stream.tell() > 0, truncated
    counts = Counter({topic: len(values) for topic, values in indices.items()})
    print(f'after SIGKILL: {sum(counts.values())} of {sum(published.values())} messages read '
          f'back, {min(counts.values())}-{max(counts.values())} per topic')
    assert set(counts) == {t.path() for t in STREAMING_TOPICS}
    assert sum(counts.values()) > 8 * 1000
    for topic, values in indices.items():
        assert values == sorted(set(values)) and values[0] == 0, f'{topic}\n{recorder.output()}'


def test_bag_qos_writes_durations_as_rmw_time():
    profile = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=7,
                         reliability=ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    profile.deadline = Infinite
    qos = bag_qos(profile)
    assert (qos.history, qos.depth) == (QosHistory.KEEP_LAST, 7)
    assert (qos.reliability, qos.durability) == (QosReliability.BEST_EFFORT,
                                                 QosDurability.TRANSIENT_LOCAL)
    assert qos.deadline == QosTime(9223372036, 854775807)
    assert qos.lifespan == QosTime(0, 0)


@pytest.mark.dds
def test_the_recorder_reads_lost_counts_without_a_message_lost_callback(tmp_path):
    """A message-lost callback deadlocks rmw_fastrtps 8.4 under a flood of losses.

    So no subscription of the recorder has a message-lost event handler, and the counts come
    from events no executor waits on (recorder.LostMessages): nothing lost with no publisher.
    """
    rclpy.init()
    bag = BagWriter(tmp_path / 'bag')
    recorder = Recorder(bag)
    try:
        subscriptions = list(recorder.subscriptions)
        message_lost = QoSSubscriptionEventType.RCL_SUBSCRIPTION_MESSAGE_LOST
        assert len(subscriptions) == len(TRIAL_TOPICS)
        assert not [subscription.topic_name for subscription in subscriptions
                    for handler in subscription.event_handlers
                    if handler.event_type == message_lost]
        assert recorder.lost_messages() == {}
    finally:
        bag.close()
        recorder.destroy_node()
        rclpy.try_shutdown()


def test_a_best_effort_publisher_is_recorded_after_resubscribing(node_process, ros_node, tmp_path):
    """The reliable subscription cannot match a best-effort publisher; the recorder resubscribes.

    Best effort may drop samples, so the test asks for most of them, in order.
    """
    bag = tmp_path / 'bag'
    recorder = start_recorder(node_process, bag)
    best_effort = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    publisher = ros_node.node.create_publisher(Float64, 'solenoid/current', best_effort)
    # Each side discovers the other on its own: publish once both have matched.
    wait_for('the recorder and the publisher to match', lambda: 'matched /solenoid/current:' in (
        recorder.stdout_path.read_text()) and publisher.get_subscription_count() > 0, 10.0,
        seen=recorder.output)
    for index in range(200):
        publisher.publish(Float64(data=float(index)))
        time.sleep(1e-3)
    assert recorder.terminate(signal.SIGINT).returncode == 0, recorder.output()
    values = read_indices(bag)['/solenoid/current']
    assert len(values) > 150 and values == sorted(set(values))
    assert 'best effort only' in recorder.stderr_path.read_text()


BATCHED_WRITE = """
import resource, sys, time
from hydro_backstepping.tools.recorder import BagWriter
resource.setrlimit(resource.RLIMIT_FSIZE, (2_500_000, 2_500_000))  # EFBIG beyond (SIGXFSZ ignored)
bag = BagWriter(sys.argv[1], batch_period=0.05)
connection = bag.add_topic('/payload', 'std_msgs/msg/String')
stamp = 0
for wave in (1_500, 3_000):  # 1.5 MB: a chunk and half of the next, then past the limit
    for _ in range(wave):
        stamp += 1_000_000
        bag.put(connection, stamp, bytes(1_000))
    time.sleep(0.5)
bag.close()
print(bag.failure())
"""


def test_a_batch_that_writes_a_chunk_and_then_fails_leaves_a_bag_that_reads_as_counted(
        tmp_path):
    """A batch spans a chunk boundary; a later write fails: metadata counts what reads back."""
    result = subprocess.run([sys.executable, '-c', BATCHED_WRITE, str(tmp_path / 'bag')],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert 'File too large' in result.stdout
    with Reader(tmp_path / 'bag') as reader:
        assert sum(1 for _ in reader.messages()) == reader.message_count > 1_000
