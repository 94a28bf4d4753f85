"""Lockstep trials over DDS: how fast simulated time runs, and that the twin still agrees.

Each case runs a full trial (``hydro_backstepping.tools.trial --time-mode lockstep``: recorder,
plant and controller as separate processes) on the default configuration with the named
sensor and control rates, and reads its report: the real-time factor (simulated seconds per
wall second), the offline twin's largest differences, the CPU share of each process and the
messages recorded.  A lockstep trial's result does not depend on the machine; its speed does,
and this measures it.

Run ``python -m benchmarks lockstep [--quick] [--duration S] [--output FILE] [--markdown [FILE]]``.
"""

from pathlib import Path
import tempfile

from benchmarks.realtime import run_trial
from benchmarks.report import command_line, print_table

CASES = ((1000.0, 1000.0), (2000.0, 2000.0), (1000.0, 500.0))  # (sensor, control) [Hz]


def measure(options):
    """Run the cases and print one table; return the report."""
    cases, duration = (CASES[:1], 2.0) if options.quick else (CASES, options.duration)
    rows, results = [], []
    with tempfile.TemporaryDirectory() as folder:
        for sensor_rate, control_rate in cases:
            print(f'lockstep trial, sensors {sensor_rate:g} Hz, control {control_rate:g} Hz, '
                  f'{duration:g} s ...', flush=True)
            report, cpu = run_trial(sensor_rate, duration, Path(folder), time_mode='lockstep',
                                    control_rate=control_rate)
            twin = report['offline_twin']
            results.append({'sensor_rate': sensor_rate, 'control_rate': control_rate,
                            'real_time_factor': report['real_time_factor'],
                            'offline_twin': twin, 'cpu_percent': cpu,
                            'messages': report['messages'], 'tracking': report['tracking']})
            factor = report['real_time_factor']
            rows.append([f'{sensor_rate:g}', f'{control_rate:g}',
                         'n/a' if factor is None else f'{factor:.2f}', twin['steps'],
                         f'{twin["max_force_difference"]:.3g}',
                         f'{twin["max_error_difference"]:.3g}',
                         ' '.join(f'{name} {share:g}' for name, share in cpu.items()),
                         f'{report["tracking"]["rms_settled"] * 1e6:.2f}'])
    print_table(f'Lockstep trials over DDS, {duration:g} s simulated per case',
                ['sensor Hz', 'control Hz', 'real-time factor', 'steps', 'twin max dF N',
                 'twin max de m', 'CPU % of a core', 'settled RMS um'], rows)
    return {'benchmark': 'lockstep', 'quick': options.quick, 'duration': duration,
            'cases': results}


def _options(parser):
    parser.add_argument('--duration', type=float, default=20.0,
                        help='simulated seconds per case (default 20)')


def main(argv=None):
    """Command line: ``python -m benchmarks lockstep [--quick] ...``."""
    return command_line('lockstep', __doc__, measure, argv,
                        quick='2 s at 1 kHz, for the smoke test', options=_options)


if __name__ == '__main__':
    main()
