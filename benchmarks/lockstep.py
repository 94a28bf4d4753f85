"""Lockstep trials over DDS: how fast simulated time runs, and that the twin still agrees.

Each case runs a full trial (``hydro_backstepping.tools.trial --time-mode lockstep``: recorder,
plant and controller as separate processes) on the default configuration with the named
sensor and control rates, and reads its report: the real-time factor (simulated seconds per
wall second), the offline twin's largest differences, the CPU share of each process and the
messages recorded.  A lockstep trial's result does not depend on the machine; its speed does,
and this measures it.

The floor: in the same run, just before and just after each case's trial, the bare lockstep
handshake of the same three processes and messages (:mod:`benchmarks.bare_pair` ``--lockstep``:
five samples and ``/clock`` out, the stamped and the plain command and the status back, a bare
recorder taking them, all as bytes as the nodes send them; no physics, no law, no bag) runs
for ``--floor-duration`` s; the table sets the package's sensor ticks per second (its real-time
factor times the sensor rate) beside the bare handshake's before and after, and the package's
share of their mean.  On a machine whose load changes the two floors differ, and say by how
much.

Run ``python -m benchmarks lockstep [--quick] [--duration S] [--floor-duration S]
[--output FILE] [--markdown [FILE]]``.
"""

from pathlib import Path
import tempfile

from benchmarks.realtime import bare_roles, run_trial
from benchmarks.report import command_line, print_table

CASES = ((1000.0, 1000.0), (2000.0, 2000.0), (1000.0, 500.0))  # (sensor, control) [Hz]


def bare_handshake(sensor_rate, control_every, duration):
    """Run the bare lockstep handshake for ``duration`` s; its ticks per second and CPU."""
    print(f'bare lockstep handshake, sensors {sensor_rate:g} Hz, every {control_every} '
          f'tick(s) answered, {duration:g} s ...', flush=True)
    results = bare_roles(sensor_rate, duration, control_every=control_every)
    plant = results['plant']
    return {'ticks_per_second': plant['periods'] / plant['seconds'],
            'cpu_percent': {role: 100.0 * result['cpu_seconds'] / result['seconds']
                            for role, result in results.items()}}


def measure(options):
    """Run the floor and the trial of each case; print the tables; return the report."""
    cases, duration, floor_duration = ((CASES[:1], 2.0, 3.0) if options.quick
                                       else (CASES, options.duration, options.floor_duration))
    rows, floor_rows, results = [], [], []
    with tempfile.TemporaryDirectory() as folder:
        for sensor_rate, control_rate in cases:
            control_every = round(sensor_rate / control_rate)
            before = bare_handshake(sensor_rate, control_every, floor_duration)
            print(f'lockstep trial, sensors {sensor_rate:g} Hz, control {control_rate:g} Hz, '
                  f'{duration:g} s ...', flush=True)
            report, cpu = run_trial(sensor_rate, duration, Path(folder), time_mode='lockstep',
                                    control_rate=control_rate)
            after = bare_handshake(sensor_rate, control_every, floor_duration)
            floors = [before['ticks_per_second'], after['ticks_per_second']]
            floor = sum(floors) / 2.0
            twin = report['offline_twin']
            factor = report['real_time_factor']
            ticks = None if factor is None else factor * sensor_rate  # [ticks/s]
            results.append({'sensor_rate': sensor_rate, 'control_rate': control_rate,
                            'real_time_factor': factor, 'ticks_per_second': ticks,
                            'floor_before': before, 'floor_after': after,
                            'offline_twin': twin, 'cpu_percent': cpu,
                            'messages': report['messages'], 'tracking': report['tracking']})
            floor_rows.append([f'{sensor_rate:g}', f'{control_rate:g}',
                               ' / '.join(f'{value:.0f}' for value in floors),
                               'n/a' if ticks is None else f'{ticks:.0f}',
                               'n/a' if ticks is None else f'{100.0 * ticks / floor:.0f}',
                               ' '.join(f'{role} {share:.0f}' for role, share
                                        in before['cpu_percent'].items())])
            rows.append([f'{sensor_rate:g}', f'{control_rate:g}',
                         'n/a' if factor is None else f'{factor:.2f}', twin['steps'],
                         f'{twin["max_force_difference"]:.3g}',
                         f'{twin["max_error_difference"]:.3g}',
                         ' '.join(f'{name} {share:g}' for name, share in cpu.items()),
                         f'{report["tracking"]["rms_settled"] * 1e6:.2f}'])
    print_table(f'Lockstep trials over DDS, {duration:g} s simulated per case',
                ['sensor Hz', 'control Hz', 'real-time factor', 'steps', 'twin max dF N',
                 'twin max de m', 'CPU % of a core', 'settled RMS um'], rows)
    print_table(f'Sensor ticks per second: the package against the bare lockstep handshake '
                f'(the floor, {floor_duration:g} s each)',
                ['sensor Hz', 'control Hz', 'bare ticks/s before / after', 'package ticks/s',
                 '% of floor', 'bare CPU % of a core (before)'], floor_rows)
    return {'benchmark': 'lockstep', 'quick': options.quick, 'duration': duration,
            'floor_duration': floor_duration, 'cases': results}


def _options(parser):
    parser.add_argument('--duration', type=float, default=20.0,
                        help='simulated seconds per case (default 20)')
    parser.add_argument('--floor-duration', type=float, default=10.0,
                        help='wall seconds of each bare handshake (default 10)')


def main(argv=None):
    """Command line: ``python -m benchmarks lockstep [--quick] ...``."""
    return command_line('lockstep', __doc__, measure, argv,
                        quick='2 s at 1 kHz, 3 s floors, for the smoke test', options=_options)


if __name__ == '__main__':
    main()
