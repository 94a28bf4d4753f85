"""The DDS test harness itself: domains, node processes, the test node, cleanup."""

import os
from pathlib import Path
import signal
import subprocess
import sys
import threading

import pytest
from std_msgs.msg import Float64

from hydro_backstepping.tools.trial import DOMAIN_IDS, reserve_domain_id

from support.float64_talker import HISTORY
from support.nodes import UDP_LOOPBACK_ENV
from support.ros_harness import (
    TeardownTimeoutError,
    TestNode,
    remove_orphaned_shm,
    shm_family,
    shm_files_in_use,
    within,
)


def shm_files_of(pid):
    """Return the /dev/shm files a process has mapped or open."""
    mapped = {Path(line.split()[5]) for line in Path(f'/proc/{pid}/maps').read_text().splitlines()
              if len(line.split()) > 5 and line.split()[5].startswith('/dev/shm/')}
    opened = {Path(os.readlink(fd)) for fd in Path(f'/proc/{pid}/fd').iterdir()
              if os.readlink(fd).startswith('/dev/shm/')}
    return mapped | opened


def test_session_holds_its_own_domain(ros_domain_id):
    assert os.environ['ROS_DOMAIN_ID'] == str(ros_domain_id)
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert ros_domain_id in DOMAIN_IDS
    # Trials and sessions reserve with the same coordinator: the session's id is taken.
    with pytest.raises(RuntimeError, match='reserved by another trial or test session'):
        reserve_domain_id(domain_ids=range(ros_domain_id, ros_domain_id + 1))
    other_id, reservation = reserve_domain_id()
    with reservation:
        assert other_id != ros_domain_id
        with pytest.raises(RuntimeError, match='wait for one to end, or set ROS_DOMAIN_ID'):
            reserve_domain_id(domain_ids=range(other_id, other_id + 1))
    _, released = reserve_domain_id(domain_ids=range(other_id, other_id + 1))
    released.close()


def test_talker_process_publishes_at_100_hz_and_stops_on_sigint(
        node_process, ros_node, machine):
    talker = node_process('support.float64_talker', '--rate', 100)
    assert ros_node.wait_for_publishers('harness/float64', timeout=15.0) == 1
    received = ros_node.collect('harness/float64', Float64, count=100, qos=HISTORY)

    counts = [item.msg.data for item in received]
    assert counts == [counts[0] + index for index in range(100)]  # reliable, deep: none lost
    mean_period = (received[-1].time - received[0].time) / 99
    assert 0.005 < mean_period < machine.limit(0.01, 0.01)  # [s] a 100 Hz timer
    window = ros_node.collect('harness/float64', Float64, duration=0.5)
    assert 0.5 * machine.rate_floor(100.0, 0.4) <= len(window) <= 80  # 50 in 0.5 s at 100 Hz
    assert window[-1].time - window[0].time < 0.5
    with pytest.raises(ValueError, match='exactly one of count= and duration='):
        ros_node.collect('harness/float64', Float64)
    ended = talker.terminate(signal.SIGINT, timeout=10.0)
    assert (ended.returncode, ended.killed) == (0, False), talker.output()
    assert 'publishing harness/float64 at 100 Hz' in talker.stdout_path.read_text()


def test_publisher_on_another_domain_is_not_seen(node_process, ros_node):
    other_id, reservation = reserve_domain_id()
    with reservation, TestNode('other_domain_node', domain_id=other_id) as other_node:
        node_process('support.float64_talker', '--topic', 'harness/other_domain',
                     env={'ROS_DOMAIN_ID': str(other_id)})
        assert other_node.wait_for_publishers('harness/other_domain', timeout=15.0) == 1
        assert len(other_node.collect('harness/other_domain', Float64, count=5)) == 5
        # A talker on this session's domain, started later, is discovered here ...
        node_process('support.float64_talker', '--topic', 'harness/this_domain')
        assert ros_node.wait_for_publishers('harness/this_domain', timeout=15.0) == 1
        # ... and the one on the other domain, running all along, is not.
        assert ros_node.node.count_publishers('harness/other_domain') == 0
        assert other_node.node.count_publishers('harness/this_domain') == 0


def test_test_node_publishes_at_rate_to_a_subscriber(ros_node):
    with TestNode('listener') as listener:
        listener.node.create_subscription(Float64, 'harness/from_test', lambda msg: None, 10)
        assert ros_node.wait_for_subscribers('harness/from_test', timeout=10.0) == 1
        with ros_node.publish_at_rate('harness/from_test', Float64, 200.0,
                                      lambda index: Float64(data=float(index))) as publisher:
            received = listener.collect('harness/from_test', Float64, count=20)
        counts = [item.msg.data for item in received]
        assert counts == [counts[0] + index for index in range(20)]
        assert publisher.count >= counts[-1] + 1


