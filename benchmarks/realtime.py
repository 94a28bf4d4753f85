"""The real-time loop over DDS: trials at 1 and 2 kHz under each executor, timing, CPU, bags.

    PYTHONPATH=. python -m benchmarks realtime [--rates 1000 2000] [--duration 60]
        [--executors events single-threaded] [--realtime PRIORITY] [--quick] [--markdown [FILE]]

Each rate and executor runs a full trial (``hydro_backstepping.tools.trial``: recorder, plant and
controller as separate processes over DDS, both nodes spinning in that rclpy executor) with the
plant's sensor rate and the control rate both set to the rate, and reads the trial's report:
achieved control rate, missed periods (longer than 1.5 periods), period jitter,
sensor-to-command latency and step compute time (p50/p99/max), CPU per process, and per topic
the messages recorded and the plant ticks missing on a sensor topic that the others recorded.
``--realtime PRIORITY`` runs every case again with both loops on SCHED_FIFO at that priority.
A case whose trial fails is reported as failed, with the trial's logs kept in
``benchmarks/results/failed/<case>/``; a trial that ran to its end but whose bag lacks samples
(a loaded machine, in wall mode) is reported with its numbers and what it lost.

The floor: at each rate and on each scheduler, a bare rclpy plant, controller and recorder with
the package's traffic and nothing else (:mod:`benchmarks.bare_pair`) run as long as a case; the
CPU per period of the plant, the controller and the recorder (their CPU share over the run
divided by the periods each achieved) is set beside the bare one's, and the loop's missed
periods and latency beside the bare loop's, what the machine lets three rclpy processes reach.
The cases run one after the other in one invocation, so their numbers compare.
"""

import itertools
import json
import math
from pathlib import Path
import re
import shutil
import subprocess
import sys
import tempfile
import time

import yaml

from benchmarks.bare_pair import ROLES
from benchmarks.report import RESULTS, command_line, print_table
from hydro_backstepping.nodes.executors import DEFAULT_EXECUTOR, EXECUTORS
from hydro_backstepping.tools.report import samples_lost
from hydro_backstepping.tools.share import config_file
from hydro_backstepping.tools.trial import EXIT_LOST

FAILED_LOGS = RESULTS / 'failed'  # the node logs of each trial that failed
CPU_LINE = re.compile(r'CPU during the run: (.*)')


def run_trial(rate, duration, folder, executor=DEFAULT_EXECUTOR, time_mode='wall',
              control_rate=None, realtime=None):
    """Run one trial at sensor ``rate`` [Hz]; return its report and each process's CPU share.

    ``control_rate`` [Hz] defaults to ``rate``; ``time_mode`` is the trial's; ``realtime`` a
    SCHED_FIFO priority for both loops, or None.
    """
    control_rate = rate if control_rate is None else control_rate
    document = yaml.safe_load(config_file().read_text())
    document['/**']['ros__parameters'].update(sensor_rate=float(rate),
                                              control_rate=float(control_rate))
    name = f'{rate:g}-{control_rate:g}-{executor}-{time_mode}-{realtime or 0}'
    params = folder / f'params-{name}.yaml'
    params.write_text(yaml.safe_dump(document, sort_keys=False))
    output = folder / f'trial-{name}'
    started = time.monotonic()
    finished = subprocess.run(
        [sys.executable, '-m', 'hydro_backstepping.tools.trial', '--duration', str(duration),
         '--params-file', str(params), '--output', str(output), '--executor', executor,
         '--time-mode', time_mode, '--no-plots',
         *(('--realtime', str(realtime)) if realtime else ())],
        capture_output=True, text=True, timeout=20 * duration + 300.0)
    # A wall trial on a loaded machine may run to its end and lose samples: a result, not a
    # failure. Lockstep loses nothing, or it failed.
    if finished.returncode not in ((0, EXIT_LOST) if time_mode == 'wall' else (0,)):
        # The trial's own line comes first on its stderr; the log it quotes follows.
        reason = (finished.stderr.strip().splitlines() or ['no message'])[0]
        kept = FAILED_LOGS / name
        shutil.rmtree(kept, ignore_errors=True)
        if (output / 'logs').is_dir():
            shutil.copytree(output / 'logs', kept)
        raise RuntimeError(f'trial at {rate:g} Hz, {executor} executor, failed: {reason}; '
                           f'its logs are in {kept}\n{finished.stdout}\n{finished.stderr}')
    print(f'  {time.monotonic() - started:.0f} s', flush=True)
    cpu = {}
    match = CPU_LINE.search(finished.stdout)
    if match:
        for part in match.group(1).split(', '):
            name, share = part.split(' ', 1)
            cpu[name] = float(share.split(' ')[0])
    return json.loads((output / 'report.json').read_text()), cpu


