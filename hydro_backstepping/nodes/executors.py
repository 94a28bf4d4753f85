"""The rclpy executors a node can spin in (``--executor``), and what a node's loop needs of them.

``events`` (rclpy.experimental.EventsExecutor, the default) dispatches from a C++ event queue;
``single-threaded`` is rclpy's SingleThreadedExecutor, which waits on a wait set rebuilt in
Python for every callback.  The real-time benchmark runs the loop under each, side by side.

Every process of the package spins the same way (:func:`run_node`, or :func:`ros_context` and
:func:`spin_until` for a loop of its own): SIGINT and SIGTERM only set a flag that the loop
checks, so the callback in progress completes and the node sends its last messages and is
destroyed before the context shuts down (rclpy's own handlers would shut it down first).
"""

from contextlib import contextmanager
import gc
import io
import signal
import sys
import threading
import time

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from hydro_backstepping.nodes.realtime import report_realtime
from hydro_backstepping.nodes.ros_parameters import InvalidParameterError, startup_failure

EXECUTORS = {'events': EventsExecutor, 'single-threaded': SingleThreadedExecutor}
DEFAULT_EXECUTOR = 'events'


def add_executor_argument(parser):
    """Add ``--executor {events,single-threaded}`` to an argparse parser."""
    parser.add_argument('--executor', choices=EXECUTORS, default=DEFAULT_EXECUTOR,
                        help=f'rclpy executor to spin in (default {DEFAULT_EXECUTOR})')


def loop_executor(name, node):
    """Return a new executor of kind ``name`` spinning ``node``, the loop ready to run.

    ``gc.freeze()`` moves every object that exists at the end of a node's start-up (numba,
    numpy and rclpy make a large heap) out of the cyclic garbage collector's generations, so
    the collections during the loop traverse only what the loop itself allocates.  The
    node's ``realtime`` settings (:mod:`~hydro_backstepping.nodes.realtime`) are applied to
    the calling thread, the one that is to spin.
    """
    gc.freeze()
    report_realtime(node.get_logger(), node.realtime)
    return plain_executor(node, name)


def plain_executor(node, name=DEFAULT_EXECUTOR):
    """Return a new executor of kind ``name`` spinning ``node``."""
    executor = EXECUTORS[name]()
    executor.add_node(node)
    return executor


FINAL_ACK_WAIT = 3.0  # [s] a lockstep node at its end, for a lagging recorder to catch up


def wait_for_acks(publishers, timeout=FINAL_ACK_WAIT):
    """Wait until the subscribers acknowledged what ``publishers`` sent; ``timeout`` [s] in all.

    A subscriber that died without unmatching (SIGKILL) never acknowledges: the wait then
    takes the whole ``timeout``.
    """
    deadline = time.monotonic() + timeout
    for publisher in publishers:
        publisher.wait_for_all_acked(Duration(seconds=max(0.0, deadline - time.monotonic())))


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
EXIT_INTERRUPTED = 130  # 128 + SIGINT
SPIN_TIMEOUT = 0.1  # [s] one spin, between two checks of the stop flag


@contextmanager
def ros_context(args=None, signals=STOP_SIGNALS):
    """Initialise rclpy with a handler of its own for ``signals``; shut it down on exit.

    Parameters
    ----------
    args : list of str, optional
        The command line, ROS arguments included (``--ros-args ...``).
    signals : tuple of signal.Signals
        The signals that end the spin: they set the flag the ``with`` block receives.

    Yields
    ------
    threading.Event
        Set once one of ``signals`` arrived.
    """
    stop = threading.Event()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    for signal_number in signals:
        signal.signal(signal_number, lambda *_: stop.set())
    try:
        yield stop
    finally:
        rclpy.try_shutdown()


def spin_until(executor, stop, until=None):
    """Spin ``executor`` until ``stop`` is set, ``until()`` holds or the context shuts down.

    Each spin runs the executor's callbacks for SPIN_TIMEOUT before the checks, not one
    callback: the executor's own loop takes each event, not a Python call per event.  Its
    future never completes, and is new each time (a spin adds a callback to it).
    """
    try:
        while rclpy.ok() and not stop.is_set() and (until is None or not until()):
            executor.spin_until_future_complete(Future(), timeout_sec=SPIN_TIMEOUT)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass


def run_node(node_name, make_node, args=None, make_executor=plain_executor, final=None,
             signals=STOP_SIGNALS):
    """Spin the node ``make_node()`` builds until a stop signal; return the exit code.

    Parameters
    ----------
    node_name : str
        Names the node in the message of a start-up failure.
    make_node : callable
        Builds the node once rclpy is initialised; an InvalidParameterError it raises ends
        the process with one line on stderr and exit code 2 (:func:`startup_failure`).
    args : list of str, optional
        The command line, ROS arguments included.
    make_executor : callable
        ``make_executor(node)`` returns the executor spinning the node.
    final : callable, optional
        ``final(node, executor)`` runs after the spin, before the node is destroyed (the
        context may have shut down already: ``rclpy.ok()`` says).
    signals : tuple of signal.Signals
        The signals that end the spin.

    Returns
    -------
    int
        0; 2 after a start-up failure; 130 when a SIGINT came before rclpy's handlers were
        set, or the context was shut down from outside while the node was being built (a
        launch that ends while the node starts): without a traceback.
    """
    # Redirected to a file or a pipe (a trial, ros2 launch), each line goes out when written.
    if isinstance(sys.stdout, io.TextIOWrapper):
        sys.stdout.reconfigure(line_buffering=True)
    try:
        with ros_context(args, signals) as stop:
            try:
                node = make_node()
            except InvalidParameterError as error:
                return startup_failure(node_name, error)
            executor = make_executor(node)
            try:
                spin_until(executor, stop)
            finally:
                if final is not None:
                    final(node, executor)
                node.destroy_node()
    except (KeyboardInterrupt, ExternalShutdownException):
        return EXIT_INTERRUPTED
    return 0
