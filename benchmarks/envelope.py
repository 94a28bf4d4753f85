"""Every law on rigs drawn from the declared envelope, on its model defaults, against PID.

Run ``python -m benchmarks envelope [--rigs N] [--seed S] [--quick] [--laws L,...] [--jobs N]
[--scheduler ADDRESS] [--output F.json] [--markdown [FILE]]``.

The rigs are :func:`hydro_backstepping.sim.envelope.draw_rigs`'s: bore, rod, stroke, mass,
supply and control rate drawn from ``ENVELOPE``, a valve sized to the cylinder, transducers
ranged to the supply, a reference drawn from the rig's true capability and a plant that departs
from the model in one of ``DEVIATIONS``.  Each law runs on the defaults its model gives
(``for_model``); nothing is tuned per rig.  Ratios are a law's RMS error over that of PID with
the model's feedforward on the same rig.  Each summary is given over every rig and over the rigs
whose control rate the law is declared for (``Rig.within_rates``): a loop lost outside those
is one the start-up check warned of.  The row ``default`` is the law each rig runs when its
parameters name none (``default_law``), which is always within its rates.  ``--laws`` runs
those laws alone, with the baseline and the laws a rig may default to.
"""

import argparse
import statistics

from benchmarks.report import command_line, print_note, print_table
from hydro_backstepping.core.laws import (
    DEFAULT_LAW,
    LAWS,
    MODE_TURN_LIMIT,
    UNRESOLVED_MODES_LAW,
    default_law,
    law_named,
)
from hydro_backstepping.sim.envelope import MATCHED, draw_rigs, run_rig
from hydro_backstepping.tools.engine import add_arguments, evaluate

BASELINE = 'pid'  # with the model's feedforward (its default)
DEFAULT = 'default'  # the law the rig's model gives, whichever it is
DURATION = 4.0  # [s] of each run, the first second not counted
QUICK = {'rigs': 6, 'duration': 2.0}


def _run(job):
    """Run one (rig, law, duration) on a worker."""
    return run_rig(*job)


def _ratios(rows, law, deviation):
    """Ratios of ``law`` over the baseline on the rigs whose deviation ``deviation`` accepts."""
    return [row['laws'][law]['rms_um'] / row['laws'][BASELINE]['rms_um']
            for row in rows if deviation(row['deviation']) and not row['laws'][BASELINE][
                'diverged']]


def _summary(rows, law):
    matched = _ratios(rows, law, lambda deviation: deviation == MATCHED)
    wrong = _ratios(rows, law, lambda deviation: deviation != MATCHED)
    every = matched + wrong
    return {'rigs': len(rows), 'diverged': sum(row['laws'][law]['diverged'] for row in rows),
            'median_ratio_matched': statistics.median(matched) if matched else None,
            'median_ratio_model_error': statistics.median(wrong) if wrong else None,
            'worst_ratio': max(every) if every else None}


def _summaries(rows, rigs, law):
    """Return the law's summary over every rig, that over the rigs within its rates inside."""
    within = [row for row, rig in zip(rows, rigs, strict=True) if rig.within_rates(law)]
    return {**_summary(rows, law), 'within_rates': _summary(within, law)}


def _summary_row(law, values):
    return [law, f'{values["diverged"]} of {values["rigs"]}',
            _cell(values['median_ratio_matched']), _cell(values['median_ratio_model_error']),
            _cell(values['worst_ratio'])]


def _cell(value, digits=3):
    return '-' if value is None else f'{value:.{digits}g}'


def measure(arguments):
    """Run every law on every rig; print the summaries and the rigs; return the report."""
    count = QUICK['rigs'] if arguments.quick and arguments.rigs is None else arguments.rigs or 200
    duration = QUICK['duration'] if arguments.quick else DURATION
    rigs = draw_rigs(count, arguments.seed)
    run = arguments.laws
    jobs = [(rig, law, duration) for rig in rigs for law in run]
    results = evaluate(_run, jobs, jobs=arguments.jobs, scheduler=arguments.scheduler,
                       progress=True, label='envelope')
    rows = []
    for index, rig in enumerate(rigs):
        laws = dict(zip(run, results[index * len(run):(index + 1) * len(run)], strict=True))
        chosen = default_law(rig.model, 1.0 / rig.control_rate)
        rows.append({**rig.summary(), 'default_law': chosen,
                     'laws': {**laws, DEFAULT: laws[chosen]}})
    summary = {law: _summaries(rows, rigs, law) for law in run}
    every = _summary(rows, DEFAULT)
    summary[DEFAULT] = {**every, 'within_rates': every}
    columns = ['law', 'lost', 'median ratio, matched', 'median ratio, model error',
               'worst ratio']
    print_table(
        f"{count} rigs: lost loops and RMS error over PID with the model's feedforward (median "
        f'where the model is right / wrong, worst)', columns,
        [_summary_row(law, values) for law, values in summary.items()])
    print_table(
        f'The same over the rigs whose control rate each law is declared for (every mode it '
        f'inverts turns at most {MODE_TURN_LIMIT:g} rad a period; beyond, the start-up check '
        f'warns)', columns,
        [_summary_row(law, values['within_rates']) for law, values in summary.items()])
    print_table('Rigs: RMS error after the first second [um] ("lost": diverged)',
                ['rig', 'rate [Hz]', 'deviation', 'default law', *run],
                [[row['name'], f'{row["control_rate"]:g}', row['deviation'], row['default_law'],
                  *('lost' if row['laws'][law]['diverged'] else _cell(row['laws'][law]['rms_um'])
                    for law in run)]
                 for row in rows])
    print_note(f'{count} rigs drawn with seed {arguments.seed}, {duration:g} s each, each law '
               f"on its model defaults; ratios against {BASELINE} with the model's feedforward "
               f'on the same rig, over the rigs where it was not lost itself; {DEFAULT}: the law '
               f'each rig runs when its parameters name none.')
    return {'rigs': rows, 'summary': summary,
            'duration': duration, 'seed': arguments.seed}


def _laws(text):
    """Return the laws of ``--laws`` (comma-separated), the baseline and the default laws added."""
    try:
        named = [law_named(name.strip()).name for name in text.split(',') if name.strip()]
    except ValueError as error:  # argparse prints it as the option's error
        raise argparse.ArgumentTypeError(str(error)) from None
    wanted = {*named, BASELINE, DEFAULT_LAW, UNRESOLVED_MODES_LAW}
    return tuple(law for law in LAWS if law in wanted)


def _options(parser):
    parser.add_argument('--rigs', type=int, default=None,
                        help='rigs to draw (default 200; --quick: 6)')
    parser.add_argument('--seed', type=int, default=0, help='seed of the draw (default 0)')
    parser.add_argument('--laws', type=_laws, default=LAWS, metavar='L,...',
                        help=f'run these laws alone, with {BASELINE} and the laws a rig may '
                             f'default to (default: every law)')
    add_arguments(parser)


def main(argv=None):
    """Run the envelope benchmark from its command line."""
    return command_line('envelope', __doc__, measure, argv,
                        quick=f'{QUICK["rigs"]} rigs of {QUICK["duration"]:g} s',
                        options=_options)
