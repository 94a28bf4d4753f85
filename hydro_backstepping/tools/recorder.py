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

``--simulated-time`` (a lockstep trial) also makes the recorder part of the lock: it confirms
on ``recorder/confirmed`` the newest tick it has taken on every stamped sensor topic (every
``CONFIRM_EVERY`` of simulated time), and the plant does not run more than
``lockstep_recorder_window`` ahead of that.  Stopped, however long, it stalls the plant and
loses nothing.

``--params-file`` stores the parameter file of the trial in the bag's ``custom_data``
(key ``CUSTOM_DATA_PARAMETERS``), so the report knows the gains the nodes ran with; the lost
counts go there too at the end (``CUSTOM_DATA_LOST``), so the report shows them.

Ending: on SIGINT or SIGTERM (or after ``--duration``) the recorder takes what its
subscriptions still hold until no message came for ``DRAIN_QUIET`` s, writes the queue and
closes the bag (MCAP summary, metadata.yaml); every message a reliable publisher saw
acknowledged is in the bag.
A write that fails (disk full, permissions, a file size limit) stops the recording at once:
the file is cut back to its last chunk written whole, the bag is finalised with what that
holds (summary, metadata.yaml), and the recorder prints one line naming the cause and exits
1.  A bag folder that exists or cannot be created: one line, exit 2.
After SIGKILL the .mcap file holds every chunk completed so far (the writer closes a chunk
per MiB, about a second of the trial topics) but no summary and no metadata.yaml: the
``mcap`` stream reader reads those chunks, and ``ros2 bag reindex BAG`` recreates
metadata.yaml on a Jazzy install; the chunk being filled is lost.
"""

import argparse
from collections import defaultdict
import importlib
from io import BytesIO
import json
from pathlib import Path
import queue
import sys
import threading
import time

import rclpy
from rclpy.event_handler import QoSSubscriptionEventType, SubscriptionEventCallbacks
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosbags.rosbag2.storage_mcap import PendingChunk
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock as ClockMessage

from hydro_backstepping.nodes import cdr
from hydro_backstepping.nodes.executors import (
    plain_executor,
    ros_context,
    spin_until,
    wait_for_acks,
)
from hydro_backstepping.nodes.qos import CLOCK_QOS
from hydro_backstepping.nodes.time_modes.plant_lockstep import RECORDER_DONE_NS
from hydro_backstepping.nodes.topics import (
    CONTROLLER_SETTINGS,
    CUSTOM_DATA_LOST,
    CUSTOM_DATA_PARAMETERS,
    DIAGNOSTICS,
    RECORDER_CONFIRMED,
    STAMPED_SENSORS,
    TRIAL_TOPICS,
)

CONFIRM_EVERY = 20_000_000  # [ns] of simulated time between two recorder/confirmed messages
RELEASE_WAIT = 1.0  # [s] at the end, for the plant to take the recorder's last confirmation
RESUBSCRIBE_PERIOD = 0.1  # [s] how soon a topic with a best-effort publisher is resubscribed
LOST_POLL = 1.0  # [s] how often the middleware's counts of lost messages are read
SUBSCRIPTION_HISTORY = 20000  # samples per topic held until the executor takes them
WRITER_POLL = 0.1  # [s] how long the writer thread waits for a message before checking stop
WRITER_BATCH_PERIOD = 0.02  # [s] simulated time: the writer thread writes what came this often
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


class BagWriteError(RuntimeError):
    """The bag cannot be created or written: the message names the path and the cause."""


class BagWriter:
    """A rosbag2 MCAP bag written from a queue by its own thread; ``put`` never blocks.

    The thread wakes for each message, or with ``batch_period`` every so often and writes what
    was queued since.  In a lockstep trial batches cost the recorder less (waking the thread
    for each message hands the interpreter lock back and forth thousands of times a second);
    on the wall clock they made the loop miss more periods (docs/design-notes.md).

    A write that fails (disk full, permissions, a file size limit) stops the writing at once:
    ``failed`` is set and ``error`` holds the OSError.  ``close`` then finalises the bag up to
    the last chunk written whole: the file is cut back to its end (which also gives back the
    space the failed chunk took), and the MCAP summary and metadata.yaml list what it holds.
    This reaches into rosbags' MCAP writer (its file, chunk index and counters), pinned in
    requirements.txt.

    Parameters
    ----------
    path : Path
        Bag directory to create (must not exist).
    custom_data : dict of str to str
        Written into metadata.yaml and the MCAP metadata record.
    batch_period : float, optional
        [s] between two wakes of the thread; None: it wakes for each message.

    Raises
    ------
    BagWriteError
        When ``path`` exists or cannot be created.
    """

    def __init__(self, path, custom_data=None, batch_period=None):
        try:
            self._writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
            for key, value in (custom_data or {}).items():
                self._writer.set_custom_data(key, value)
            self._writer.open()
        except WriterError:
            raise BagWriteError(f'{path} exists already; give a new bag folder') from None
        except OSError as error:
            raise BagWriteError(f'{path} cannot be created: {error.strerror}') from None
        self.path = Path(path)
        self._mcap_path = self._writer.storage.path
        self._lock = threading.Lock()
        self._queue = queue.SimpleQueue()
        self._batch_period = batch_period
        self._stop = threading.Event()
        self.failed = threading.Event()
        self.error = None  # the OSError that stopped the writing
        self.peak_backlog = 0
        self._complete = self._written_whole()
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
        if not self.failed.is_set():
            self._queue.put((connection, timestamp, data))

    def counts(self):
        """Messages written so far per topic."""
        with self._lock:
            return {c.topic: self._writer.counts[c.id] for c in self._writer.connections}

    def _written_whole(self):
        """Flush the file; return what the bag holds now that its chunks are on disk.

        (file offset, chunks, messages per connection, per channel, first and last times).
        """
        storage = self._writer.storage
        storage.bio.flush()
        return (storage.bio.tell(), len(storage.chunks), dict(self._writer.counts),
                dict(storage.channel_stats),
                self._writer.min_timestamp, self._writer.max_timestamp,
                storage.message_start_time, storage.message_end_time)

    def _next_items(self):
        """Wait for what to write next: a list, empty when it is time to check ``_stop``."""
        pending = self._queue
        if self._batch_period is None:
            try:
                return [pending.get(timeout=WRITER_POLL)]
            except queue.Empty:
                return []
        self._stop.wait(self._batch_period)
        return [pending.get_nowait() for _ in range(pending.qsize())]

    def _write_queued(self):
        storage = self._writer.storage
        while True:
            items = self._next_items()
            if not items:
                if self._stop.is_set() and self._queue.empty():
                    return
                continue
            self.peak_backlog = max(self.peak_backlog, self._queue.qsize() + len(items))
            with self._lock:
                chunks = len(storage.chunks)
                try:
                    for item in items:
                        self._writer.write(*item)
                        # A chunk went to the file: flush it, and take what the bag holds
                        # then, before the next message of the batch opens another.
                        if len(storage.chunks) > chunks:
                            self._complete = self._written_whole()
                            chunks = len(storage.chunks)
                except OSError as error:
                    self.error = error
                    self.failed.set()
                    return

    def failure(self):
        """One line: what failed writing the bag, and what it holds."""
        error = self.error
        return (f'writing the bag {self.path} failed: {error.strerror or error} '
                f'({error.filename or self._mcap_path}); recording stopped at once; '
                f'the bag holds the {sum(self._complete[2].values())} messages of its chunks '
                f'written whole')

    def _cut_back(self):
        """After a failed write: the file and the counters as they were after the last chunk."""
        storage = self._writer.storage
        (offset, chunks, counts, stats, self._writer.min_timestamp, self._writer.max_timestamp,
         storage.message_start_time, storage.message_end_time) = self._complete
        del storage.chunks[chunks:]
        self._writer.counts.update(counts)
        storage.channel_stats.update(stats)
        try:
            storage.bio.close()  # its buffer holds part of the failed chunk: dropped
        except OSError:
            pass
        storage.bio = open(storage.path, 'r+b')  # noqa: SIM115 (the MCAP writer closes it)
        storage.bio.truncate(offset)
        storage.bio.seek(offset)
        storage.chunk = PendingChunk(2**63 - 1, 0, BytesIO(), defaultdict(list))

    def set_custom_data(self, key, value):
        """Set ``custom_data[key]`` of metadata.yaml (before ``close``)."""
        self._writer.set_custom_data(key, value)

    def close(self):
        """Write what is queued (unless a write failed), then the MCAP summary and metadata.

        Raises
        ------
        BagWriteError
            When even the bag's summary cannot be written.
        """
        self._stop.set()
        self._thread.join()
        try:
            if self.error is not None:
                self._cut_back()
            self._writer.close()
        except OSError as error:
            raise BagWriteError(f'the bag {self.path} could not be finalised: '
                                f'{error.strerror or error}; its chunks written whole stay in '
                                f'the .mcap file (ros2 bag reindex recreates metadata.yaml)'
                                ) from None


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
        # Simulated time: the plant holds before running further than its window ahead of
        # what this recorder confirms (sim.lockstep), so a stalled recorder loses nothing.
        self._confirmed_publisher = None
        self._newest_stamps = {}  # [ns] the newest stamp taken on each stamped sensor topic
        self._confirmed = -1  # [ns] the newest tick confirmed
        if simulated_time:
            self._confirmed_publisher = self.create_publisher(
                ClockMessage, RECORDER_CONFIRMED.name, CLOCK_QOS)
            self._confirmation = ClockMessage()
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

    def _confirm(self, name, stamp):
        """Note that ``name`` delivered the tick ``stamp`` [ns]; confirm each CONFIRM_EVERY."""
        self._newest_stamps[name] = stamp
        if len(self._newest_stamps) < len(STAMPED_SENSORS):
            return
        newest = min(self._newest_stamps.values())
        if newest - self._confirmed >= CONFIRM_EVERY:
            self._confirmed = newest
            self._confirmation.clock = Time(nanoseconds=newest).to_msg()
            self._confirmed_publisher.publish(self._confirmation)

    def release_lock(self):
        """Tell the plant this recorder is done: no part of the lock any more (simulated time)."""
        if self._confirmed_publisher is not None:
            self._confirmation.clock = Time(nanoseconds=RECORDER_DONE_NS).to_msg()
            self._confirmed_publisher.publish(self._confirmation)
            wait_for_acks((self._confirmed_publisher,), RELEASE_WAIT)

    def _make_callback(self, name):
        put, wall_clock = self.bag.put, time.time_ns
        if self._simulated_time:
            stamped = self._topics[name].type in STAMPED_TYPES
            confirms = name in {self.resolve_topic_name(t.name) for t in STAMPED_SENSORS}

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
                if confirms:
                    self._confirm(name, stamp)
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


def _parser():
    """Return the recorder's argument parser."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--output', '-o', type=Path, required=True,
                        help='bag directory to create (must not exist)')
    parser.add_argument('--params-file', type=Path,
                        help='parameter file of the trial, stored in the bag metadata')
    parser.add_argument('--duration', type=float, help='stop after this many seconds')
    parser.add_argument('--simulated-time', action='store_true',
                        help='log times in simulated time (a lockstep trial): the header stamp '
                             'of a stamped message, else the newest stamp seen')
    return parser


