"""Run many independent evaluations in parallel: on this machine's CPUs or on a Dask cluster.

A study (a benchmark over rigs, a generation of a tuner, the residuals of an identification)
is a list of arguments and one function of each.  :func:`evaluate` returns the function's
results in the order of the arguments, whoever computed them and whenever they came back, so
a study with a fixed seed gives the same numbers on one worker, on several local worker
processes and on a cluster:

- ``jobs=1`` (and no scheduler): in this process, one after the other, without Dask;
- ``jobs=N`` or ``None`` (all CPUs): an embedded ``distributed.LocalCluster`` of N worker
  processes with one thread each (the simulations hold the GIL in Python loops);
- ``scheduler='tcp://host:8786'``: an existing cluster, started for instance with
  ``dask scheduler`` on one host and ``dask worker tcp://host:8786 --nthreads 1`` on each
  worker host (every worker needs this package installed, the same version).

A tuner asks a generation, evaluates it here, and tells the results in order; an
:class:`Engine` keeps its cluster between generations.  The function and its arguments must
be picklable: a module-level function of plain data.

Progress: ``progress=True`` writes a line with the counts and the elapsed time to stderr as
results arrive; a callable is called as ``progress(done, total)`` instead.

    python -m benchmarks identification --jobs 2
    python -m benchmarks identification --scheduler tcp://10.0.0.5:8786
"""

import logging
import os
import sys
import time as wall_clock


def add_arguments(parser):
    """Add ``--jobs`` and ``--scheduler`` to an argparse parser (the tools share them)."""
    parser.add_argument('--jobs', type=int, default=None,
                        help='worker processes of the embedded local cluster (default: one '
                             'per CPU; 1 runs in this process without Dask)')
    parser.add_argument('--scheduler', default=None, metavar='ADDRESS',
                        help='run on an existing Dask cluster, e.g. tcp://host:8786, instead '
                             'of a local one')


