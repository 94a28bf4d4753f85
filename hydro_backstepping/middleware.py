"""Middleware defaults for the processes the package's tools start on one machine.

Discovery stays on this host (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``), and Fast DDS, the
Jazzy default, carries the data over UDPv4 loopback instead of its shared-memory transport
(``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``).  Over shared memory, a participant killed by SIGKILL
(or a crash) leaves its listening ports behind with a dead listener, and a process that opens
such a port checks its health for up to ``healthy_check_timeout_ms`` (1 s by default) before
it gives up on it.  With three CPU hogs beside a trial, 4 of 10 SIGKILLs of the controller
stalled the plant's tick for 1, 1, 2 and 3 s, whole multiples of that timeout, and the plant's
watchdog reached the topics that late; over UDPv4, 0 of 20 (longest tick 0.14 s), at the same
loop rate and CPU share.  Both are defaults: a variable already set is kept.
"""

import os

LOCAL_MIDDLEWARE = {
    'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
    'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4',
}


def use_local_middleware(environ=os.environ):
    """Set each variable of ``LOCAL_MIDDLEWARE`` that ``environ`` does not set already."""
    for name, value in LOCAL_MIDDLEWARE.items():
        environ.setdefault(name, value)