def _created_bag(parser, options):
    """Return the BagWriter of ``--output``, the parameter file in its metadata; exit 2 if not."""
    custom_data = {}
    if options.params_file is not None:
        try:
            custom_data[CUSTOM_DATA_PARAMETERS] = options.params_file.read_text()
        except OSError as error:
            parser.exit(2, f'recorder: --params-file {options.params_file}: {error.strerror}\n')
    try:
        return BagWriter(options.output, custom_data,
                         WRITER_BATCH_PERIOD if options.simulated_time else None)
    except BagWriteError as error:
        parser.exit(2, f'recorder: {error}\n')


def main(args=None):
    """Record until SIGINT/SIGTERM or ``--duration``, then print the per-topic counts.

    Returns the exit code: 0, 1 when writing the bag failed, 2 when it cannot be created.
    """
    parser = _parser()
    options, ros_args = parser.parse_known_args(args)
    bag = _created_bag(parser, options)
    finalised = None
    with ros_context(ros_args) as stop:
        recorder = Recorder(bag, simulated_time=options.simulated_time)
        executor = plain_executor(recorder)
        started = time.monotonic()
        try:
            print(f'recording {len(TRIAL_TOPICS)} topics into {options.output}', flush=True)
            spin_until(executor, stop, lambda: bag.failed.is_set() or (
                options.duration is not None
                and time.monotonic() - started >= options.duration))
            elapsed = time.monotonic() - started
            if not bag.failed.is_set():
                drain(executor, recorder)
        finally:
            if rclpy.ok():
                recorder.release_lock()
            recorder.add_silent_topics()
            bag.set_custom_data(CUSTOM_DATA_LOST, json.dumps(recorder.lost_messages()))
            try:
                bag.close()
            except BagWriteError as error:
                finalised = error
            lost = recorder.lost_messages()
            executor.shutdown(timeout_sec=1.0)
            recorder.destroy_node()
    summary = {
        'bag': str(options.output), 'seconds': round(elapsed, 3), 'counts': bag.counts(),
        'lost': lost, 'peak_backlog': bag.peak_backlog,
        'mean_callback_us': round(1e6 * recorder.callback_time
                                  / max(recorder.callback_count, 1), 2)}
    print(json.dumps(summary), flush=True)
    if bag.error is not None:
        print(f'recorder: {bag.failure()}' + (f'; {finalised}' if finalised else ''),
              file=sys.stderr, flush=True)
        return 1
    if finalised is not None:
        print(f'recorder: {finalised}', file=sys.stderr, flush=True)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