def bare_roles(rate, duration, realtime=None, control_every=None):
    """Run the bare roles at ``rate`` [Hz] for ``duration`` s; return each one's JSON result.

    ``realtime`` is a trial's SCHED_FIFO priority; ``control_every`` runs the lockstep
    handshake with that many sensor ticks per control tick instead of the wall-clock timer.
    """
    lockstep = () if control_every is None else ('--lockstep', '--control-every',
                                                 str(control_every))
    processes = [subprocess.Popen(
        [sys.executable, '-m', 'benchmarks.bare_pair', '--role', role, '--rate', str(rate),
         '--duration', str(duration), '--realtime', str(realtime or 0), *lockstep],
        stdout=subprocess.PIPE, text=True) for role in ROLES]
    results = {}
    for process in processes:
        output, _ = process.communicate(timeout=duration + 120.0)
        result = json.loads(output.strip().splitlines()[-1])
        results[result['role']] = result
    return results


def bare_floor(rate, duration, realtime=None):
    """Run the bare roles at ``rate`` [Hz] for ``duration`` s, ``realtime`` as a trial's.

    Returns
    -------
    (dict, dict)
        CPU per period [s] of each role, and the bare loop's timing (``loop_timing``'s keys
        but the step time).
    """
    results = bare_roles(rate, duration, realtime)
    return ({role: result['cpu_seconds'] / max(1, result['periods'])
             for role, result in results.items()}, results['controller']['timing'])


def scheduler_name(realtime):
    """How the tables name the scheduler of a SCHED_FIFO priority, or None."""
    return f'SCHED_FIFO {realtime}' if realtime else 'normal'


def cpu_per_period(cpu, report, rate):
    """CPU per period [s] of the plant, the controller and the recorder, each at its rate.

    The plant's rate is its simulated time over the wall time of the trial (the sensor
    ``rate`` [Hz] when its diagnostics lack them), and the recorder's too; the controller's is
    the report's control rate.
    """
    plant = report['plant']
    simulated = plant.get('simulated_time [s]', {}).get('during_trial')
    wall = plant.get('wall_time [s]', {}).get('during_trial')
    plant_rate = rate * simulated / wall if simulated and wall else rate
    achieved = report['timing']['rate']
    return {'plant': cpu.get('plant', math.nan) / 100.0 / plant_rate,
            'recorder': cpu.get('recorder', math.nan) / 100.0 / plant_rate,
            'controller': cpu.get('controller', math.nan) / 100.0 / achieved
            if achieved else math.nan}


def loop_counts(report):
    """Return the holds, coasts and restarts of the controller during the trial."""
    controller = report['controller']
    return {name: int(controller.get(name, {}).get('during_trial') or 0)
            for name in ('holds', 'coasts', 'restarts')}


