"""Real-time scheduling of a node's loop, where the system allows it.

As ros2_control's realtime_tools does it: the node's process can be put on the ``SCHED_FIFO``
scheduler at a priority, the thread that spins its executor (the process's main thread, which
runs the loop's timer and subscriptions) pinned to one CPU, and the process's memory locked
against page faults (``mlockall``).  SCHED_FIFO goes to every thread of the process, the
middleware's too: a sample reaches the loop through the DDS threads that take it from the
transport, so a loop thread on SCHED_FIFO behind DDS threads on the normal scheduler still
waits for the recorder's share of the CPU (measured: docs/benchmarks/history.md, "How it got
there").  Threads made later inherit the scheduler.  Each step is tried on its own; what the
system does not permit (no ``CAP_SYS_NICE``, an ``rtprio`` limit of 0, a CPU that is not there)
is said in one line, and the node runs on without it.  SCHED_FIFO is refused on a process that
has a single CPU: there a loop on SCHED_FIFO starves the threads that deliver its samples
(measured: docs/benchmarks/history.md, "On a machine that cannot hold the rate").

Parameters, read-only, in each node's section: ``realtime.priority`` (1-99, 0 = the normal
scheduler, the default), ``realtime.cpu`` (-1 = any) and ``realtime.lock_memory``.
"""

import ctypes
import os
from typing import NamedTuple

from hydro_backstepping.nodes.ros_parameters import ParameterSpec

# mlockall(2) flags: the pages mapped now and those mapped later.
MCL_CURRENT, MCL_FUTURE = 1, 2

REALTIME_SPECS = (
    ParameterSpec('realtime.priority', 0, '', (0, 99),
                  'SCHED_FIFO priority of every thread of the node; 0: the normal scheduler.',
                  read_only=True),
    ParameterSpec('realtime.cpu', -1, '', (-1, 1023),
                  'CPU the loop thread is pinned to; -1 leaves it to the scheduler.',
                  read_only=True),
    ParameterSpec('realtime.lock_memory', False, '', None,
                  'Lock the process memory in RAM (mlockall), so the loop takes no page fault.',
                  read_only=True),
)


class RealtimeSettings(NamedTuple):
    """What :func:`apply_realtime` asks of the system."""

    priority: int = 0  # SCHED_FIFO priority, 0: the normal scheduler
    cpu: int = -1  # CPU to pin the calling thread to, -1: any
    lock_memory: bool = False

    @classmethod
    def from_values(cls, values):
        """Build from declared parameter values, ``{'realtime.priority': ..., ...}``."""
        return cls(values['realtime.priority'], values['realtime.cpu'],
                   values['realtime.lock_memory'])


def apply_realtime(settings):
    """Apply ``settings`` to the process (the CPU: to the calling thread); return what happened.

    Returns
    -------
    (list of str, list of str)
        What was applied, and what was asked but not permitted (with the reason and what to
        do), one phrase each; both empty when nothing was asked.
    """
    applied, refused = [], []
    cpus = len(os.sched_getaffinity(0))
    if settings.priority > 0 and cpus < 2:
        refused.append(f'SCHED_FIFO priority {settings.priority} (not with {cpus} CPU: the loop '
                       f'would starve the threads that deliver its samples; give the process '
                       f'a second CPU)')
    elif settings.priority > 0:
        try:
            _every_thread_on_sched_fifo(settings.priority)
            applied.append(f'SCHED_FIFO priority {settings.priority}')
        except OSError as error:
            refused.append(f'SCHED_FIFO priority {settings.priority} ({error.strerror}: give '
                           f'the user an rtprio limit or CAP_SYS_NICE)')
    if settings.cpu >= 0:
        try:
            os.sched_setaffinity(0, {settings.cpu})
            applied.append(f'pinned to CPU {settings.cpu}')
        except OSError as error:
            refused.append(f'CPU {settings.cpu} ({error.strerror}: this machine has CPUs '
                           f'{sorted(os.sched_getaffinity(0))})')
    if settings.lock_memory:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
            applied.append('memory locked')
        else:
            refused.append(f'memory lock ({os.strerror(ctypes.get_errno())}: raise the '
                           f'memlock limit, ulimit -l)')
    return applied, refused


def _every_thread_on_sched_fifo(priority):
    """Put every thread of the process on SCHED_FIFO at ``priority``."""
    for thread in map(int, os.listdir('/proc/self/task')):
        try:
            os.sched_setscheduler(thread, os.SCHED_FIFO, os.sched_param(priority))
        except ProcessLookupError:  # the thread ended meanwhile
            pass


def report_realtime(logger, settings):
    """Apply ``settings`` and log the outcome: one info line, one warning line at most."""
    applied, refused = apply_realtime(settings)
    if applied:
        logger.info('real-time: ' + ', '.join(applied))
    if refused:
        logger.warning('real-time not permitted, running without: ' + '; '.join(refused))
