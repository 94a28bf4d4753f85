"""Record the trial topics into a rosbag2 bag: MCAP storage, metadata version 9 (Jazzy).

    ros2 run hydro_backstepping recorder --output trials/now/bag [--params-file config.yaml]
    python -m hydro_backstepping.tools.recorder --output BAG --duration 10

Every topic of ``topics.TRIAL_TOPICS`` is subscribed at start (so the nodes' first messages
are recorded too) with ``raw=True``, reliable (what the package's nodes publish; a best-effort
publisher makes the recorder resubscribe that topic best effort) and keep-last with a deep
history (``SUBSCRIPTION_HISTORY``, 20 s at 1 kHz), so a message not yet taken is not
overwritten however far the executor falls behind (keep-last 1000 lost whole blocks of a
topic, unreported, on an overloaded machine).  Not keep-all, whose depth the middleware
reports as 0: an EventsExecutor is told how many samples wait clipped to that depth in some
RMW implementations, and Fast DDS bounds keep-all by resource limits of its own instead.
The callbacks only stamp the serialized message with its receive time and put it on a
queue; a writer thread hands the queue to ``rosbags.rosbag2.Writer``, so writing never delays
the executor.  Message
definitions and RIHS01 type hashes come from the rosbags Jazzy typestore (the hashes Jazzy's
typesupport advertises), so ``ros2 bag info`` and ``ros2 bag play`` on Jazzy accept the bag;
each topic's offered QoS is read from its publishers at its first message.

stdout: ``matched TOPIC: N publisher(s)`` when a subscription matches a publisher, and at the
end one JSON line: messages written per topic, what the middleware reported lost per topic (a
sample the recorder missed that its publisher no longer held for resending, or one published
before the subscription matched), the peak writer backlog and the mean callback time.
stderr: a WARN line with the totals lost so far, at most every ``LOST_POLL`` s, when they grew.
A recorder not scheduled for longer than about 70 ms loses samples so: over shared memory its
port holds 512 messages (70 ms of the trial topics' 7000 a second) and the nodes keep 10 of a
topic for resending; what it reports lost is what is missing from the bag (docs/faults.md).
Stopped while it holds its port's lock, it makes the publishers wait instead
(docs/install.md, "Topics over UDP loopback").

``--params-file`` stores the parameter file of the trial in the bag's ``custom_data``
(key ``CUSTOM_DATA_PARAMETERS``), so the report knows the gains the nodes ran with.

Ending: on SIGINT or SIGTERM (or after ``--duration``) the recorder takes what its
subscriptions still hold until no message came for ``DRAIN_QUIET`` s, writes the queue and
closes the bag (MCAP summary, metadata.yaml); every message a reliable publisher saw
acknowledged is in the bag.
After SIGKILL the .mcap file holds every chunk completed so far (the writer closes a chunk
per MiB, about a second of the trial topics) but no summary and no metadata.yaml: the
``mcap`` stream reader reads those chunks, and ``ros2 bag reindex BAG`` recreates
metadata.yaml on a Jazzy install; the chunk being filled is lost.
"""

import argparse
import importlib
import json
from pathlib import Path
import queue
import threading
import time

from rclpy.event_handler import QoSSubscriptionEventType, SubscriptionEventCallbacks
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from hydro_backstepping.nodes import cdr
from hydro_backstepping.nodes.executors import plain_executor, ros_context, spin_until
from hydro_backstepping.nodes.topics import (
    CONTROLLER_SETTINGS,
    CUSTOM_DATA_PARAMETERS,
    DIAGNOSTICS,
    TRIAL_TOPICS,
)

RESUBSCRIBE_PERIOD = 0.1  # [s] how soon a topic with a best-effort publisher is resubscribed
LOST_POLL = 1.0  # [s] how often the middleware's counts of lost messages are read
SUBSCRIPTION_HISTORY = 20000  # samples per topic held until the executor takes them
WRITER_POLL = 0.1  # [s] how long the writer thread waits for a message before checking stop
DRAIN_QUIET = 0.1  # [s] on stop, spin until no message arrived for this long ...
DRAIN_LIMIT = 2.0  # [s] ... but no longer than this
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
STAMPED_TYPES = frozenset(('sensor_msgs/msg/JointState', 'sensor_msgs/msg/FluidPressure',
                           'diagnostic_msgs/msg/DiagnosticArray'))  # std_msgs/Header first