def test_collect_times_out_when_nothing_publishes(ros_node):
    with pytest.raises(TimeoutError, match='harness/silent'):
        ros_node.collect('harness/silent', Float64, count=1, timeout=0.5)


def test_process_ignoring_sigterm_is_aborted_with_its_stacks_and_its_shared_memory_removed(
        node_process, ros_node):
    talker = node_process('support.float64_talker', '--ignore-sigterm', '--topic',
                          'harness/stubborn')
    ros_node.wait_for_publishers('harness/stubborn', timeout=15.0)
    held = {path for path in shm_files_of(talker.pid) if path.name.startswith('fastrtps_')}
    assert held, 'the talker uses no Fast DDS shared memory: nothing to clean up here'

    ended = talker.terminate(signal.SIGTERM, timeout=1.0)
    assert ended.killed and ended.returncode == -signal.SIGABRT
    assert ended.elapsed >= 1.0  # it was given its second
    stacks = talker.stderr_path.read_text()
    assert 'Fatal Python error: Aborted' in stacks and 'float64_talker.py' in stacks, stacks

    removed = remove_orphaned_shm(held)
    # A live peer that still sends to the dead talker's ports (until its lease runs out) opens
    # them again, and Fast DDS creates a port it opens: such a file is back, and in use.
    back = {path for path in removed if path.exists()}
    families_in_use = {shm_family(path) for path in shm_files_in_use()}
    assert removed, f'none of {sorted(held)} was removed; in use: {sorted(families_in_use)}'
    assert all(path.name.startswith('fastrtps_port') and shm_family(path) in families_in_use
               for path in back), f'removed, yet still there and unused: {sorted(back)}'
    for kept in held - removed:  # a live process (the test node) still uses these
        assert shm_family(kept) in families_in_use


def test_a_process_with_the_loopback_profile_uses_no_shared_memory_and_is_heard_over_udp(
        node_process, ros_node):
    """config/fastdds_loopback.xml leaves a process no shared-memory port, its own or a peer's.

    Its peers (this process, under LOCALHOST) keep theirs and reach it over UDP.
    """
    talker = node_process('support.float64_talker', '--rate', 100, '--topic', 'harness/udp',
                          env=UDP_LOOPBACK_ENV)
    ros_node.wait_for_publishers('harness/udp', timeout=15.0)
    received = ros_node.collect('harness/udp', Float64, count=20, qos=HISTORY)
    counts = [item.msg.data for item in received]
    assert counts == [counts[0] + index for index in range(20)]
    held = sorted(path for path in shm_files_of(talker.pid) if path.name.startswith('fastrtps_'))
    assert not held, f'the talker with the loopback profile maps {held}'


def test_a_teardown_call_that_does_not_return_is_abandoned_with_an_error_naming_it():
    release = threading.Event()
    try:
        with pytest.raises(TeardownTimeoutError,
                           match=r'^destroy_node\(\) of stuck did not return within 0.1 s'):
            within(0.1, 'destroy_node() of stuck', release.wait)
    finally:
        release.set()  # let the abandoned thread end


def test_a_teardown_call_in_time_gives_its_value_or_its_error():
    assert within(5.0, 'a sum', sum, [1, 2]) == 3
    with pytest.raises(ZeroDivisionError):
        within(5.0, 'a division', divmod, 1, 0)


def test_the_machine_is_measured_once_with_a_timer_and_round_trips(machine, request):
    assert request.getfixturevalue('machine') is machine  # once per session
    assert 0.0 < machine.timer_rate <= 1100.0  # [Hz] a 1 kHz timer
    assert 0.0 < machine.round_trip_p50 <= machine.round_trip_p99 <= machine.round_trip_max
    assert machine.slowdown >= 1.0
    assert machine.limit(0.02, 0.08) >= 0.1 and machine.rate_floor(1000.0, 0.75) <= 750.0
    print(f'machine timing: {machine}')


def test_a_test_not_marked_dds_cannot_start_a_node_process():
    with pytest.raises(AssertionError, match='starts `python -m support.float64_talker` but is '
                                             'not marked dds'):
        subprocess.run([sys.executable, '-m', 'support.float64_talker', '--help'], timeout=30)
