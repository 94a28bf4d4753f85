"""Output of the benchmarks: the command line, tables on the console, JSON and a markdown page.

Every benchmark's ``main`` is :func:`command_line`: the options all of them take (``--quick``,
``--output FILE`` for the JSON, ``--markdown [FILE]`` for the page), then the benchmark's own,
then its measurement. What the measurement prints with :func:`print_table` and
:func:`print_note` also goes into the markdown page, under the command, the date, the machine
(CPU model, cores, memory, load), the software (Python, rclpy, numpy, scipy, numba) and the git
commit it ran on: ``--markdown`` alone writes ``docs/benchmarks/<name>.md``, the page the
documentation links.
"""

import argparse
from datetime import datetime, timezone
from importlib import metadata
import json
import math
import os
from pathlib import Path
import platform
import shlex
import subprocess
import sys

REPO = Path(__file__).resolve().parents[1]
RESULTS = Path(__file__).resolve().parent / 'results'  # JSON, git-ignored
PAGES = REPO / 'docs' / 'benchmarks'  # markdown, part of the documentation

_recorded = None  # the blocks of the benchmark that runs, for its markdown page
# The distributions the results depend on, as requirements.txt names them.
PACKAGES = ('ros-jazzy-rclpy', 'numpy', 'scipy', 'numba')


def print_table(title, header, rows):
    """Print ``rows`` (lists of strings) under ``header`` in left-aligned columns."""
    widths = [max(len(str(row[column])) for row in [header, *rows])
              for column in range(len(header))]
    line = '  '.join('-' * width for width in widths)
    print(f'\n{title}')
    for row in [header, None, *rows]:
        print(line if row is None else '  '.join(
            str(cell).ljust(width) for cell, width in zip(row, widths, strict=True)).rstrip())
    if _recorded is not None:
        _recorded.append(('table', title, header, rows))


def print_note(text):
    """Print a result line that is not a table (a summary, a tuned gain)."""
    print(text)
    if _recorded is not None:
        _recorded.append(('note', text))


