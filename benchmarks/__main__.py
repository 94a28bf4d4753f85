"""Run the benchmarks: ``python -m benchmarks tracking|speed|all [options]``.

``all`` runs both with their default outputs and passes ``--quick`` and ``--jobs`` on.
"""

import sys

from benchmarks import simulator_speed, tracking

USAGE = 'usage: python -m benchmarks {tracking,speed,all} [--quick] [options]'


def main(argv=None):
    """Dispatch to the benchmark named by the first argument."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] not in ('tracking', 'speed', 'all'):
        sys.exit(f'{USAGE}\nname a benchmark first; `python -m benchmarks tracking --help` '
                 'lists its options')
    name, options = argv[0], argv[1:]
    if name == 'tracking':
        tracking.main(options)
    elif name == 'speed':
        simulator_speed.main(options)
    else:
        if any(option.startswith('--output') for option in options):
            sys.exit('`all` writes each benchmark to its default output; run `tracking` and '
                     '`speed` one by one to choose the paths')
        simulator_speed.main(['--quick'] if '--quick' in options else [])
        tracking.main(options)


if __name__ == '__main__':
    main()
