"""Run the benchmarks: ``python -m benchmarks NAME [options]``, ``NAME --help`` for its options.

``all`` runs every benchmark with its default files; ``--quick`` and ``--markdown`` are passed on
to each (``--markdown`` writes ``docs/benchmarks/<name>.md``, see :mod:`benchmarks.report`).
"""

import sys

from benchmarks import (
    envelope,
    lockstep,
    realtime,
    recorder_throughput,
    resume_after_loss,
    robustness,
    simulator_speed,
    soak,
    tracking,
)

BENCHMARKS = {
    'tracking': tracking.main,  # offline: the laws against each other, cases and rates
    'robustness': robustness.main,  # offline: every law on plants the model gets wrong
    'envelope': envelope.main,  # offline: every law on rigs drawn from the declared envelope
    'speed': simulator_speed.main,  # offline: simulator real-time factor and its profile
    'realtime': realtime.main,  # over DDS: the control loop at 1 and 2 kHz, bag completeness
    'lockstep': lockstep.main,  # over DDS: simulated time's speed, the offline twin
    'recorder': recorder_throughput.main,  # over DDS: the recorder at full rate
    'resume': resume_after_loss.main,  # offline: resuming after a sensor loss
    'soak': soak.main,  # over DDS: a 10 minute trial, memory and timing over time
}
USAGE = f'usage: python -m benchmarks {{{",".join([*BENCHMARKS, "all"])}}} [options]'


def main(argv=None):
    """Dispatch to the benchmark named by the first argument."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] not in (*BENCHMARKS, 'all'):
        sys.exit(f'{USAGE}\nname a benchmark first; `python -m benchmarks tracking --help` '
                 'lists its options')
    name, options = argv[0], argv[1:]
    if name != 'all':
        BENCHMARKS[name](options)
        return
    unknown = set(options) - {'--quick', '--markdown'}
    if unknown:
        sys.exit(f'`all` takes only --quick and --markdown (each benchmark writes its default '
                 f'files), not {" ".join(sorted(unknown))}; run them one by one to choose more')
    for run in BENCHMARKS.values():
        run([option for option in ('--quick', '--markdown') if option in options])


if __name__ == '__main__':
    main()
