"""Identify a rig from a trial bag: a parameter file with the estimates, and a fit report.

    ros2 run hydro_backstepping identify BAG [--params-file F] [--output identified.yaml]
        [--report DIR] [--namespace NS]
    python -m hydro_backstepping.tools.identify trials/20260101-120000/bag

Reads the sensor topics and the force command of a trial bag (an ``excitation`` trial is the
one to identify from; any trial that moves the piston over its stroke works less well) and
estimates the model's uncertain parameters with 95 % intervals
(:func:`hydro_backstepping.sim.identification.identify`).  The known part of the model
(geometry, supply, limits) and the starting values come from ``--params-file``, else from the
parameter file the trial stored in the bag.

Writes:

- ``--output`` (default ``identified.yaml`` beside the bag): the parameter file the trial ran
  with, its model section (``/**``) replaced by the estimates, each with its interval as a
  comment, and the plant's current lag and seal friction set to theirs (the plant's ``truth``
  factors dropped: the model is now the rig).  The nodes load it unchanged.
- ``--report`` (default ``identification/`` beside the bag): ``identification.json`` and
  ``identification.md`` (the estimates and intervals, the fit residuals), a plot per fit
  (measured against predicted: coil current, spool position, both chambers' flow balance,
  piston force) and a plot of the measured piston position, pressures and spool position
  against those of the offline twin of the identified file, which reruns the trial on the
  identified model.
"""

import argparse
import json
from pathlib import Path

import matplotlib
import numpy as np
import yaml

from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.nodes.ros_parameters import MODEL_SPECS, build
from hydro_backstepping.nodes.topics import (
    CYLINDER_POSITION,
    PISTON_PRESSURE,
    PLANT_NODE,
    ROD_PRESSURE,
    SOLENOID_CURRENT,
    SPOOL_POSITION,
)
from hydro_backstepping.sim.identification import MODEL_ESTIMATES, RigRecord, identify
from hydro_backstepping.sim.plant import PistonFriction, PlantOptions
from hydro_backstepping.sim.simulation import simulate
from hydro_backstepping.tools.report import read_bag, require_bag
from hydro_backstepping.tools.twin import build_twin, node_parameters

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402  (after the backend is chosen)

MODEL_SECTION = '/**'
COMPARED = (('piston_position', CYLINDER_POSITION, 'm'),
            ('spool_position', SPOOL_POSITION, 'm'),
            ('piston_pressure', PISTON_PRESSURE, 'Pa'),
            ('rod_pressure', ROD_PRESSURE, 'Pa'))
MODEL_SPECS_BY_NAME = {spec.name: spec for spec in MODEL_SPECS}
# Columns of Trajectory.measured, in order.
MEASURED_COLUMNS = ('piston_position', 'spool_position', 'piston_pressure', 'rod_pressure',
                    'coil_current')


def rig_record(trial):
    """Return the RigRecord of a TrialRecord: the sensors on their stamps' uniform grid.

    The encoder's stamps set the grid; the other stamped sensors are matched by stamp, the
    coil current and the force command (no header) by receive order: the command that follows
    a sample answers it.  Ticks missing from a topic are interpolated.
    """
    encoder = trial.signals[CYLINDER_POSITION.name]
    if len(encoder.value) < 2:
        raise ValueError('the bag has fewer than two cylinder/position samples')
    stamps = encoder.stamp
    period_ns = int(np.median(np.diff(stamps)))
    if period_ns <= 0:
        raise ValueError('the cylinder/position stamps do not increase; the bag cannot be '
                         'put on one time grid')
    grid = np.arange(stamps[0], stamps[-1] + 1, period_ns)
    time = (grid - grid[0]) * 1e-9

    # Receive times of the grid's samples, for the topics without a header.
    sample_received = np.interp(grid, stamps, encoder.time)

    def on_grid(series, by_stamp=True):
        keys, target = (series.stamp, grid) if by_stamp else (series.time, sample_received)
        order = np.argsort(keys, kind='stable')
        return np.interp(target, np.asarray(keys)[order], series.value[order])

    status_time = trial.time
    answers = np.searchsorted(status_time, sample_received, side='left')
    force = trial.status['force'][np.minimum(answers, len(status_time) - 1)]
    return RigRecord(time, on_grid(encoder), on_grid(trial.signals[SPOOL_POSITION.name]),
                     on_grid(trial.signals[PISTON_PRESSURE.name]),
                     on_grid(trial.signals[ROD_PRESSURE.name]),
                     on_grid(trial.signals[SOLENOID_CURRENT.name], by_stamp=False), force)


def _number(value):
    """Format a finite float for YAML so that it reads back as a float (1.0e+07, not 1e+07)."""
    mantissa, exponent, power = f'{value:.6g}'.partition('e')
    if '.' not in mantissa:
        mantissa += '.0'
    return mantissa + exponent + power


