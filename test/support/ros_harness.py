"""Run real ROS 2 nodes over real DDS in tests: domains, child processes, a test-side node.

- ``NodeProcess`` starts ``python -m module args`` in its own process group with its output in
  files, stops it with a signal and a deadline, and kills it hard when that passes (the
  package's supervisor, :class:`hydro_backstepping.tools.supervisor.ChildProcess`).
- ``TestNode`` is an rclpy node in its own context, spun by an EventsExecutor in a background
  thread, with waits that poll the ROS graph (never blind sleeps) and hard timeouts.
- ``parameter_nodes`` makes nodes without services for tests of parameter declaration.
- ``remove_orphaned_shm`` deletes the Fast DDS shared-memory files that no live process uses.

Every wait has a deadline: a test that would hang fails with what was seen instead.  So does
every teardown: rclpy's ``destroy_node`` and context shutdown run through ``within``, which
abandons a call that does not return (seen once on a slow machine: ``destroy_service``) and
fails that one test with a ``TeardownTimeoutError`` naming it, so the run goes on.
"""

from collections import namedtuple
from contextlib import contextmanager
import itertools
import os
from pathlib import Path
import signal
import threading
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from hydro_backstepping.tools.supervisor import ChildProcess

from support.paths import TEST_DIR, python_path
from support.polling import wait_for

SHM_DIR = Path('/dev/shm')
SHM_PATTERNS = ('fastrtps_*', 'sem.fastrtps_*')

Termination = namedtuple('Termination', 'returncode elapsed killed')
Termination.__doc__ = """How a process ended: exit code (-N for signal N), seconds, hard-killed."""

Received = namedtuple('Received', 'time msg')
Received.__doc__ = """A message and its receive time (time.monotonic(), seconds)."""

TEARDOWN_TIMEOUT = 10.0  # [s] for one node's destruction or one context's shutdown
STACK_DUMP_WAIT = 2.0  # [s] from SIGABRT to SIGKILL of a node process that did not stop


class TeardownTimeoutError(TimeoutError):
    """A teardown call did not return in time; it was abandoned, still running."""


def within(seconds, what, function, *args):
    """Return ``function(*args)``, run in a daemon thread, if it returns within ``seconds``.

    Raises ``TeardownTimeoutError`` naming ``what`` otherwise; the call is abandoned (its thread
    goes on, and whatever it holds is leaked for the rest of the session).  An exception of
    the call is raised here.
    """
    outcome = {}

    def run():
        try:
            outcome['value'] = function(*args)
        except BaseException as error:  # noqa: B036 -- handed to the caller
            outcome['error'] = error

    thread = threading.Thread(target=run, name=f'teardown: {what}', daemon=True)
    thread.start()
    thread.join(seconds)
    if thread.is_alive():
        raise TeardownTimeoutError(f'{what} did not return within {seconds} s; abandoned')
    if 'error' in outcome:
        raise outcome['error']
    return outcome.get('value')


class NodeProcess(ChildProcess):
    """``python -m module args`` in its own process group, with stdout and stderr in files.

    The child gets this process's environment (so the session's ROS_DOMAIN_ID and discovery
    range) with the test folder on its PYTHONPATH (so ``support.<feed>`` runs) and Python's
    fault handler on, updated with ``env``, and is killed when this process dies.  Use it as a
    context manager, or call ``terminate`` and ``kill``; every instance is also killed by
    ``kill_all`` at the end of the session.
    """

    _started = []
    _names = itertools.count()

    def __init__(self, module, *args, log_dir, env=None, name=None):
        self.name = name or f'{module.rsplit(".", 1)[-1]}-{next(self._names)}'
        super().__init__(
            module, args, Path(log_dir) / f'{self.name}.stdout',
            Path(log_dir) / f'{self.name}.stderr',
            {**os.environ, 'PYTHONUNBUFFERED': '1', 'PYTHONFAULTHANDLER': '1',
             'PYTHONPATH': python_path(TEST_DIR), **(env or {})}, signal.SIGKILL)

    def start(self):
        """Start the process; returns self."""
        super().start()
        NodeProcess._started.append(self)
        return self

    def terminate(self, sig=signal.SIGINT, timeout=10.0):
        """Send ``sig`` to the process group and wait; force it after ``timeout`` s.

        Forced, it gets SIGABRT first, on which Python's fault handler writes the stack of
        every thread to its stderr (what it hung in), then SIGKILL ``STACK_DUMP_WAIT`` later.

        Returns
        -------
        Termination
            Exit code (-N when ended by signal N), seconds from the signal to the end, and
            whether it had to be forced.
        """
        start = time.monotonic()
        if self.process.poll() is not None:
            return Termination(self.process.returncode, 0.0, False)
        late = []
        self.stop([(sig, timeout), (signal.SIGABRT, STACK_DUMP_WAIT)],
                  on_timeout=lambda *step: late.append(step))
        return Termination(self.process.returncode, time.monotonic() - start, bool(late))

    def output(self):
        """Command, exit code, stdout and stderr as text, for a failing test's report."""
        status = 'running' if self.process.poll() is None else f'exit {self.process.returncode}'
        return (f'$ {" ".join([self.module, *self.args])}  ({status})\n'
                f'--- stdout ---\n{self.stdout_path.read_text(errors="replace")}'
                f'--- stderr ---\n{self.stderr_path.read_text(errors="replace")}')

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc_info):
        self.terminate()

    @classmethod
    def kill_all(cls):
        """Kill every process started in this session that still runs."""
        for node_process in cls._started:
            if node_process.process.poll() is None:
                node_process.kill()