def measure(options):
    """Run the floor and the trials, print the timing, CPU and message tables; return them."""
    rates, duration = ([1000.0], 3.0) if options.quick else (options.rates, options.duration)
    priorities = [None] + ([options.realtime] if options.realtime else [])
    timing_rows, message_rows, cpu_rows, floor_rows, results = [], [], [], [], []
    floors = {}  # (rate, priority): the bare roles' CPU per period, the bare loop's timing
    with tempfile.TemporaryDirectory() as folder:
        for rate, realtime in itertools.product(rates, priorities):
            print(f'bare rclpy nodes at {rate:g} Hz, {scheduler_name(realtime)} scheduler, for '
                  f'{duration:g} s ...', flush=True)
            _, timing = floors[rate, realtime] = bare_floor(rate, duration, realtime)
            floor_rows.append([f'{rate:g}', scheduler_name(realtime), f'{timing["rate"]:.1f}',
                               timing['missed_periods'], f'{timing["jitter"] * 1e6:.0f}',
                               '/'.join(f'{timing["sensor_latency"][q] * 1e6:.0f}'
                                        for q in ('p50', 'p99', 'max'))])
        for rate, executor, realtime in itertools.product(rates, options.executors,
                                                          priorities):
            scheduler = scheduler_name(realtime)
            floor, floor_timing = floors[rate, realtime]
            print(f'trial at {rate:g} Hz, {executor} executor, {scheduler} scheduler, for '
                  f'{duration:g} s ...', flush=True)
            case = {'rate': rate, 'executor': executor, 'realtime_priority': realtime or 0}
            try:
                report, cpu = run_trial(rate, duration, Path(folder), executor,
                                        realtime=realtime)
            except RuntimeError as failure:
                print(failure, flush=True)
                results.append(dict(case, failed=str(failure).splitlines()[0]))
                timing_rows.append([f'{rate:g}', executor, scheduler, 'trial failed']
                                   + [''] * 8)
                continue
            timing = report['timing']
            lost = samples_lost(report)
            if lost:
                print(f'  the bag lacks samples: {lost}', flush=True)
            per_period = cpu_per_period(cpu, report, rate)
            counts = loop_counts(report)
            results.append(dict(case, timing=timing, cpu_percent=cpu, loop_counts=counts,
                                cpu_per_period_s=per_period, floor_per_period_s=floor,
                                floor_timing=floor_timing, samples_lost=lost,
                                messages=report['messages'], tracking=report['tracking']))
            timing_rows.append([
                f'{rate:g}', executor, scheduler, f'{timing["rate"]:.1f}',
                timing['missed_periods'], f'{timing["jitter"] * 1e6:.0f}',
                '/'.join(f'{timing["sensor_latency"][q] * 1e6:.0f}'
                         for q in ('p50', 'p99', 'max')),
                '/'.join(f'{timing["compute_time"][q] * 1e6:.0f}' for q in ('p50', 'p99')),
                ' '.join(f'{name} {share:g}' for name, share in cpu.items()),
                '/'.join(str(counts[name]) for name in ('holds', 'coasts', 'restarts')),
                f'{report["tracking"]["rms_settled"] * 1e6:.0f}',
                f'{report["tracking"]["max"] * 1e3:.2f}'])
            cpu_rows.append([f'{rate:g}', executor, scheduler] + [
                f'{1e6 * per_period[role]:.0f} / {1e6 * floor[role]:.0f} / '
                f'{1e6 * (per_period[role] - floor[role]):.0f}'
                for role in ROLES])
            for topic, counts in report['messages'].items():
                message_rows.append([f'{rate:g}', executor, scheduler, topic, counts['count'],
                                     counts.get('unmatched_stamps', '')])
    print_table(f'Control loop over DDS, {duration:g} s per case',
                ['rate Hz', 'executor', 'scheduler', 'achieved Hz', 'missed', 'jitter us',
                 'latency p50/p99/max us', 'step p50/p99 us', 'CPU % of a core',
                 'holds/coasts/restarts', 'settled RMS um', 'max |e| mm'], timing_rows)
    print_table(f'The bare rclpy loop (the floor: no physics, no law, no bag), {duration:g} s '
                f'per case', ['rate Hz', 'scheduler', 'achieved Hz', 'missed', 'jitter us',
                              'latency p50/p99/max us'], floor_rows)
    print_table('CPU per period: the package / the bare rclpy nodes / above that floor [us]',
                ['rate Hz', 'executor', 'scheduler', *ROLES], cpu_rows)
    print_table('Messages recorded per topic',
                ['rate Hz', 'executor', 'scheduler', 'topic', 'recorded', 'ticks missing'],
                message_rows)
    return {'benchmark': 'realtime', 'quick': options.quick, 'duration': duration,
            'floors': [{'rate': rate, 'realtime_priority': realtime or 0,
                        'cpu_per_period_s': floor, 'timing': timing}
                       for (rate, realtime), (floor, timing) in floors.items()],
            'cases': results}


def _options(parser):
    parser.add_argument('--rates', type=float, nargs='+', default=[1000.0, 2000.0],
                        help='control and sensor rates [Hz] (default 1000 2000)')
    parser.add_argument('--duration', type=float, default=60.0,
                        help='seconds of control per rate (default 60)')
    parser.add_argument('--executors', nargs='+', choices=EXECUTORS, default=list(EXECUTORS),
                        help='rclpy executors of both nodes, each run at every rate '
                             '(default: all)')
    parser.add_argument('--realtime', type=int, metavar='PRIORITY',
                        help='also run every case with both loops on SCHED_FIFO at PRIORITY')


def main(argv=None):
    """Command line: ``python -m benchmarks realtime [--quick] ...``."""
    return command_line('realtime', __doc__, measure, argv,
                        quick='3 s at 1 kHz per executor, for the smoke test',
                        options=_options)


if __name__ == '__main__':
    main()