def identified_parameters(parameters_text, model, found):
    """Return the text of the identified parameter file.

    Parameters
    ----------
    parameters_text : str
        The parameter file the trial ran with.
    model : ModelParameters
        Its model.
    found : Identification
        The estimates.
    """
    document = yaml.safe_load(parameters_text) or {}
    model_values = {name: getattr(model, name) for name in
                    ModelParameters.__dataclass_fields__}
    model_values.update(found.model_changes())
    identified = ModelParameters.from_mapping(model_values)  # validated
    section = dict((document.get(MODEL_SECTION) or {}).get('ros__parameters') or {})
    lines = ['# Identified from a trial bag by `identify`: the model section holds the',
             "# estimates, each with its 95 % interval; the other values are the trial's.",
             f'{MODEL_SECTION}:', '  ros__parameters:']
    for name in ModelParameters.__dataclass_fields__:
        value = getattr(identified, name)
        unit = MODEL_SPECS_BY_NAME[name].unit
        estimate = found.estimates.get(name)
        note = (_interval_note(f' [{unit}]', estimate)
                if estimate is not None and name in MODEL_ESTIMATES else
                f'  # [{unit}] as given' if unit else '  # as given')
        lines.append(f'    {name}: {_number(value)}{note}')
        section.pop(name, None)
    for name, value in section.items():  # time_mode, rates: as the trial had them
        lines.append(f'    {name}: {json.dumps(value)}')
    plant = dict((document.get(PLANT_NODE) or {}).get('ros__parameters') or {})
    plant.pop('truth', None)
    friction = found.friction(configured_friction(plant))
    lag = found.estimates['current_time_constant']
    if lag.identified:
        plant['current_time_constant'] = float(lag.value)
    plant['friction'] = {'coulomb': float(friction.coulomb),
                         'breakaway': float(friction.breakaway),
                         'stribeck_velocity': float(friction.stribeck_velocity)}
    others = {key: value for key, value in document.items()
              if key not in (MODEL_SECTION, PLANT_NODE)}
    intervals = {name: found.estimates[name] for name in ('coulomb', 'breakaway',
                                                          'stribeck_velocity')}
    lines += ['', '# The plant: its current lag and seal friction identified, 95 % intervals:',
              '#' + _interval_note(' current_time_constant [s]', lag)[3:]]
    lines += ['#' + _interval_note(f' friction.{name} [{estimate.unit}]', estimate)[3:]
              for name, estimate in intervals.items()]
    lines.append(yaml.safe_dump({PLANT_NODE: {'ros__parameters': plant}}, sort_keys=False)
                 .rstrip())
    if others:
        lines += ['', yaml.safe_dump(others, sort_keys=False).rstrip()]
    return '\n'.join(lines) + '\n'


def _interval_note(label, estimate):
    """Return the comment of one estimate: its interval, or why it is not identified."""
    interval = f'95 %: [{estimate.low:.4g}, {estimate.high:.4g}]'
    if estimate.identified:
        return f'  #{label} {interval}'
    return f'  #{label} as given; not identified ({estimate.reason}; fit {estimate.value:.4g}, ' \
           f'{interval})'


def configured_friction(plant_section):
    """Return the PistonFriction of a plant node's parameters (defaults where not given)."""
    given = plant_section.get('friction') or {}
    fields = PistonFriction.__dataclass_fields__
    return PistonFriction(**{name: float(value) for name, value in given.items()
                             if name in fields})


def twin_comparison(identified_text, record):
    """Run the identified file's offline twin for the record's duration; measured vs twin."""
    loop, plant, sensors, sensor_period = build_twin(identified_text)
    trajectory = simulate(loop.controller, plant, sensors, record.time[-1] + record.period,
                          sensor_period=sensor_period, loop=loop)
    rows = min(len(trajectory.time), len(record.time))
    compared = {}
    for name, _, unit in COMPARED:
        measured = getattr(record, name)[:rows]
        twin = trajectory.measured[:rows, MEASURED_COLUMNS.index(name)]
        compared[name] = (record.time[:rows], measured, twin, unit)
    return compared


def _plot(path, title, unit, time, measured, predicted, window=2.0):
    """Plot measured against predicted over the last ``window`` seconds, and the residual."""
    figure, (top, bottom) = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
    shown = time >= time[-1] - window
    top.plot(time[shown], measured[shown], label='measured', linewidth=1.0)
    top.plot(time[shown], predicted[shown], label='predicted', linewidth=1.0, linestyle='--')
    top.set_ylabel(f'[{unit}]')
    top.set_title(title)
    top.legend(loc='upper right')
    bottom.plot(time[shown], (measured - predicted)[shown], linewidth=0.8, color='tab:red')
    bottom.set_ylabel(f'residual [{unit}]')
    bottom.set_xlabel('time [s]')
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)
    return path.name


FIT_UNITS = {'coil_current': 'A', 'spool_position': 'm', 'piston_flow': 'm^3/s',
             'rod_flow': 'm^3/s', 'piston_force': 'N'}