def _finite_or_none(value):
    """Replace nan and infinities (not valid JSON) by None, recursively."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {key: _finite_or_none(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite_or_none(item) for item in value]
    return value


def write_json(report, output):
    """Write ``report`` to the file ``output`` (folders created), nan as null."""
    output = Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    output.write_text(json.dumps(_finite_or_none(report), indent=2) + '\n')
    print(f'wrote {output}')


def machine():
    """Return what the results depend on: CPU, cores, memory, Python, packages, system, load."""
    cpu = platform.processor() or platform.machine()
    memory = None
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                cpu = line.split(':', 1)[1].strip()
                break
        for line in Path('/proc/meminfo').read_text().splitlines():
            if line.startswith('MemTotal:'):
                memory = int(line.split()[1]) * 1024
                break
    except OSError:
        pass
    return {'cpu': cpu, 'cores': os.cpu_count(), 'usable_cores': len(os.sched_getaffinity(0)),
            'memory_bytes': memory, 'python': platform.python_version(),
            'packages': {name: _version(name) for name in PACKAGES},
            'system': platform.platform(), 'load_average': os.getloadavg()}


def _version(distribution):
    try:
        return metadata.version(distribution)
    except metadata.PackageNotFoundError:
        return None


def git_commit():
    """Return the short commit the benchmark runs on (with ``+changes`` if the tree differs)."""
    def git(*arguments):
        return subprocess.run(['git', '-C', str(REPO), *arguments], capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
    try:
        commit = git('rev-parse', '--short', 'HEAD')
        changed = git('status', '--porcelain', '--untracked-files=no')
    except (OSError, subprocess.SubprocessError):
        return None
    return commit + (' +changes' if changed else '')


def _shown(path):
    """Return ``path`` relative to the repository where it lies inside it."""
    path = Path(path).resolve()
    return path.relative_to(REPO) if path.is_relative_to(REPO) else path


def _cell(value):
    return str(value).replace('|', '\\|')


def markdown(name, description, run, blocks):
    """Return the markdown page of one run: what ran where, then the tables and notes."""
    computer = run['machine']
    memory = computer['memory_bytes']
    lines = [f'# Benchmark `{name}`', '', description, '',
             '| | |', '|---|---|',
             f'| command | `{run["command"]}` |',
             f'| date | {run["date"]} |',
             f'| machine | {_cell(computer["cpu"])}, {computer["cores"]} cores '
             f'({computer["usable_cores"]} usable)'
             + (f', {memory / 2 ** 30:.0f} GiB' if memory else '') + ' |',
             f'| software | Python {computer["python"]}, '
             + ', '.join(f'{name} {version}' for name, version in computer['packages'].items()
                         if version)
             + f'; {_cell(computer["system"])} |',
             '| load average at the start | '
             + ' / '.join(f'{load:.2f}' for load in computer['load_average']) + ' |',
             f'| commit | {run["commit"] or "unknown"} |',
             f'| JSON | `{run["json"]}` |', '',
             'Written by the benchmark itself (`--markdown`); the measured past is in '
             '[history.md](history.md).', '']
    for block in blocks:
        if block[0] == 'note':
            lines += [block[1], '']
            continue
        _, title, header, rows = block
        lines += [f'**{title}**', '', '| ' + ' | '.join(map(_cell, header)) + ' |',
                  '|' + '---|' * len(header),
                  *('| ' + ' | '.join(map(_cell, row)) + ' |' for row in rows), '']
    return '\n'.join(lines).rstrip('\n') + '\n'


def command_line(name, doc, measure, argv=None, *, quick, options=None):
    """Run the benchmark ``name`` from its command line; return its report.

    Parameters
    ----------
    name : str
        What ``python -m benchmarks`` calls it; it names the default files.
    doc : str
        The module's docstring: its first line is the description.
    measure : callable
        ``measure(arguments) -> dict``: runs the benchmark on the parsed arguments, prints
        its tables (:func:`print_table`, :func:`print_note`) and returns the JSON report.
    argv : list of str, optional
        The arguments after the name (default ``sys.argv[1:]``).
    quick : str
        What ``--quick`` runs (the smoke tests run it).
    options : callable, optional
        ``options(parser)`` adds the benchmark's own options.
    """
    global _recorded
    argv = sys.argv[1:] if argv is None else [str(argument) for argument in argv]
    description = doc.strip().splitlines()[0]
    parser = argparse.ArgumentParser(prog=f'python -m benchmarks {name}',
                                     description=description)
    parser.add_argument('--quick', action='store_true', help=quick)
    parser.add_argument('--output', type=Path, default=RESULTS / f'{name}.json',
                        help='JSON file to write (default %(default)s)')
    parser.add_argument('--markdown', type=Path, nargs='?', const=PAGES / f'{name}.md',
                        metavar='FILE', help='also write the results as a markdown page; '
                                             f'FILE defaults to {PAGES / name}.md')
    if options is not None:
        options(parser)
    arguments = parser.parse_args(argv)
    run = {'command': shlex.join(['python', '-m', 'benchmarks', name, *argv]),
           'date': datetime.now(timezone.utc).strftime('%Y-%m-%d %H:%M UTC'),
           'machine': machine(), 'commit': git_commit()}
    _recorded = []
    try:
        report = measure(arguments)
        blocks = _recorded
    finally:
        _recorded = None
    write_json({**report, 'run': run}, arguments.output)
    if arguments.markdown is not None:
        page = markdown(name, description, {**run, 'json': _shown(arguments.output)}, blocks)
        arguments.markdown.parent.mkdir(parents=True, exist_ok=True)
        arguments.markdown.write_text(page)
        print(f'wrote {_shown(arguments.markdown)}')
    return report