def shm_files():
    """Fast DDS shared-memory segments, port files and semaphores in /dev/shm."""
    return {path for pattern in SHM_PATTERNS for path in SHM_DIR.glob(pattern)}


def shm_files_in_use():
    """/dev/shm files that a live process has open or mapped."""
    in_use = set()
    for proc in Path('/proc').iterdir():
        if not proc.name.isdigit():
            continue
        try:
            for fd in (proc / 'fd').iterdir():
                target = os.readlink(fd)
                if target.startswith('/dev/shm/'):
                    in_use.add(Path(target.removesuffix(' (deleted)')))
            with open(proc / 'maps') as maps:
                for line in maps:
                    path = line.split(maxsplit=5)[5:]
                    if path and path[0].startswith('/dev/shm/'):
                        in_use.add(Path(path[0].strip()))
        except (FileNotFoundError, ProcessLookupError, PermissionError):
            continue
    return in_use


def shm_family(path):
    """Name shared by a Fast DDS segment, its ``_el`` lock file and its ``sem.*_mutex``."""
    return path.name.removeprefix('sem.').removesuffix('_mutex').removesuffix('_el')


def remove_orphaned_shm(candidates):
    """Delete those ``candidates`` (Fast DDS /dev/shm files) that no live process uses.

    Pass only files that appeared while this session ran. A segment, its lock file and its
    semaphore go together, and only when no live process has any of them open or mapped
    (Fast DDS opens the semaphore only while it locks it): they belonged to processes that
    are gone (Fast DDS leaves them behind when a process is killed).

    Returns
    -------
    set of Path
        The files removed.
    """
    families_in_use = {shm_family(path) for path in shm_files_in_use()}
    removed = set()
    for path in candidates:
        if shm_family(path) in families_in_use:
            continue
        try:
            path.unlink()
            removed.add(path)
        except FileNotFoundError:
            pass
    return removed


class RatePublisher:
    """Publish ``make_msg(index)`` on a timer of the test node until ``stop``."""

    def __init__(self, node, topic, msg_type, rate_hz, make_msg, qos):
        self.count = 0
        self._make_msg = make_msg
        self._node = node
        self.publisher = node.create_publisher(msg_type, topic, qos)
        self._timer = node.create_timer(1.0 / rate_hz, self._publish)

    def _publish(self):
        self.publisher.publish(self._make_msg(self.count))
        self.count += 1

    def stop(self):
        """Stop publishing (the publisher stays until the node ends)."""
        self._timer.cancel()

    def __enter__(self):
        return self

    def __exit__(self, *exc_info):
        self.stop()


