"""The trial over real DDS in separate processes, its cleanup, and the launch file.

Convergence bound.  The trial runs in lockstep by default: its bag equals, step for step, the
offline simulation of its parameter file (the report's offline twin), which tracks the default
50 mm, 0.5 Hz sine with an RMS error after the transient of about 7.5 um.  SETTLED_RMS_BOUND =
50 um passes that, on any machine, and fails a loop that lost the lockstep (a free run under
the watchdog) or never closed (the reference alone has 35 mm RMS).  How a loop on the wall
clock fares is the real-time benchmark's question (``python -m benchmarks realtime``).
"""

from collections import Counter
from dataclasses import replace
import json
import math
import os
from pathlib import Path
import re
import signal

from mcap.reader import make_reader
import numpy as np
import pytest
import rclpy
from rclpy.serialization import deserialize_message
from rosbags.rosbag2 import Reader
from std_msgs.msg import Float64MultiArray
import yaml

from hydro_backstepping.core.estimation import EstimatorOptions
from hydro_backstepping.core.laws import REGISTRY
from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.nodes.controller_parameters import controller_groups
from hydro_backstepping.nodes.qos import QOS
from hydro_backstepping.nodes.status import decode, status_template
from hydro_backstepping.nodes.topics import (
    CONTROLLER_NODE,
    CONTROLLER_STATUS,
    DIAGNOSTICS,
    PLANT_NODE,
    TRIAL_TOPICS,
)
from hydro_backstepping.tools import analysis
from hydro_backstepping.tools.installed_files import SOURCE_ROOT, config_file
from hydro_backstepping.tools.report import read_bag, summary_lines, write_report
from hydro_backstepping.tools.trial import (
    TrialMonitor,
    parse_arguments,
    recorder_matched,
    trial_parameters,
)
from hydro_backstepping.tools.twin import node_parameters

from support.layouts import check_foxglove, check_plotjuggler, first_messages
from support.nodes import SENSORS, message_type
from support.polling import wait_for
from support.ros_harness import NodeProcess
from support.services import set_parameter
from support.trials import assert_complete

SETTLED_RMS_BOUND = 50e-6  # [m], see the module docstring
STAMPED_TOPICS = {topic.path(): message_type(topic) for topic in SENSORS.values()}


def started_pids(trial):
    """Process ids of the children the trial announced (``started NAME (pid N)``)."""
    return {name: int(pid) for name, pid in
            re.findall(r'started (\w+) \(pid (\d+)\)', trial.stdout_path.read_text())}


