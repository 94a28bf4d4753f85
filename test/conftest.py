"""Session setup for tests over real DDS: own domain id, localhost discovery, cleanup.

At session start this process reserves a free ROS domain id and exports it with
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, so rclpy nodes in the tests and every child process
use it (each pytest-xdist worker is a session of its own). At the end every child still
running is killed and, once every worker has ended, the Fast DDS shared-memory files left
behind by dead processes are removed.

Fixtures: ``ros_domain_id``, ``node_process`` (start ``python -m module`` nodes),
``ros_node`` (an in-process test node); see support/ros_harness.py.  ``machine``: this
machine's timing, measured once per session for the ``timing`` tests (support/timing.py).

Markers (pytest.ini): a test that uses ``node_process`` or ``ros_node`` is marked ``dds`` here;
one that starts a node process otherwise carries the mark itself, and a test not marked
``dds`` that starts one (``python -m hydro_backstepping.*``, ``support.*`` or ``benchmarks``)
fails, so the everyday loop ``-m "not dds and not slow"`` never waits on DDS.

Deadlines: pytest-timeout's signal method fails a test that runs past its timeout in the
test's own thread, and the run goes on.  A call that never returns to Python (a hang inside
rclpy or DDS) cannot be interrupted that way: ``BACKSTOP`` seconds after the test's timeout a
watchdog thread names the test on the terminal, prints every thread's stack and ends the run
with exit code 3 (and faulthandler does the same 10 s later should the thread not get to run).
"""

import faulthandler
import os
import shutil
import subprocess
import sys
import tempfile
import threading

import pytest

from hydro_backstepping.tools.installed_files import config_file
from hydro_backstepping.tools.trial import reserve_domain_id

from support import nodes, timing
from support.listener import Listener
from support.ros_harness import (
    NodeProcess,
    TestNode,
    remove_orphaned_shm,
    shm_files,
)

DDS_FIXTURES = frozenset({'node_process', 'ros_node', 'machine'})
BACKSTOP = 60.0  # [s] after a test's timeout
BACKSTOP_EXIT = 3
NODE_MODULES = ('hydro_backstepping.', 'support.', 'benchmarks')
_session = {}


def pytest_configure(config):
    # The terminal's stderr (output capture is suspended here): where the backstop writes.
    _session['stderr'] = os.dup(2)
    domain_id, reservation = reserve_domain_id()
    _session.update(domain_id=domain_id, reservation=reservation, shm_before=shm_files(),
                    log_dir=tempfile.mkdtemp(prefix='hydro_backstepping-ros-log-'))
    os.environ['ROS_DOMAIN_ID'] = str(domain_id)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ['ROS_LOG_DIR'] = _session['log_dir']


def pytest_unconfigure(config):
    if not _session:
        return
    NodeProcess.kill_all()
    # Under pytest-xdist the other workers may still run: only the controlling process, the
    # last to end, removes what dead processes left in /dev/shm.
    if 'PYTEST_XDIST_WORKER' not in os.environ:
        remove_orphaned_shm(shm_files() - _session['shm_before'])
    shutil.rmtree(_session['log_dir'], ignore_errors=True)
    _session.pop('reservation').close()
    os.close(_session.pop('stderr'))
    _session.clear()


def pytest_report_header(config):
    return (f'ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]} '
            f'ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"]}')


def pytest_collection_modifyitems(config, items):
    """Mark ``dds`` every test that uses a DDS fixture, ``timing`` every one that uses ``machine``.

    Directly or through another fixture.
    """
    for item in items:
        fixtures = set(getattr(item, 'fixturenames', ()))
        if DDS_FIXTURES & fixtures:
            item.add_marker(pytest.mark.dds)
        if 'machine' in fixtures:
            item.add_marker(pytest.mark.timing)


def _timeout(item):
    marker = item.get_closest_marker('timeout')
    if marker is not None and marker.args:
        return float(marker.args[0])
    return float(item.config.getini('timeout') or 0.0)


class _GuardedPopen(subprocess.Popen):
    """Popen that refuses to start a node process in a test not marked ``dds``."""

    test_id = None

    def __init__(self, args, *rest, **kwargs):
        words = [str(word) for word in (args if isinstance(args, (list, tuple)) else [args])]
        if (self.test_id is not None and len(words) > 2 and words[0] == sys.executable
                and words[1] == '-m' and words[2].startswith(NODE_MODULES)):
            raise AssertionError(f'{self.test_id} starts `python -m {words[2]}` but is not '
                                 f'marked dds: add @pytest.mark.dds')
        super().__init__(args, *rest, **kwargs)