class TestNode:
    """An rclpy node in its own context, spun on an EventsExecutor in a background thread.

    Parameters
    ----------
    name : str
        Node name.
    domain_id : int or None
        ROS domain id; None takes ROS_DOMAIN_ID from the environment.
    """

    __test__ = False  # not a pytest test class
    SPIN_PERIOD = 0.05  # [s] spin_once timeout, so the thread sees a stop request quickly

    def __init__(self, name='test_node', domain_id=None):
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node(name, context=self.context)
        self.executor = EventsExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._spin_error = None
        self._thread = threading.Thread(target=self._spin, name=f'spin {name}', daemon=True)
        self._thread.start()

    def _spin(self):
        try:
            while not self._stop.is_set() and self.context.ok():
                self.executor.spin_once(timeout_sec=self.SPIN_PERIOD)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        except Exception as error:  # re-raised in the test thread by close()
            self._spin_error = error

    def close(self, timeout=5.0):
        """Stop spinning, then destroy the node and shut the context down."""
        self._stop.set()
        self._thread.join(timeout)
        if self._thread.is_alive():
            raise RuntimeError(f'the spin thread of {self.node.get_name()} did not stop '
                               f'within {timeout} s')
        name = self.node.get_name()
        within(timeout, f'the executor shutdown of {name}', self.executor.shutdown, timeout)
        within(TEARDOWN_TIMEOUT, f'destroy_node() of {name}', self.node.destroy_node)
        within(TEARDOWN_TIMEOUT, f'the context shutdown of {name}', self.context.try_shutdown)
        if self._spin_error is not None:
            raise RuntimeError('a callback of the test node raised') from self._spin_error

    def __enter__(self):
        return self

    def __exit__(self, *exc_info):
        self.close()

    def _wait(self, what, condition, timeout):
        wait_for(what, condition, timeout, period=0.01, seen=lambda: (
            f'topics seen on domain {self.context.get_domain_id()}: '
            f'{sorted(name for name, _ in self.node.get_topic_names_and_types())}'))

    def wait_for_publishers(self, topic, count=1, timeout=10.0):
        """Wait until at least ``count`` publishers of ``topic`` are discovered; return them."""
        self._wait(f'{count} publisher(s) of {topic}',
                   lambda: self.node.count_publishers(topic) >= count, timeout)
        return self.node.count_publishers(topic)

    def wait_for_subscribers(self, topic, count=1, timeout=10.0):
        """Wait until at least ``count`` subscribers of ``topic`` are discovered; return them."""
        self._wait(f'{count} subscriber(s) of {topic}',
                   lambda: self.node.count_subscribers(topic) >= count, timeout)
        return self.node.count_subscribers(topic)

    def collect(self, topic, msg_type, count=None, duration=None, timeout=10.0, qos=10):
        """Subscribe to ``topic`` and return what arrives, as a list of ``Received``.

        Collection starts once the subscription has matched a publisher and stops after
        ``count`` messages or ``duration`` seconds, whichever is given. Raises TimeoutError
        when no publisher matches within ``timeout`` seconds or ``count`` messages do not
        arrive within ``timeout`` seconds of the match.
        """
        if (count is None) == (duration is None):
            raise ValueError('collect() needs exactly one of count= and duration=')
        received = []
        enough = threading.Event()

        def on_message(msg):
            if not enough.is_set():
                received.append(Received(time.monotonic(), msg))
                if count is not None and len(received) >= count:
                    enough.set()

        subscription = self.node.create_subscription(msg_type, topic, on_message, qos)
        try:
            self._wait(f'a publisher matching the subscription to {topic}',
                       lambda: subscription.get_publisher_count() > 0, timeout)
            if count is not None:
                if not enough.wait(timeout):
                    raise TimeoutError(f'received {len(received)} of {count} messages on '
                                       f'{topic} within {timeout} s')
            else:
                enough.wait(duration)
                enough.set()
        finally:
            self.node.destroy_subscription(subscription)
        return received[:count] if count is not None else received

    def publish_at_rate(self, topic, msg_type, rate_hz, make_msg, qos=10):
        """Publish ``make_msg(index)`` at ``rate_hz`` [Hz] from the spin thread.

        Returns a ``RatePublisher``; ``stop()`` it (or use it as a context manager).
        """
        return RatePublisher(self.node, topic, msg_type, rate_hz, make_msg, qos)


class ParameterNodes:
    """Make nodes with parameter overrides in a context of their own; destroy them in time.

    ``make(**overrides)`` (or calling the object) returns a new node.  The nodes have no
    services, no rosout and no type description service: tests of declaration and validation
    call ``declare`` and ``set_parameters`` on them directly, and every entity less is one
    less to destroy (a ``destroy_service`` that never returned once hung a whole run).
    """

    def __init__(self, name):
        self.name = name
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.nodes = []

    def make(self, **overrides):
        """Return a new node with ``overrides`` as its start-up parameter values."""
        node = Node(self.name, context=self.context, start_parameter_services=False,
                    enable_rosout=False, parameter_overrides=[
                        Parameter('start_type_description_service', value=False),
                        *(Parameter(key, value=value) for key, value in overrides.items())])
        self.nodes.append(node)
        return node

    __call__ = make

    def destroy_nodes(self):
        """Destroy every node made so far, each within ``TEARDOWN_TIMEOUT``."""
        while self.nodes:
            node = self.nodes.pop()
            within(TEARDOWN_TIMEOUT, f'destroy_node() of {self.name}', node.destroy_node)

    def close(self):
        """Destroy the nodes, then shut the context down, each within its deadline."""
        self.destroy_nodes()
        within(TEARDOWN_TIMEOUT, f'the context shutdown of {self.name}',
               self.context.try_shutdown)


@contextmanager
def parameter_nodes(name):
    """Yield a ``ParameterNodes``; at the end every node is destroyed and the context shut.

    Call it to make a node: ``make(**overrides)``.  For tests of parameter declaration and
    validation without a separate process.
    """
    nodes = ParameterNodes(name)
    try:
        yield nodes
    finally:
        nodes.close()