def default_jobs():
    """Return the CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _quiet_worker_shutdown():
    """On a worker of the embedded cluster: log only critical errors from now on."""
    logging.getLogger('distributed.worker').setLevel(logging.CRITICAL)


class ProgressLine:
    """Write ``label: done/total, elapsed, extra`` over one line of a stream (stderr)."""

    def __init__(self, label='', stream=None):
        self._label = f'{label}: ' if label else ''
        self._stream = sys.stderr if stream is None else stream
        self._started = wall_clock.monotonic()
        self.extra = ''

    def __call__(self, done, total):
        """Show ``done`` of ``total``; the last call ends the line."""
        elapsed = wall_clock.monotonic() - self._started
        width = 20
        filled = width * done // total if total else width
        extra = f', {self.extra}' if self.extra else ''
        self._stream.write(f'\r{self._label}[{"#" * filled}{"." * (width - filled)}] '
                           f'{done}/{total}, {elapsed:.0f} s{extra}')
        if done >= total:
            self._stream.write('\n')
        self._stream.flush()


def _reporter(progress, label):
    """Return the ``(done, total)`` callable for a ``progress`` argument, or None."""
    if progress is None or progress is False:
        return None
    if progress is True:
        return ProgressLine(label)
    if callable(progress):
        return progress
    raise ValueError(f'progress must be True, False, None or a callable (done, total), got '
                     f'{progress!r}')


class Engine:
    """A place to evaluate functions: this process, a local cluster or a remote one.

    Use as a context manager; the local cluster starts on entry and stops on exit.

    Parameters
    ----------
    jobs : int, optional
        Worker processes of the local cluster (default: :func:`default_jobs`); 1 evaluates in
        this process.  Ignored with ``scheduler``.
    scheduler : str, optional
        Address of an existing Dask scheduler.
    """

    def __init__(self, jobs=None, scheduler=None):
        if jobs is not None and (isinstance(jobs, bool) or not isinstance(jobs, int)
                                 or jobs < 1):
            raise ValueError(f'jobs must be a whole number of worker processes >= 1, got '
                             f'{jobs!r}')
        self.jobs = default_jobs() if jobs is None else jobs
        self.scheduler = scheduler
        self._cluster = None
        self._client = None

    @property
    def in_process(self):
        """True when evaluations run in this process, without Dask."""
        return self.scheduler is None and self.jobs == 1

    def __enter__(self):
        if self.in_process:
            return self
        from distributed import Client, LocalCluster
        if self.scheduler is None:
            # The scheduler's HTTP server on a free port: studies side by side never collide.
            self._cluster = LocalCluster(n_workers=self.jobs, threads_per_worker=1,
                                         processes=True, dashboard_address=':0',
                                         silence_logs=logging.ERROR)
            self._client = Client(self._cluster)
        else:
            self._client = Client(self.scheduler)
        return self

    def __exit__(self, exc_type, *exc_info):
        if self._cluster is not None and exc_type is None:
            # Every result is in: a worker's heartbeat that meets the closing scheduler is no
            # failure, and its traceback would read as one (dask/distributed#7105).
            self._client.run(_quiet_worker_shutdown)
        if self._client is not None:
            self._client.close()
        if self._cluster is not None:
            self._cluster.close()
        self._client = self._cluster = None

    def describe(self):
        """Return where the evaluations run, for a report line."""
        if self.in_process:
            return '1 worker (in process)'
        if self.scheduler is None:
            return f'local cluster of {self.jobs} worker processes'
        return f'cluster at {self.scheduler}'

    def map(self, function, arguments, progress=None, label=''):
        """Return ``[function(a) for a in arguments]``, evaluated in parallel, in order.

        Parameters
        ----------
        function : callable
            A picklable function of one argument.
        arguments : iterable
            One item per evaluation.
        progress : bool or callable, optional
            See the module notes.
        label : str
            Shown before the counts of the default progress line.

        Raises
        ------
        Exception
            The first error an evaluation raised, after the others have been cancelled.
        """
        arguments = list(arguments)
        report = _reporter(progress, label)
        total = len(arguments)
        if self.in_process or not arguments:
            results = []
            for argument in arguments:
                results.append(function(argument))
                if report:
                    report(len(results), total)
            return results
        if self._client is None:
            raise RuntimeError('Engine.map needs the engine entered: `with Engine(...) as '
                               'engine: engine.map(...)`')
        from distributed import as_completed
        futures = self._client.map(function, arguments, pure=False)
        try:
            for done, future in enumerate(as_completed(futures), start=1):
                if future.status == 'error':
                    future.result()  # raises the evaluation's error here
                if report:
                    report(done, total)
            return self._client.gather(futures)
        finally:
            self._client.cancel(futures)


def evaluate(function, arguments, *, jobs=None, scheduler=None, progress=None, label=''):
    """Return ``[function(a) for a in arguments]``, in parallel on an engine, in order.

    One call, one engine: a local cluster starts and stops around the evaluations (a few
    seconds); a study of many generations keeps one :class:`Engine` open instead.

    Parameters
    ----------
    function : callable
        A picklable function of one argument.
    arguments : iterable
    jobs : int, optional
        Local worker processes (default: all CPUs; 1: in this process, without Dask).
    scheduler : str, optional
        Address of an existing Dask scheduler.
    progress : bool or callable, optional
        True for a progress line on stderr, or ``progress(done, total)``.
    label : str
        Name shown on the progress line.
    """
    arguments = list(arguments)
    if scheduler is None and jobs is None:
        jobs = max(1, min(default_jobs(), len(arguments)))
    with Engine(jobs, scheduler) as engine:
        return engine.map(function, arguments, progress, label)


def spawn_seeds(seed, count):
    """Return ``count`` independent integer seeds derived from ``seed`` (numpy SeedSequence).

    A study gives each evaluation its own seed from one master seed, so what an evaluation
    draws does not depend on which worker runs it or in which order.
    """
    import numpy as np
    return [int(child.generate_state(1)[0]) for child in
            np.random.SeedSequence(seed).spawn(count)]

