"""The rclpy executors a node can spin in (``--executor``), and what a node's loop needs of them.

``events`` (rclpy.experimental.EventsExecutor, the default) dispatches from a C++ event queue;
``single-threaded`` is rclpy's SingleThreadedExecutor, which waits on a wait set rebuilt in
Python for every callback.  The real-time benchmark runs the loop under each, side by side.
"""

import gc
import time

from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor

from hydro_backstepping.nodes.realtime import report_realtime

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
