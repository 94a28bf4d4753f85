"""Recorder throughput: messages published on every trial topic against messages in the bag.

    python -m benchmarks recorder                     # 8 topics x 1 kHz for 10 s
    python -m benchmarks recorder --rates 1000 2000 4000 --seconds 5
    python -m benchmarks recorder --publisher-depth 10 --seconds 60
    python -m benchmarks recorder --quick            # 2 s, the smoke test's

For each rate the recorder runs as its own process; this process publishes messages of the
trial types (sizes as the nodes publish them) on every trial topic at that rate (reliable,
keep last ``--publisher-depth``), waits until the recorder acknowledged them, stops it with
SIGINT and reads the bag.  Printed per rate: the messages per second offered, published and
recorded, what the middleware reported lost, the recorder's CPU use (one core = 100 %), its
callback time and peak writer backlog, the bag size; the JSON goes to ``--output``.
Uses ROS_DOMAIN_ID if set, else a free one; discovery stays on this host.
"""

import json
import os
from pathlib import Path
import tempfile
import time

import rclpy
from rclpy.duration import Duration
from rclpy.node import Node
from rosbags.rosbag2 import Reader

from benchmarks.report import command_line, print_table
from hydro_backstepping.nodes.topics import STREAMING_TOPICS
from hydro_backstepping.tools.recorder import message_class
from hydro_backstepping.tools.trial import Child, reserve_domain_id


def sample_message(msgtype):
    """Return a message of the size the nodes publish (22 status fields, one joint)."""
    msg = message_class(msgtype)()
    if msgtype.endswith('JointState'):
        msg.name, msg.position = ['cylinder'], [0.15]
    elif msgtype.endswith('Float64MultiArray'):
        msg.data = [0.0] * 22
    return msg


def run_rate(node, rate, seconds, depth, folder):
    """Record ``seconds`` at ``rate`` [Hz] per topic, publisher history ``depth``; the numbers."""
    bag = folder / f'bag-{rate:g}'
    recorder = Child(f'recorder-{rate:g}', 'hydro_backstepping.tools.recorder', ['--output', bag],
                     folder)
    publishers = [node.create_publisher(message_class(t.type), t.name, depth)
                  for t in STREAMING_TOPICS]
    messages = [sample_message(t.type) for t in STREAMING_TOPICS]
    deadline = time.monotonic() + 30.0
    while not (all(p.get_subscription_count() for p in publishers)
               and all(recorder.log_has(f'matched {t.path()}:') for t in STREAMING_TOPICS)):
        if time.monotonic() > deadline:
            raise RuntimeError(f'the recorder did not match within 30 s:\n{recorder.log_tail()}')
        time.sleep(0.01)
    cpu_before = recorder.cpu_time()
    count = round(rate * seconds)
    start = time.monotonic()
    for index in range(count):
        time.sleep(max(0.0, start + index / rate - time.monotonic()))
        for publisher, msg in zip(publishers, messages, strict=True):
            publisher.publish(msg)
    published_for = time.monotonic() - start
    for publisher in publishers:
        publisher.wait_for_all_acked(Duration(seconds=10.0))
    cpu = recorder.cpu_time() - cpu_before
    recorder.stop((20.0, 5.0))
    for publisher in publishers:
        node.destroy_publisher(publisher)
    summary = json.loads(recorder.log_path.read_text().strip().splitlines()[-1])
    with Reader(bag) as reader:
        recorded = reader.message_count
    total = count * len(STREAMING_TOPICS)
    return {
        'rate_per_topic': rate, 'topics': len(STREAMING_TOPICS), 'publisher_depth': depth,
        'seconds': round(published_for, 3),
        'offered_per_second': rate * len(STREAMING_TOPICS),
        'published_per_second': round(total / published_for),
        'published': total, 'recorded': recorded, 'lost': summary['lost'],
        'recorder_cpu_percent': round(100.0 * cpu / published_for, 1),
        'mean_callback_us': summary['mean_callback_us'], 'peak_backlog': summary['peak_backlog'],
        'bag_megabytes': round(sum(p.stat().st_size for p in bag.iterdir()) / 1e6, 2),
    }


def measure(options):
    """Run the rates given on the command line and print a table; return the report."""
    rates, seconds = ([1000.0], 2.0) if options.quick else (options.rates, options.seconds)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if 'ROS_DOMAIN_ID' not in os.environ:
        domain_id, _reservation = reserve_domain_id()
        os.environ['ROS_DOMAIN_ID'] = str(domain_id)
    rclpy.init()
    node = Node('recorder_benchmark')
    results = []
    try:
        with tempfile.TemporaryDirectory(prefix='recorder-benchmark-') as folder:
            for rate in rates:
                print(f'recording {seconds:g} s at {rate:g} Hz per topic ...', flush=True)
                results.append(run_rate(node, rate, seconds, options.publisher_depth,
                                        Path(folder)))
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    print_table(f'Recorder at full rate, {len(STREAMING_TOPICS)} topics, publishers keep last '
                f'{options.publisher_depth}',
                ['Hz per topic', 'published', 'recorded', 'lost', 'CPU % of a core',
                 'callback us', 'peak backlog', 'bag MB'],
                [[f'{r["rate_per_topic"]:g}', r['published'], r['recorded'], r['lost'],
                  r['recorder_cpu_percent'], r['mean_callback_us'], r['peak_backlog'],
                  r['bag_megabytes']] for r in results])
    return {'benchmark': 'recorder', 'quick': options.quick, 'rates': results}


def _options(parser):
    parser.add_argument('--rates', type=float, nargs='+', default=[1000.0],
                        help='messages per second per topic (default 1000)')
    parser.add_argument('--seconds', type=float, default=10.0, help='per rate (default 10)')
    parser.add_argument('--publisher-depth', type=int, default=1000,
                        help='keep-last history of the publishers (default 1000; the nodes: 10)')


def main(argv=None):
    """Command line: ``python -m benchmarks recorder [--quick] ...``."""
    return command_line('recorder', __doc__, measure, argv,
                        quick='2 s at 1 kHz, for the smoke test', options=_options)


if __name__ == '__main__':
    main()