def reader_qos(reliability=ReliabilityPolicy.RELIABLE, durable=False):
    """Return the QoS of a recorder subscription: keep-last SUBSCRIPTION_HISTORY."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=SUBSCRIPTION_HISTORY,
                      reliability=reliability,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if durable
                      else DurabilityPolicy.VOLATILE)


def bag_qos(profile):
    """Convert an rclpy QoSProfile to the rosbags Qos that rosbag2 writes into metadata.

    Durations become (sec, nsec) as rmw_time_t has them: infinite is (9223372036, 854775807).
    """
    def as_time(duration):
        return QosTime(*divmod(duration.nanoseconds, 1_000_000_000))

    return Qos(QosHistory(profile.history.value), profile.depth,
               QosReliability(profile.reliability.value), QosDurability(profile.durability.value),
               as_time(profile.deadline), as_time(profile.lifespan),
               QosLiveliness(profile.liveliness.value),
               as_time(profile.liveliness_lease_duration),
               profile.avoid_ros_namespace_conventions)


class BagWriter:
    """A rosbag2 MCAP bag written from a queue by its own thread; ``put`` never blocks.

    Parameters
    ----------
    path : Path
        Bag directory to create (must not exist).
    custom_data : dict of str to str
        Written into metadata.yaml and the MCAP metadata record.
    """

    def __init__(self, path, custom_data=None):
        self._writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
        for key, value in (custom_data or {}).items():
            self._writer.set_custom_data(key, value)
        self._writer.open()
        self._lock = threading.Lock()
        self._queue = queue.SimpleQueue()
        self._stop = threading.Event()
        self.peak_backlog = 0
        self._thread = threading.Thread(target=self._write_queued, name='bag writer')
        self._thread.start()

    def add_topic(self, topic, msgtype, offered_qos=()):
        """Register a topic; returns the connection to ``put`` its messages with."""
        with self._lock:
            return self._writer.add_connection(
                topic, msgtype, typestore=TYPESTORE,
                offered_qos_profiles=[bag_qos(profile) for profile in offered_qos])

    def put(self, connection, timestamp, data):
        """Queue one serialized message with its receive time [ns since the epoch]."""
        self._queue.put((connection, timestamp, data))

    def counts(self):
        """Messages written so far per topic."""
        with self._lock:
            return {c.topic: self._writer.counts[c.id] for c in self._writer.connections}

    def _write_queued(self):
        while True:
            try:
                item = self._queue.get(timeout=WRITER_POLL)
            except queue.Empty:
                if self._stop.is_set():
                    return
                continue
            self.peak_backlog = max(self.peak_backlog, self._queue.qsize() + 1)
            with self._lock:
                self._writer.write(*item)

    def close(self):
        """Write what is queued, then the MCAP summary and metadata.yaml."""
        self._stop.set()
        self._thread.join()
        self._writer.close()


class LostMessages:
    """The middleware's count of the messages one subscription lost, read when asked.

    Read from a message-lost event of the subscription that no executor waits on and that has
    no callback, not from a ``message_lost`` event callback.  With a callback, rmw_fastrtps
    8.4 (Jazzy) has the DDS reader deliver each loss under its own lock and then take the
    event's lock, while the executor takes the event under the event's lock and then, when
    the loss it was told of is already taken, the reader's: a lock-order inversion
    (ros2/rmw_fastrtps#890, fixed after 8.4).  Under a flood of losses that deadlocked the
    recorder with the GIL held: no signal was handled and the bag stayed open (docs/faults.md).
    Without a callback the reader
    never calls into the event, and a read takes the reader's own count under the two locks
    in order.

    ``earlier`` is what the subscriptions this one replaced lost: the count goes on from there.
    """

    def __init__(self, subscription, earlier=0):
        self._earlier = earlier
        with subscription.handle:
            self._event = rclpy_implementation.EventHandle(
                subscription.handle, QoSSubscriptionEventType.RCL_SUBSCRIPTION_MESSAGE_LOST)

    def total(self):
        """Messages lost since the first subscription of the topic was made."""
        with self._event:
            return self._earlier + self._event.take_event().total_count

    def destroy(self):
        """Release the event (before its subscription)."""
        self._event.destroy_when_not_in_use()


class Recorder(Node):
    """Subscribes to ``topics`` from the start and feeds a ``BagWriter``.

    Subscriptions are reliable, so they match the first publisher the moment it appears.  A
    topic whose publisher offers only best effort raises an incompatible-QoS event; its
    subscription is then made again as best effort.
    """

    def __init__(self, bag, topics=TRIAL_TOPICS, simulated_time=False):
        super().__init__('trial_recorder')
        self._simulated_time = simulated_time
        self._newest_stamp = 0  # [ns] newest header stamp seen, in simulated time
        self.bag = bag
        self._lost = {}  # LostMessages of each topic's subscription
        self._lost_logged = {}  # the totals of the last log line
        self.callback_time = 0.0  # [s] total time spent in message callbacks
        self.callback_count = 0
        self._topics = {self.resolve_topic_name(t.name): t for t in topics}
        self._connections = {}
        self._subscriptions_by_topic = {}
        self._incompatible = set()
        for name in self._topics:
            self._subscribe(name, ReliabilityPolicy.RELIABLE)
        self.create_timer(RESUBSCRIBE_PERIOD, self._resubscribe_best_effort)
        self.create_timer(LOST_POLL, self._report_lost)

    def _subscribe(self, name, reliability, lost_earlier=0):
        topic = self._topics[name]
        # In simulated time the trial topics are durable (but diagnostics): from t = 0 even if
        # this recorder matches their writers late.  The controller's settings always are.
        durable = topic == CONTROLLER_SETTINGS or (self._simulated_time
                                                   and topic.type != DIAGNOSTICS.type)
        subscription = self._subscriptions_by_topic[name] = self.create_subscription(
            message_class(topic.type), name, self._make_callback(name),
            reader_qos(reliability, durable), raw=True, event_callbacks=SubscriptionEventCallbacks(
                matched=self._make_matched_callback(name),
                incompatible_qos=lambda _: self._incompatible.add(name)))
        self._lost[name] = LostMessages(subscription, lost_earlier)

    def _resubscribe_best_effort(self):
        for name in list(self._incompatible):
            self._incompatible.discard(name)
            if self._subscriptions_by_topic[name].qos_profile.reliability \
                    == ReliabilityPolicy.BEST_EFFORT:
                continue
            self.get_logger().warning(f'{name}: a publisher offers best effort only; '
                                      f'recording it best effort (messages may be lost)')
            replaced = self._lost.pop(name)
            lost_earlier = replaced.total()
            replaced.destroy()
            self.destroy_subscription(self._subscriptions_by_topic[name])
            self._subscribe(name, ReliabilityPolicy.BEST_EFFORT, lost_earlier)

    def _connection(self, name):
        """Return the connection of ``name``, made at its first message with the offered QoS."""
        connection = self._connections.get(name)
        if connection is None:
            offered = [info.qos_profile for info in self.get_publishers_info_by_topic(name)]
            connection = self.bag.add_topic(name, self._topics[name].type, offered)
            self._connections[name] = connection
        return connection

    def _make_callback(self, name):
        put, wall_clock = self.bag.put, time.time_ns
        if self._simulated_time:
            stamped = self._topics[name].type in STAMPED_TYPES

            def clock(data):
                # The header stamp (the first field) of a stamped message, else the newest
                # stamp seen: the simulated time of the tick, whatever the delivery order.
                if not stamped:
                    return self._newest_stamp
                try:
                    stamp = cdr.header_stamp_ns(data)
                except ValueError:
                    return self._newest_stamp
                self._newest_stamp = max(self._newest_stamp, stamp)
                return stamp
        else:
            def clock(_):
                return wall_clock()

        def on_message(data):
            started = time.perf_counter()
            put(self._connections.get(name) or self._connection(name), clock(data), data)
            self.callback_time += time.perf_counter() - started
            self.callback_count += 1
        return on_message

    def lost_messages(self):
        """Messages the middleware reported lost so far, per topic that lost any."""
        totals = {name: lost.total() for name, lost in self._lost.items()}
        return {name: total for name, total in totals.items() if total}

    def _report_lost(self):
        """Log one line when the middleware lost messages since the last line."""
        lost = self.lost_messages()
        if lost != self._lost_logged:
            self._lost_logged = lost
            self.get_logger().warning('messages lost by the middleware so far: ' + ', '.join(
                f'{name} {total}' for name, total in lost.items()))

    def destroy_node(self):
        """Release the message-lost events, then destroy the node."""
        for lost in self._lost.values():
            lost.destroy()
        self._lost.clear()
        return super().destroy_node()

    @staticmethod
    def _make_matched_callback(name):
        matched = 0  # current_count_change reads 0 under the EventsExecutor: compare counts

        def on_matched(info):
            nonlocal matched
            if info.current_count > matched:
                print(f'matched {name}: {info.current_count} publisher(s)', flush=True)
            matched = info.current_count
        return on_matched

    def add_silent_topics(self):
        """Register the topics that got no message, so the bag lists them with 0."""
        for name in self._topics:
            self._connection(name)


def drain(executor, recorder, quiet=DRAIN_QUIET, limit=DRAIN_LIMIT):
    """Take what the subscriptions still hold: spin until ``quiet`` s pass without a message.

    Samples the middleware has acknowledged sit in the subscriptions' histories until a
    callback takes them; stopping without this would drop the last few milliseconds.
    """
    deadline = time.monotonic() + limit
    quiet_since = time.monotonic()
    while time.monotonic() - quiet_since < quiet and time.monotonic() < deadline:
        taken = recorder.callback_count
        executor.spin_once(timeout_sec=quiet / 5.0)
        if recorder.callback_count > taken:
            quiet_since = time.monotonic()


def message_class(msgtype):
    """Return the rclpy message class of 'package/msg/Type'."""
    package, _, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{package}.msg'), name)


def main(args=None):
    """Record until SIGINT/SIGTERM or ``--duration``, then print the per-topic counts."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--output', '-o', type=Path, required=True,
                        help='bag directory to create (must not exist)')
    parser.add_argument('--params-file', type=Path,
                        help='parameter file of the trial, stored in the bag metadata')
    parser.add_argument('--duration', type=float, help='stop after this many seconds')
    parser.add_argument('--simulated-time', action='store_true',
                        help='log times in simulated time (a lockstep trial): the header stamp '
                             'of a stamped message, else the newest stamp seen')
    options, ros_args = parser.parse_known_args(args)
    custom_data = {}
    if options.params_file is not None:
        custom_data[CUSTOM_DATA_PARAMETERS] = options.params_file.read_text()
    with ros_context(ros_args) as stop:
        bag = BagWriter(options.output, custom_data)
        recorder = Recorder(bag, simulated_time=options.simulated_time)
        executor = plain_executor(recorder)
        started = time.monotonic()
        try:
            print(f'recording {len(TRIAL_TOPICS)} topics into {options.output}', flush=True)
            spin_until(executor, stop, None if options.duration is None
                       else lambda: time.monotonic() - started >= options.duration)
            elapsed = time.monotonic() - started
            drain(executor, recorder)
        finally:
            recorder.add_silent_topics()
            bag.close()
            lost = recorder.lost_messages()
            executor.shutdown(timeout_sec=1.0)
            recorder.destroy_node()
    summary = {
        'bag': str(options.output), 'seconds': round(elapsed, 3), 'counts': bag.counts(),
        'lost': lost, 'peak_backlog': bag.peak_backlog,
        'mean_callback_us': round(1e6 * recorder.callback_time
                                  / max(recorder.callback_count, 1), 2)}
    print(json.dumps(summary), flush=True)


if __name__ == '__main__':
    main()
