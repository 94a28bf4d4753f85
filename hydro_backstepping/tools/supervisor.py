"""Child processes that a trial or a test supervises: they never outlive their supervisor.

:class:`ChildProcess` runs ``python -m module args`` in a process group of its own (a signal
reaches the node and anything it started), with stdin closed and its output in files, and
arms the Linux parent-death signal in the child before it runs: when the supervisor dies, even
by SIGKILL, the child gets the signal.  It is stopped by a sequence of signals, each with a
deadline, and SIGKILL when the last deadline passes.
"""

from contextlib import nullcontext
import ctypes
import os
import signal
import subprocess
import sys

PR_SET_PDEATHSIG = 1  # prctl(2) option: the signal the calling process gets when its parent dies
KILL_WAIT = 10.0  # [s] for a process group to end after SIGKILL
_libc = ctypes.CDLL(None, use_errno=True)


def die_with_parent(death_signal):
    """Return a ``preexec_fn`` that gives the child ``death_signal`` when this process dies.

    The child ends at once if this process died before the signal was armed.
    """
    parent_pid = os.getpid()

    def arm():
        _libc.prctl(PR_SET_PDEATHSIG, death_signal)
        if os.getppid() != parent_pid:
            os._exit(1)
    return arm


class ChildProcess:
    """``python -m module args`` in its own process group, stdout and stderr in files.

    Parameters
    ----------
    module : str
        The module to run.
    args : sequence
        Its arguments (``str`` of each).
    stdout_path : pathlib.Path
        Where its stdout goes.
    stderr_path : pathlib.Path, optional
        Where its stderr goes (default: with stdout).
    env : dict, optional
        Its environment (default: this process's).
    death_signal : signal.Signals
        What it gets when this process dies.
    """

    def __init__(self, module, args, stdout_path, stderr_path=None, env=None,
                 death_signal=signal.SIGTERM):
        self.module = module
        self.args = [str(arg) for arg in args]
        self.stdout_path, self.stderr_path = stdout_path, stderr_path
        self.env = env
        self.death_signal = death_signal
        self.process = None

    def start(self):
        """Start the process; return self."""
        with open(self.stdout_path, 'wb') as stdout, \
                (nullcontext(subprocess.STDOUT) if self.stderr_path is None
                 else open(self.stderr_path, 'wb')) as stderr:
            self.process = subprocess.Popen(
                [sys.executable, '-m', self.module, *self.args], env=self.env,
                stdin=subprocess.DEVNULL, stdout=stdout, stderr=stderr, start_new_session=True,
                preexec_fn=die_with_parent(self.death_signal))
        return self

    @property
    def pid(self):
        """Process id (also the process group id)."""
        return self.process.pid

    def poll(self):
        """Exit code, or None while it runs."""
        return self.process.poll()

    def running(self):
        """Whether the process has not ended yet."""
        return self.process.poll() is None

    def stop(self, steps, on_timeout=None):
        """Send each ``(signal, timeout)`` of ``steps`` to the group until the process ends.

        After each signal the process has ``timeout`` [s] to end; ``on_timeout(signal,
        timeout)`` is called when it did not.  A process that outlives every step is killed.

        Returns
        -------
        bool
            Whether it had to be killed.
        """
        for sig, timeout in steps:
            if not self.running():
                break
            self.signal_group(sig)
            try:
                self.process.wait(timeout)
            except subprocess.TimeoutExpired:
                if on_timeout is not None:
                    on_timeout(sig, timeout)
        if not self.running():
            return False
        self.kill()
        return True

    def kill(self):
        """SIGKILL the process group and reap the process."""
        self.signal_group(signal.SIGKILL)
        self.process.wait(KILL_WAIT)

    def signal_group(self, sig):
        """Send ``sig`` to the process group (nothing if it has ended)."""
        try:
            os.killpg(self.process.pid, sig)
        except ProcessLookupError:
            pass