def write_fit_report(folder, found, compared, source):
    """Write identification.json, identification.md and the plots into ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    plots = []
    for name, (time, measured, predicted) in found.fits.items():
        plots.append(_plot(folder / f'fit_{name}.png', f'fit: {name.replace("_", " ")}',
                           FIT_UNITS[name], time, measured, predicted))
    twin_rms = {}
    for name, (time, measured, twin, unit) in compared.items():
        plots.append(_plot(folder / f'twin_{name}.png',
                           f'{name.replace("_", " ")}: trial against the identified twin', unit,
                           time, measured, twin))
        twin_rms[name] = float(np.sqrt(np.mean((measured - twin) ** 2)))
    estimates = {name: {'value': e.value, 'low': e.low, 'high': e.high, 'unit': e.unit,
                        'identified': e.identified, 'reason': e.reason}
                 for name, e in found.estimates.items()}
    (folder / 'identification.json').write_text(json.dumps(
        {'source': source, 'estimates': estimates, 'fit_residual_rms': found.residual_rms,
         'twin_residual_rms': twin_rms, 'plots': plots}, indent=2) + '\n')
    lines = [f'# Identification of {source}', '',
             '| parameter | estimate | 95 % interval | unit | identified |',
             '| --- | --- | --- | --- | --- |']
    lines += [f'| {name} | {e.value:.5g} | [{e.low:.5g}, {e.high:.5g}] | {e.unit} | '
              f'{"yes" if e.identified else "no: " + e.reason + "; the configured value stays"} |'
              for name, e in found.estimates.items()]
    lines += ['', '| fit | residual RMS | unit |', '| --- | --- | --- |']
    lines += [f'| {name} | {value:.4g} | {FIT_UNITS[name]} |'
              for name, value in found.residual_rms.items()]
    lines += ['', '| twin against the trial | residual RMS | unit |', '| --- | --- | --- |']
    lines += [f'| {name} | {value:.4g} | {compared[name][3]} |'
              for name, value in twin_rms.items()]
    lines += [''] + [f'![{plot}]({plot})' for plot in plots]
    (folder / 'identification.md').write_text('\n'.join(lines) + '\n')
    return plots, twin_rms


def identify_bag(bag, params_file=None, output=None, report=None, namespace='/'):
    """Identify the rig of ``bag``; write the parameter file and the report.

    Returns
    -------
    (Path, Path, Identification, dict)
        The parameter file, the report folder, the estimates, and the RMS of measured minus
        twin per compared signal.

    Raises
    ------
    ValueError
        When the bag is unreadable or holds no parameter file and none is given.
    """
    bag = Path(bag)
    trial = read_bag(bag, namespace)
    if params_file is not None:
        parameters_text = Path(params_file).read_text()
    elif trial.parameters_text:
        parameters_text = trial.parameters_text
    else:
        raise ValueError(f'{bag} holds no parameter file; give the one the trial ran with '
                         f'(--params-file)')
    document = yaml.safe_load(parameters_text) or {}
    plant_values = node_parameters(document, PLANT_NODE)
    model_values = node_parameters(document, 'backstepping_controller')
    model = build(ModelParameters, {spec.name: model_values.get(spec.name, spec.default)
                                    for spec in MODEL_SPECS})
    lag = plant_values.get('current_time_constant', PlantOptions().current_time_constant)
    record = rig_record(trial)
    found = identify(record, model, current_time_constant=max(float(lag), 1e-5))
    text = identified_parameters(parameters_text, model, found)
    base = bag.parent  # beside the bag folder (or the .mcap file)
    output = Path(output) if output else base / 'identified.yaml'
    output.write_text(text)
    folder = Path(report) if report else base / 'identification'
    plots, twin_rms = write_fit_report(folder, found, twin_comparison(text, record), str(bag))
    return output, folder, found, twin_rms


def main(args=None):
    """Command line (the module docstring has the usage)."""
    parser = argparse.ArgumentParser(prog='identify', description=__doc__.splitlines()[0])
    parser.add_argument('bag', type=Path, help='rosbag2 bag directory (or .mcap file)')
    parser.add_argument('--params-file', type=Path,
                        help='parameter file the trial ran with (default: the one stored in '
                             'the bag)')
    parser.add_argument('--output', '-o', type=Path,
                        help='identified parameter file (default: identified.yaml beside the '
                             'bag)')
    parser.add_argument('--report', type=Path,
                        help='folder of the fit report (default: identification/ beside the '
                             'bag)')
    parser.add_argument('--namespace', default='/',
                        help='namespace the trial topics were recorded under (default: /)')
    options = parser.parse_args(args)
    require_bag(parser, options.bag)
    try:
        output, folder, found, twin_rms = identify_bag(options.bag, options.params_file,
                                                       options.output, options.report,
                                                       options.namespace)
    except ValueError as error:
        parser.exit(1, f'identify: {error}\n')
    width = max(len(name) for name in found.estimates)
    for name, estimate in found.estimates.items():
        print(f'{name:{width}}  {estimate.value:11.5g}  [{estimate.low:.5g}, '
              f'{estimate.high:.5g}] {estimate.unit}'
              + ('' if estimate.identified else
                 f'  NOT IDENTIFIED, the configured value stays: {estimate.reason}'))
    print('twin against the trial: ' + ', '.join(
        f'{name} {value:.3g}' for name, value in twin_rms.items()) + ' (RMS, SI units)')
    print(f'identify: wrote {output} and {folder / "identification.md"}')


if __name__ == '__main__':
    main()