def _backstop(nodeid, seconds):
    """End the run: ``nodeid`` has not come back to Python for ``seconds``."""
    stderr = _session['stderr']
    os.write(stderr, f'\n\nBACKSTOP: {nodeid} has not returned within {seconds:g} s (its '
                     f'timeout did not interrupt it: a call that never returns to Python); '
                     f"every thread's stack follows, then the run ends\n".encode())
    faulthandler.dump_traceback(file=stderr, all_threads=True)
    NodeProcess.kill_all()
    os._exit(BACKSTOP_EXIT)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """Arm the backstop for the test; guard process starts in tests not marked ``dds``."""
    timeout = _timeout(item)
    backstop = None
    if timeout > 0:
        backstop = threading.Timer(timeout + BACKSTOP, _backstop,
                                   (item.nodeid, timeout + BACKSTOP))
        backstop.daemon = True
        backstop.start()
        faulthandler.dump_traceback_later(timeout + BACKSTOP + 10.0, exit=True,
                                          file=_session['stderr'])
    guarded = item.get_closest_marker('dds') is None
    if guarded:
        _GuardedPopen.test_id = item.nodeid
        subprocess.Popen = _GuardedPopen
    try:
        yield
    finally:
        if backstop is not None:
            backstop.cancel()
            faulthandler.cancel_dump_traceback_later()
        if guarded:
            subprocess.Popen = _GuardedPopen.__mro__[1]
            _GuardedPopen.test_id = None


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """Add the output of the test's node processes to the report of a failing test."""
    outcome = yield
    report = outcome.get_result()
    if report.failed:
        for node_process in getattr(item, 'node_processes', []):
            report.sections.append((f'node process {node_process.name}',
                                    node_process.output()))


@pytest.fixture(scope='session')
def ros_domain_id():
    """Return the ROS domain id of this test session (also in os.environ['ROS_DOMAIN_ID'])."""
    return int(os.environ['ROS_DOMAIN_ID'])


@pytest.fixture(scope='session')
def machine(tmp_path_factory):
    """Return this machine's ``timing.MachineTiming``, measured on first use."""
    log_dir = tmp_path_factory.mktemp('timing_probe')
    with TestNode('timing_test_node') as test_node, NodeProcess(
            'support.timing_probe', log_dir=log_dir, name='timing_probe') as probe:
        measured = timing.measure(probe, test_node)
    _session['machine'] = measured
    print(f'\nmachine timing: {measured}')
    return measured


def pytest_terminal_summary(terminalreporter):
    """Say what the timing tests' bounds were derived from."""
    if 'machine' in _session:
        terminalreporter.write_line(f'timing bounds from this machine: {_session["machine"]}')


@pytest.fixture
def node_process(request, tmp_path):
    """Start ``python -m module args`` as a node: ``node_process(module, *args, env=, name=)``.

    Returns the started ``NodeProcess``; whatever still runs at the end of the test gets
    SIGINT, then SIGKILL after 5 s. A failing test's report shows each process's output.
    """
    request.node.node_processes = []

    def start(module, *args, env=None, name=None):
        started = NodeProcess(module, *args, log_dir=tmp_path, env=env, name=name).start()
        request.node.node_processes.append(started)
        return started

    yield start
    for started in request.node.node_processes:
        started.terminate(timeout=5.0)


@pytest.fixture
def ros_node():
    """Give an rclpy test node on the session's domain, spun in a background thread."""
    with TestNode('test_node') as node:
        yield node


@pytest.fixture
def start_controller(node_process, tmp_path):
    """Start the controller on the default configuration, with ``overrides`` on top."""
    def start(**overrides):
        args = ['--ros-args', '--params-file', config_file()]
        if overrides:
            args += ['--params-file', nodes.controller_parameter_file(tmp_path, overrides)]
        return node_process('hydro_backstepping.nodes.controller_node', *args)
    return start


@pytest.fixture
def start_feed(node_process):
    """Start the sensor_feed process (support/sensor_feed.py): the four sensors at 1 kHz."""
    return lambda: nodes.start_feed(node_process)


@pytest.fixture
def running(start_controller, start_feed, ros_node):
    """Start controller and feed together; return (process, listener) once the law runs."""
    def start(piston=False, **overrides):
        listener = Listener(ros_node, piston)
        process = start_controller(**overrides)
        start_feed()
        listener.wait_matched()
        listener.wait('the first status', lambda: listener.statuses, timeout=15.0)
        listener.wait_for_state('running')
        return process, listener
    return start
