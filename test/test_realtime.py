"""Real-time scheduling settings: applied where permitted, one clear reason where not.

Each case runs in a child process: a test process on SCHED_FIFO would starve the rest of the
suite.
"""

import json
import os
import subprocess
import sys

from support.paths import REPO, python_path

PROBE = """
import json, os, sys, threading
from hydro_backstepping.nodes.realtime import RealtimeSettings, apply_realtime
settings, cpus = json.loads(sys.argv[1])
if cpus:
    os.sched_setaffinity(0, cpus)
done = threading.Event()
middleware = threading.Thread(target=done.wait)  # as a DDS thread, made before
middleware.start()
applied, refused = apply_realtime(RealtimeSettings(*settings))
print(json.dumps({"applied": applied, "refused": refused,
                  "scheduler": os.sched_getscheduler(0),
                  "other_thread_scheduler": os.sched_getscheduler(middleware.native_id),
                  "cpus": sorted(os.sched_getaffinity(0))}))
done.set()
"""


def apply_in_child(priority, cpu, lock_memory, cpus=None):
    """Apply the settings in a child process (limited to ``cpus`` first); return its outcome."""
    result = subprocess.run([sys.executable, '-c', PROBE,
                             json.dumps([[priority, cpu, lock_memory], cpus])],
                            capture_output=True, text=True, timeout=60,
                            env=dict(os.environ, PYTHONPATH=python_path(REPO)))
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


def test_nothing_asked_changes_nothing():
    outcome = apply_in_child(0, -1, False)
    assert outcome['applied'] == [] and outcome['refused'] == []


def test_a_cpu_the_machine_lacks_is_refused_with_the_cpus_it_has():
    outcome = apply_in_child(0, 1023, False)
    assert outcome['applied'] == []
    (reason,) = outcome['refused']
    assert reason.startswith('CPU 1023 (') and 'this machine has CPUs' in reason


def test_sched_fifo_is_applied_or_refused_with_what_to_do():
    outcome = apply_in_child(10, 0, False)
    assert 'pinned to CPU 0' in outcome['applied'] and outcome['cpus'] == [0]
    if 'SCHED_FIFO priority 10' in outcome['applied']:
        assert outcome['scheduler'] == outcome['other_thread_scheduler'] == os.SCHED_FIFO
        assert len(os.sched_getaffinity(0)) > 1
    else:
        (reason,) = outcome['refused']
        assert reason.startswith('SCHED_FIFO priority 10 (')
        assert 'rtprio' in reason or 'give the process a second CPU' in reason


def test_sched_fifo_is_refused_on_a_single_cpu():
    outcome = apply_in_child(10, -1, False, cpus=[0])
    assert outcome['applied'] == []
    assert outcome['scheduler'] == outcome['other_thread_scheduler'] == os.SCHED_OTHER
    (reason,) = outcome['refused']
    assert 'starve the threads that deliver its samples' in reason
