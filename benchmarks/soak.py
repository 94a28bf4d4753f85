"""Soak: one long trial at 1 kHz; rate, latency and tracking over time, memory at start and end.

    PYTHONPATH=. python -m benchmarks soak [--duration 600] [--window 60] [--quick]
        [--markdown [FILE]]

Runs ``hydro_backstepping.tools.trial`` on the default configuration (recorder, plant and
controller as separate processes over DDS) and samples the resident memory (VmRSS) of each of its
processes every ``--sample-period`` seconds while the loop runs.  Afterwards it reads the bag
once, writes the trial's report from it and prints, per window of ``--window`` seconds of
``controller/status``, the achieved control rate, missed periods, sensor-to-command latency
p50/p99/max, step time p99 and the RMS tracking error, so a slow drift in any of them shows;
then each process's RSS at the start and the end of the loop.  ``--quick`` (10 s, 2.5 s
windows) is the smoke test's.
"""

from pathlib import Path
import re
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

from benchmarks.report import command_line, print_note, print_table
from hydro_backstepping.tools import analysis
from hydro_backstepping.tools.report import read_bag, report_record, summary_lines

STARTED = re.compile(r'started (\w+) \(pid (\d+)\)')
PROGRESS = re.compile(r'^\s*\d+\.\d s  \|e\|')  # the trial's once-a-second line


def resident_memory(pid):
    """VmRSS of a process [bytes], or None once it has gone."""
    try:
        status = Path(f'/proc/{pid}/status').read_text()
    except FileNotFoundError:
        return None
    kilobytes = re.search(r'^VmRSS:\s+(\d+) kB', status, re.MULTILINE)
    return int(kilobytes.group(1)) * 1024 if kilobytes else None


class TrialWatch:
    """Echo a running trial's output and sample its processes' memory while the loop runs."""

    def __init__(self, process, sample_period):
        self.pids = {}
        self.samples = []  # (seconds since the loop started, {name: bytes})
        self._loop_started = None
        self._ended = threading.Event()
        self._process = process
        self._sample_period = sample_period
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self._process.stdout:
            print(line, end='', flush=True)
            started = STARTED.search(line)
            if started:
                self.pids[started.group(1)] = int(started.group(2))
            elif self._loop_started is None and PROGRESS.match(line):
                self._loop_started = time.monotonic()
                self._sample()
            elif line.startswith('CPU during the run'):
                self._sample()
                self._ended.set()
        self._ended.set()

    def _sample(self):
        self.samples.append((time.monotonic() - self._loop_started,
                             {name: resident_memory(pid) for name, pid in self.pids.items()}))

    def wait(self, timeout):
        """Sample every period until the loop ends; then wait for the trial to exit."""
        deadline = time.monotonic() + timeout
        while not self._ended.wait(self._sample_period):
            if self._loop_started is not None:
                self._sample()
            if time.monotonic() > deadline:
                self._process.kill()
                raise RuntimeError(f'the trial did not end within {timeout:g} s')
        self._reader.join()
        return self._process.wait()


def windows(record, width, control_period):
    """Return the timing and tracking of the loop per window of ``width`` seconds.

    ``control_period`` [s] is the configured one, which late periods are counted against.
    """
    status, elapsed = record.status, record.time
    rows = []
    for start in np.arange(0.0, elapsed[-1] - 0.5 * width, width):
        inside = (elapsed >= start) & (elapsed < start + width)
        if np.count_nonzero(inside) < 2:
            continue
        timing = analysis.loop_timing(status['period'][inside], status['compute_time'][inside],
                                      status['sensor_latency'][inside], control_period)
        error = status['tracking_error'][inside]
        rows.append({'start': float(start), 'steps': int(np.count_nonzero(inside)),
                     'timing': timing, 'rms_error': float(np.sqrt(np.mean(error ** 2)))})
    return rows


def measure(options):
    """Run the soak trial, print the windows and the memory table; return the report."""
    duration, width, sample_period = ((10.0, 2.5, 1.0) if options.quick else
                                      (options.duration, options.window, options.sample_period))
    with tempfile.TemporaryDirectory() as folder:
        trial = Path(folder) / 'trial'
        print(f'soak trial: {duration:g} s at 1 kHz ...', flush=True)
        # The report is written here, from the one reading of the bag the windows need too.
        process = subprocess.Popen(
            [sys.executable, '-m', 'hydro_backstepping.tools.trial', '--duration', str(duration),
             '--output', str(trial), '--no-report', '--time-mode', 'wall'], stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True)
        watch = TrialWatch(process, sample_period)
        returncode = watch.wait(duration + 600.0)
        if returncode != 0 or len(watch.samples) < 2:
            sys.exit(f'the soak trial failed (exit {returncode}); its output is above')
        print('reading the bag ...', flush=True)
        record = read_bag(trial / 'bag')
        report = report_record(record, trial / 'bag', trial)
    print_note('\n'.join(summary_lines(report)))
    rows = windows(record, width, report['timing']['nominal_period'])
    (_, first), (_, last) = watch.samples[0], watch.samples[-1]
    memory = {name: {'start': first.get(name), 'end': last.get(name)} for name in watch.pids}
    print_table(f'Control loop over {duration:g} s, by window of {width:g} s',
                ['from s', 'achieved Hz', 'missed', 'latency p50/p99/max us', 'step p99 us',
                 'RMS error um'],
                [[f'{row["start"]:g}', f'{row["timing"]["rate"]:.1f}',
                  row['timing']['missed_periods'],
                  '/'.join(f'{row["timing"]["sensor_latency"][q] * 1e6:.0f}'
                           for q in ('p50', 'p99', 'max')),
                  f'{row["timing"]["compute_time"]["p99"] * 1e6:.0f}',
                  f'{row["rms_error"] * 1e6:.0f}'] for row in rows])
    print_table(f'Resident memory (VmRSS) at the start and the end of the loop, '
                f'{watch.samples[-1][0]:.0f} s apart',
                ['process', 'start MB', 'end MB', 'growth MB'],
                [[name, f'{values["start"] / 1e6:.1f}', f'{values["end"] / 1e6:.1f}',
                  f'{(values["end"] - values["start"]) / 1e6:+.1f}']
                 for name, values in memory.items()
                 if values['start'] is not None and values['end'] is not None])
    return {'benchmark': 'soak', 'quick': options.quick, 'duration': duration,
            'window': width, 'windows': rows, 'memory_bytes': memory,
            'memory_samples': [{'time': t, 'bytes': values} for t, values in watch.samples]}


def _options(parser):
    parser.add_argument('--duration', type=float, default=600.0,
                        help='seconds of control (default 600)')
    parser.add_argument('--window', type=float, default=60.0,
                        help='seconds per reported window (default 60)')
    parser.add_argument('--sample-period', type=float, default=10.0,
                        help='seconds between memory samples (default 10)')


def main(argv=None):
    """Command line: ``python -m benchmarks soak [--quick] ...``."""
    return command_line('soak', __doc__, measure, argv,
                        quick='10 s in 2.5 s windows', options=_options)


if __name__ == '__main__':
    main()
