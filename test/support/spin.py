"""The spin loop of the helper processes the tests start (``python -m support.<name>``)."""

import signal
import threading

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.signals import SignalHandlerOptions


def spin_until_signalled(make_node):
    """Spin the node ``make_node()`` builds until SIGINT or SIGTERM, then shut rclpy down."""
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    try:
        executor = EventsExecutor()
        executor.add_node(make_node())
        while rclpy.ok() and not stop.is_set():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        rclpy.try_shutdown()