def is_running(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def wait_for_output(process, text, timeout):
    """Wait until ``process`` prints ``text``; fail at once when it ends first."""
    def printed():
        assert process.poll() is None, process.output()
        return text in process.stdout_path.read_text()

    wait_for(f'{text!r} from {process.name}', printed, timeout, period=0.1, seen=process.output)


def read_mcap(bag):
    """Messages per topic through the mcap library: [(log_time, data), ...]."""
    messages = {}
    with open(bag / 'bag.mcap', 'rb') as stream:
        for _, channel, message in make_reader(stream).iter_messages():
            messages.setdefault(channel.topic, []).append((message.log_time, message.data))
    return messages


@pytest.fixture(scope='module')
def short_trial(tmp_path_factory):
    """Run ``trial --duration 4`` on the default configuration; return (process, folder).

    The file sets ``autostart: true`` in both node sections, as a user's may: the trial drives
    the nodes' transitions all the same.
    """
    folder = tmp_path_factory.mktemp('trial')
    output = folder / 'run'
    document = yaml.safe_load(config_file().read_text())
    for node in (PLANT_NODE, CONTROLLER_NODE):
        document[node]['ros__parameters']['autostart'] = True
    params = folder / 'autostart.yaml'
    params.write_text(yaml.safe_dump(document))
    process = NodeProcess('hydro_backstepping.tools.trial', '--duration', 4, '--output', output,
                          '--params-file', params, log_dir=folder, name='trial').start()
    try:
        process.process.wait(240.0)
    finally:
        process.terminate()
    return process, output


@pytest.mark.dds
@pytest.mark.slow
@pytest.mark.timeout(300)
def test_the_plotting_layouts_name_what_the_trial_bag_holds(short_trial):
    """config/plotjuggler_trial.xml and config/foxglove_trial.json against a real trial's bag."""
    process, output = short_trial
    assert process.process.returncode == 0, process.output()
    messages = first_messages(output / 'bag')
    check_plotjuggler(messages)
    check_foxglove(messages)


@pytest.mark.dds
@pytest.mark.slow
@pytest.mark.timeout(300)
def test_short_trial_bag_reads_back_complete(short_trial):
    """Plant, controller and recorder as separate processes over DDS for 4 s of control.

    The bag reads back with rosbags and with the mcap reader, both counting the same messages
    on every trial topic as metadata.yaml and the recorder; a plant tick recorded on one of
    the four stamped sensor topics is missing from another only as far as the middleware
    reported that topic's samples lost, so nothing is lost silently.  (A recorder not
    scheduled for about 70 ms on a loaded machine overflows its shared-memory port and loses
    samples its publishers no longer hold; see ``hydro_backstepping.tools.recorder``.  The lost
    count also holds what a node published before the recorder's subscription matched it, so it
    bounds the missing ticks and is not equated with them.)
    """
    process, output = short_trial
    assert process.process.returncode == 0, process.output()
    bag = output / 'bag'
    with Reader(bag) as reader:
        rosbags_counts = Counter()
        for connection, _, _ in reader.messages():
            rosbags_counts[connection.topic] += 1
        listed = {c.topic: c.msgcount for c in reader.connections}
    mcap = read_mcap(bag)
    mcap_counts = {topic: len(messages) for topic, messages in mcap.items()}
    expected_topics = {t.path() for t in TRIAL_TOPICS}
    assert set(mcap_counts) == set(rosbags_counts) == expected_topics
    assert mcap_counts == dict(rosbags_counts) == listed
    assert all(count > 0 for count in mcap_counts.values()), mcap_counts

    stamps = {}
    for topic, msg_type in STAMPED_TOPICS.items():
        headers = [deserialize_message(data, msg_type).header.stamp for _, data in mcap[topic]]
        stamps[topic] = np.array([s.sec * 1_000_000_000 + s.nanosec for s in headers])
    recorder_summary = json.loads(
        (output / 'logs' / 'recorder.log').read_text().strip().splitlines()[-1])
    assert recorder_summary['counts'] == listed
    missing = analysis.unmatched_stamps(stamps)
    assert all(missing[topic] <= recorder_summary['lost'].get(topic, 0) for topic in missing), \
        (missing, recorder_summary['lost'])


@pytest.mark.dds
@pytest.mark.slow
@pytest.mark.timeout(300)
def test_short_trial_equals_its_offline_twin_and_converges(short_trial):
    """Every step in the bag, each the twin's; then the error stays under SETTLED_RMS_BOUND."""
    process, output = short_trial
    assert process.process.returncode == 0, process.output()
    report = json.loads((output / 'report.json').read_text())
    tracking = report['tracking']
    assert report['time_mode'] == 'lockstep' and tracking['duration'] > 3.0
    twin = report['offline_twin']
    assert twin['max_force_difference'] == 0.0 and twin['max_error_difference'] == 0.0
    assert_complete(read_bag(output / 'bag'), 4000)
    assert tracking['rms_settled'] < SETTLED_RMS_BOUND, (tracking, report['flags'])
    assert report['real_time_factor'] > 0.0  # the plant's diagnostics are in the bag


@pytest.mark.dds
@pytest.mark.slow
@pytest.mark.timeout(300)
def test_report_of_the_recorded_trial_has_the_rms_of_the_recorded_arrays(short_trial):
    """RMS of e from controller/status, decoded with rclpy from the mcap file, is the report's."""
    _, output = short_trial
    error = np.array([decode(deserialize_message(data, Float64MultiArray))['tracking_error']
                      for _, data in read_mcap(output / 'bag')['/controller/status']])
    report = json.loads((output / 'report.json').read_text())
    assert report['tracking']['rms'] == pytest.approx(math.sqrt(np.mean(error ** 2)), rel=1e-12)
    assert report['tracking']['max'] == pytest.approx(np.max(np.abs(error)), rel=1e-12)
    assert report['params_source'] == 'controller/settings in the bag'
    for plot in report['plots']:
        assert Path(plot).parent == output and Path(plot).stat().st_size > 10_000


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_ctrl_c_stops_every_process_and_keeps_a_readable_bag(node_process, tmp_path):
    """SIGINT to the trial during the run: every child ends, the bag closes, a report follows."""
    output = tmp_path / 'run'
    trial = node_process('hydro_backstepping.tools.trial', '--duration', 60, '--output', output,
                         '--no-plots', name='trial')
    wait_for_output(trial, ' s  |e|', timeout=240.0)  # the first progress line
    children = started_pids(trial)
    assert set(children) == {'recorder', 'plant', 'controller'}
    assert all(is_running(pid) for pid in children.values())
    ended = trial.terminate(signal.SIGINT, timeout=60.0)
    assert (ended.returncode, ended.killed) == (130, False), trial.output()
    assert not any(is_running(pid) for pid in children.values()), children
    stdout = trial.stdout_path.read_text()
    for name in children:
        assert f'stopped {name}: exit 0' in stdout, stdout
    with Reader(output / 'bag') as reader:
        assert reader.message_count > 0
    assert (output / 'report.json').is_file()


@pytest.mark.dds
@pytest.mark.slow
@pytest.mark.timeout(300)
def test_a_runtime_retune_reaches_the_report_from_the_bag_alone(node_process, ros_node,
                                                                  tmp_path):
    """``backstepping.k2`` set while a lockstep trial runs: the bag's settings say when."""
    output = tmp_path / 'run'
    trial = node_process('hydro_backstepping.tools.trial', '--duration', 3, '--output', output,
                         '--no-report', name='trial')
    wait_for_output(trial, 'simulated in', 120.0)  # the loop runs: the first progress line
    result = set_parameter(ros_node, 'backstepping.k2', 300.0)
    assert result.successful, result.reason
    assert trial.process.wait(240.0) == 0, trial.output()
    results = write_report(output / 'bag', tmp_path / 'report')  # the bag, nothing else
    assert results['params_source'] == 'controller/settings in the bag'
    (change,) = results['settings']['changes']
    assert change['parameters'] == {'backstepping.k2': 300.0}
    assert 0.0 < change['time'] < 3.0  # the reference time it took effect at
    lines = summary_lines(results)
    assert any(line.startswith('runtime change at ') and 'backstepping.k2 = 300.0' in line
               for line in lines), lines


class RecorderLog:
    """Stands in for the recorder process: its log, as ``matched TOPIC: N publisher(s)``."""

    def __init__(self, *matches):
        self.text = '\n'.join(f'matched {topic.path()}: {count} publisher(s)'
                               for topic, count in matches)

    def log_has(self, text):
        return text in self.text


def test_the_trial_waits_until_the_recorder_matched_every_publisher_of_a_topic():
    """Diagnostics come from both nodes: the second node's counts only at its second match.

    Missed, the bag of a short trial can lack the plant's diagnostics, and with them the
    real-time factor.
    """
    controller = [(topic, 1) for topic in TRIAL_TOPICS if CONTROLLER_NODE in topic.publishers]
    plant = [(topic, 1) for topic in TRIAL_TOPICS if topic.publishers == (PLANT_NODE,)]
    assert recorder_matched(RecorderLog(*controller), {CONTROLLER_NODE})
    assert not recorder_matched(RecorderLog(*controller), {CONTROLLER_NODE, PLANT_NODE})
    assert not recorder_matched(RecorderLog(*controller, *plant), {CONTROLLER_NODE, PLANT_NODE})
    both = [(topic, 2) for topic in TRIAL_TOPICS if len(topic.publishers) == 2]
    assert recorder_matched(RecorderLog(*controller, *plant, *both), {CONTROLLER_NODE, PLANT_NODE})


def test_the_monitor_takes_the_newest_status_when_asked_and_no_callback_a_status(ros_node):
    """Its main executor spins no status subscription; asked, it has the newest of a burst."""
    rclpy.init()
    monitor = TrialMonitor()
    try:
        assert [item.topic_name for item in monitor.subscriptions] == [DIAGNOSTICS.path()]
        publisher = ros_node.node.create_publisher(Float64MultiArray, CONTROLLER_STATUS.name, QOS)
        message = status_template(('time', 'tracking_error'))

        def publish(time):
            publisher.publish(message.pack(None, time, 0.0))

        # Best effort: what comes before the monitor's reader matched the publisher is lost.
        wait_for('a first status', lambda: publish(-1.0) or monitor.latest_status(), 10.0)
        for index in range(50):
            publish(float(index))
        wait_for('the last status', lambda: monitor.latest_status()['time'] == 49.0, 10.0)
    finally:
        monitor.destroy_node()
        rclpy.try_shutdown()


def test_law_override_lands_in_the_controller_section(tmp_path):
    source = SOURCE_ROOT / 'config' / 'default.yaml'
    assert trial_parameters(source) == source.read_text()
    document = yaml.safe_load(trial_parameters(source, 'pid'))
    assert document['backstepping_controller']['ros__parameters']['law'] == 'pid'
    original = yaml.safe_load(source.read_text())
    assert document['/**'] == original['/**']
    assert document['hydraulic_plant'] == original['hydraulic_plant']


def test_a_law_override_leaves_the_estimator_to_the_law_unless_the_file_sets_it(tmp_path):
    """A --law trial's controller gets the law's own estimator, or the file's where it sets one."""
    source = SOURCE_ROOT / 'config' / 'default.yaml'
    own = tmp_path / 'own.yaml'
    own.write_text(source.read_text() + '    estimator.spool_drift_density: 0.5\n')

    def estimator(params_file, law):
        values = node_parameters(yaml.safe_load(trial_parameters(params_file, law)),
                                 CONTROLLER_NODE)
        assert values['law'] == law
        group = controller_groups(ModelParameters(), 1.0e-3, values['law']).estimator
        return group.checked(group.values(values))

    for law in ('backstepping', 'backstepping_predictive'):
        wanted = EstimatorOptions(**REGISTRY[law].estimator_options)
        assert estimator(source, law) == wanted
        assert estimator(own, law) == replace(wanted, spool_drift_density=0.5)


def test_arguments_are_checked(tmp_path, capsys):
    with pytest.raises(SystemExit):
        parse_arguments(['--output', str(tmp_path)])  # exists
    assert 'exists already' in capsys.readouterr().err
    with pytest.raises(SystemExit):
        parse_arguments(['--duration', '-1'])
    assert '--duration must be positive' in capsys.readouterr().err
    with pytest.raises(SystemExit):
        parse_arguments(['--law', 'fuzzy'])
    options = parse_arguments(['--output', str(tmp_path / 'new'), '--law', 'pid'])
    assert (options.duration, options.law, options.no_report) == (10.0, 'pid', False)


@pytest.mark.parametrize('domain_id', ['233', '-1', 'seven'])
def test_a_domain_id_dds_cannot_use_is_refused_before_anything_starts(
        tmp_path, capsys, monkeypatch, domain_id):
    monkeypatch.setenv('ROS_DOMAIN_ID', domain_id)
    with pytest.raises(SystemExit) as ended:
        parse_arguments(['--output', str(tmp_path / 'new')])
    assert ended.value.code == 2
    assert f'ROS_DOMAIN_ID={domain_id} is not a domain id DDS can use' in (
        capsys.readouterr().err)
