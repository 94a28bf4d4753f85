"""Report on a trial bag: tracking, convergence against Theorem 1, conditions, timing, plots.

    ros2 run hydro_backstepping report trials/20260101-120000/bag
    python -m hydro_backstepping.tools.report BAG_DIR [--output DIR] [--params-file FILE]
        [--no-plots]

Reads a rosbag2 bag of the trial topics (``topics.TRIAL_TOPICS``): one from the package's
recorder, or one that ``ros2 bag record`` made of the same topics (MCAP or sqlite3, any
namespace with ``--namespace``).  Writes ``report.json`` and PNG plots (not with
``--no-plots``) into ``--output`` (default: the folder that holds the bag) and prints a summary.

Pressures: the pressure topics carry absolute pressure (``sensor_msgs/FluidPressure``) when the
bag's ``controller/settings`` has ``ambient_pressure``, and the report subtracts it; a bag
without it is from when they carried gauge pressure, and is read as it is
(``pressure_reference`` in the JSON says which).

Time axis: receive times in the bag, 0 at the first controller/status message, for every topic
(the controller's own ``time`` field starts over when it restarts after stale sensors).

Gains and model: from ``--params-file``, else from the parameter file the trial stored in the
bag (custom_data ``CUSTOM_DATA_PARAMETERS``), else from the package's default configuration
(``params_source`` in the JSON says which).  Parameters a file leaves out take the nodes'
defaults.  A change made with ``ros2 param set`` during the run is read from
``controller/settings`` in the bag: listed, and replayed by the offline twin (lockstep).

Flags (``flags`` in the JSON) name every condition that was violated: (27) pressures inside
(PT, PS), zeta (49) positive, (59) gamma |z| <= 1 (sufficient only), the law asking more than
the solenoid force limit, controller faults, missed control periods, plant watchdog trips and
rejected commands, diagnostics at ERROR, a convergence slower than Theorem 1's rate, an empty
topic.
"""

import argparse
from contextlib import closing
from dataclasses import dataclass, replace
import json
import math
from pathlib import Path

import matplotlib
import numpy as np
from rosbags.rosbag2 import Reader, ReaderError
from rosbags.typesys import Stores, get_typestore
import yaml

from hydro_backstepping.core.backstepping import BacksteppingGains
from hydro_backstepping.core.conditions import (
    convergence_rate,
    tracking_error_bound,
    tracking_error_rate,
)
from hydro_backstepping.core.laws import configuration_problems, default_law, law_named
from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.core.tracking_controller import (
    FAULT_BAD_MEASUREMENT,
    FAULT_NAMES,
    FAULT_ZETA,
)
from hydro_backstepping.nodes.controller_parameters import controller_groups
from hydro_backstepping.nodes.diagnostics import ERROR, decode_values, status_node
from hydro_backstepping.nodes.ros_parameters import LOCKSTEP, WALL
from hydro_backstepping.nodes.sensor_messages import bag_pressure_reference, stamp_nanoseconds
from hydro_backstepping.nodes.settings_topic import decode_settings
from hydro_backstepping.nodes.status import field_names
from hydro_backstepping.nodes.topics import (
    CONTROLLER_NODE,
    CONTROLLER_SETTINGS,
    CONTROLLER_STATUS,
    CUSTOM_DATA_LOST,
    CUSTOM_DATA_PARAMETERS,
    CUSTOM_DATA_PARAMETERS_EARLIER,
    DIAGNOSTICS,
    FORCE_COMMAND,
    PISTON_PRESSURE,
    PLANT_NODE,
    ROD_PRESSURE,
    TRIAL_TOPICS,
)
from hydro_backstepping.tools import analysis
from hydro_backstepping.tools.installed_files import config_file
from hydro_backstepping.tools.twin import node_parameters, offline_twin

matplotlib.use('Agg')
from matplotlib import pyplot  # noqa: E402  (after choosing the file-only backend)

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
STATUS_FIELDS_USED = (
    'time', 'reference_position', 'estimated_position', 'tracking_error', 'lyapunov', 'zeta',
    'pressure_margin', 'spool_margin', 'law_force', 'force', 'fault', 'period', 'compute_time',
    'sensor_latency')
# Diagnostics counters that must not grow during a trial, per node, with what growth means.
ALARMS = {
    PLANT_NODE: {
        'watchdog_trips': 'plant command watchdog tripped',
        'lockstep_timeouts': 'lockstep: no command within lockstep_timeout, the plant ran free '
                             '(from then on the trial is not its offline twin)',
        'rejected_non_finite': 'plant rejected non-finite force commands',
    },
    CONTROLLER_NODE: {
        'holds': 'controller held for stale or invalid sensors (late ones: the last command, '
                 'up to coast_limit; then, or for invalid ones, 0 N)',
        'restarts': 'controller restarted from the measured state after a hold, on the running '
                    'reference',
    },
}
REFERENCE_JUMP_FLAG = 1e-6  # [m] a runtime change that moves x_d more at one step is flagged
FIGURE_SIZE = (10.0, 4.5)  # [in]
TIME_LABEL = 't [s] from the first controller/status message'
DPI = 110


@dataclass(frozen=True)
class Series:
    """One topic as arrays: trial time [s], value (SI), header stamp [ns] or None."""

    time: np.ndarray
    value: np.ndarray
    stamp: np.ndarray = None


@dataclass(frozen=True)
class TrialRecord:
    """What a trial bag holds, as arrays.

    ``time`` [s] is the receive time of each controller/status message, 0 at the first;
    ``status`` maps each controller/status field to its column; ``signals`` maps the relative
    name of each plant and command topic to a Series; ``diagnostics`` maps a status name to
    its messages as (time, level, message, {key: value}); ``counts`` the messages per topic.
    The pressure signals are gauge pressure [Pa] whichever convention the bag used;
    ``ambient_pressure`` [Pa] is what its pressure topics carried above gauge (0: gauge).
    """

    time: np.ndarray
    status: dict
    signals: dict
    diagnostics: dict
    counts: dict
    parameters_text: str = None
    settings: tuple = ()  # (reference time [s], changed names, {name: value}) per message
    lost: dict = None  # messages the recorder's middleware reported lost per topic, if it said
    ambient_pressure: float = 0.0  # [Pa]


def _stamp(msg):
    return stamp_nanoseconds(msg.header.stamp)


def _scalar(msgtype, msg):
    """Return the value a contract topic carries: position, pressure or data."""
    if msgtype == 'sensor_msgs/msg/JointState':
        return msg.position[0] if len(msg.position) else math.nan
    if msgtype == 'sensor_msgs/msg/FluidPressure':
        return msg.fluid_pressure
    return msg.data


def _status_table(messages, bag):
    """Receive times [ns] and columns by field name of controller/status messages."""
    labels = field_names(messages[0][1])
    missing = [name for name in STATUS_FIELDS_USED if name not in labels]
    if missing:
        raise ValueError(f'{bag}: controller/status lacks the field(s) {", ".join(missing)} '
                         f'(layout.dim[0].label is {",".join(labels)!r})')
    complete = [(stamp, msg.data) for stamp, msg in messages if len(msg.data) == len(labels)]
    rows = np.array([data for _, data in complete])
    received = np.array([stamp for stamp, _ in complete], dtype=np.int64)
    return received, {name: rows[:, index] for index, name in enumerate(labels)}


def _messages_of(bag, wanted):
    """Return the deserialised messages of each trial topic, and every topic in the bag.

    ``wanted`` maps each topic's path to its Topic; a wanted topic of another type is a
    ValueError, as is a bag that cannot be read.
    """
    messages = {topic.name: [] for topic in TRIAL_TOPICS}
    try:
        reader = Reader(bag)
        reader.open()
    except (OSError, ReaderError) as error:
        raise ValueError(f'{bag} is not a readable rosbag2 bag ({error}); if a recorder wrote '
                         f'it, its log says why not') from None
    with closing(reader):
        in_bag = sorted({c.topic for c in reader.connections})
        connections = [c for c in reader.connections if c.topic in wanted]
        for connection in connections:
            expected = wanted[connection.topic].type
            if connection.msgtype != expected:
                raise ValueError(f'{bag}: {connection.topic} has type {connection.msgtype}, '
                                 f'expected {expected}')
        # An empty connection list would read every topic: read nothing then.
        for connection, timestamp, data in reader.messages(connections=connections) \
                if connections else ():
            messages[wanted[connection.topic].name].append(
                (timestamp, TYPESTORE.deserialize_cdr(data, connection.msgtype)))
    return messages, in_bag


def require_bag(parser, bag):
    """End the command line of ``parser`` with a usage error when ``bag`` does not exist."""
    if not Path(bag).exists():
        parser.error(f'{bag} does not exist; give the bag directory the recorder or '
                     f'ros2 bag record wrote')


def read_bag(bag, namespace='/'):
    """Read a trial bag into a TrialRecord.

    Raises
    ------
    ValueError
        When there is no readable bag at ``bag``, a topic has an unexpected type or
        controller/status is missing or incomplete.
    """
    bag = Path(bag)
    wanted = {topic.path(namespace): topic for topic in TRIAL_TOPICS}
    messages, in_bag = _messages_of(bag, wanted)
    status_messages = messages[CONTROLLER_STATUS.name]
    if not status_messages:
        raise ValueError(f'{bag}: no {CONTROLLER_STATUS.path(namespace)} messages; '
                         f'the controller did not run its law, or the topic was recorded under '
                         f'another namespace (see --namespace; topics in the bag: {in_bag})')
    status_received, status = _status_table(status_messages, bag)
    origin = status_received[0]
    settings = tuple(decode_settings(msg.data) for _, msg in messages[CONTROLLER_SETTINGS.name])
    pressure_reference = bag_pressure_reference(settings[0][2] if settings else None)
    gauge = {PISTON_PRESSURE.name, ROD_PRESSURE.name}

    def trial_time(timestamps):
        return (np.asarray(timestamps, dtype=np.int64) - origin) * 1e-9

    signals = {}
    for topic in TRIAL_TOPICS:
        if topic in (CONTROLLER_STATUS, CONTROLLER_SETTINGS, DIAGNOSTICS):
            continue
        received = messages[topic.name]
        has_header = topic.type.startswith('sensor_msgs')
        values = np.array([_scalar(topic.type, msg) for _, msg in received], dtype=float)
        signals[topic.name] = Series(
            trial_time([t for t, _ in received]),
            pressure_reference.gauge(values) if topic.name in gauge else values,
            np.array([_stamp(msg) for _, msg in received], dtype=np.int64) if has_header
            else None)
    diagnostics = {}
    for timestamp, msg in messages[DIAGNOSTICS.name]:
        for item in msg.status:
            diagnostics.setdefault(status_node(item.name), []).append(
                (trial_time([timestamp])[0], int(item.level), item.message,
                 decode_values(item)))
    counts = {topic.name: len(messages[topic.name]) for topic in TRIAL_TOPICS}
    custom_data = _custom_data(bag)
    lost = custom_data.get(CUSTOM_DATA_LOST)
    return TrialRecord(trial_time(status_received), status, signals, diagnostics, counts,
                       custom_data.get(CUSTOM_DATA_PARAMETERS,
                                       custom_data.get(CUSTOM_DATA_PARAMETERS_EARLIER)),
                       settings,
                       None if lost is None else {
                           wanted[name].name if name in wanted else name: count
                           for name, count in json.loads(lost).items()},
                       pressure_reference.ambient)


def _custom_data(bag):
    """Return the custom_data the recorder stored in metadata.yaml ({} if none)."""
    metadata = bag / 'metadata.yaml' if bag.is_dir() else None
    if metadata is None or not metadata.is_file():
        return {}
    information = yaml.safe_load(metadata.read_text())['rosbag2_bagfile_information']
    return information.get('custom_data') or {}


@dataclass(frozen=True)
class TrialSettings:
    """Model, law, gains, period and time mode of the trial; where they were read from."""

    model: ModelParameters
    law: str
    gains: BacksteppingGains
    control_period: float  # [s]
    source: str
    time_mode: str = WALL
    text: str = ''  # the parameter file
    reference: object = None  # x_d(t) at the start, None where the parameters give none

    def rig_problems(self):
        """Return a line for each thing the rig was asked and cannot do as configured.

        ``laws.configuration_problems``; none where the parameters give no reference.
        """
        return [] if self.reference is None else configuration_problems(
            self.model, self.reference, self.law, self.control_period)


def trial_settings(parameters_text, source):
    """Build TrialSettings from the text of a ROS 2 parameter file."""
    document = yaml.safe_load(parameters_text) or {}
    return settings_from_values(node_parameters(document, CONTROLLER_NODE), source,
                                parameters_text)


def settings_from_values(controller, source, parameters_text=''):
    """Build TrialSettings from the controller's parameters, ``{dotted name: value}``."""
    model_names = {name for name in ModelParameters.__dataclass_fields__}
    model = ModelParameters.from_mapping(
        {name: value for name, value in controller.items() if name in model_names})
    period = 1.0 / float(controller.get('control_rate', 1000.0))
    law = controller.get('law') or default_law(model, period)
    groups = controller_groups(model, period, law)
    # The node's route: its parameter group gives the tuning, the tuning the gains, the law
    # the gains it evaluates with.
    gains = law_named(law).gains_of(
        groups.backstepping.checked(groups.backstepping.values(controller)).gains(model))
    try:
        reference = groups.reference.checked(groups.reference.values(controller))
    except ValueError:  # one the controller refused: it ran none
        reference = None
    return TrialSettings(model, law, gains, period, source, controller.get('time_mode', WALL),
                         parameters_text, reference)


def _finite(value):
    """JSON has no NaN: None for non-finite floats, numpy scalars to Python numbers."""
    if isinstance(value, dict):
        return {key: _finite(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(item) for item in value]
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def duration_text(ticks):
    """Return 'D s at R Hz' of a tick accounting."""
    return f'{ticks["duration"]:g} s at {ticks["sensor_rate"]:g} Hz'


def tick_accounting(stamped, settings, duration=None):
    """Compare the sensor ticks expected with those in the bag.

    ``stamped`` maps each stamped sensor topic to its header stamps [ns].  Expected: the
    trial's ``duration`` [s] (else, in lockstep, the plant's ``lockstep_duration``) times the
    plant's sensor rate, or None when neither is known.  Recorded: the ticks on any sensor
    topic.  Missing from every topic: the ticks of the grid between the first (t = 0 in
    lockstep) and the last expected or recorded one that no topic has, and their spans.
    """
    plant = node_parameters(yaml.safe_load(settings.text or '') or {}, PLANT_NODE)
    rate = float(plant.get('sensor_rate', 1000.0))
    period_ns = round(1e9 / rate)
    if duration is None and settings.time_mode == LOCKSTEP:
        duration = float(plant.get('lockstep_duration', 0.0)) or None
    expected = None if duration is None else round(duration * rate)
    recorded = np.unique(np.concatenate(list(stamped.values()))) if stamped else np.array([])
    indices = np.rint(recorded / period_ns).astype(np.int64)
    missing = np.array([], dtype=np.int64)
    if indices.size:
        first = 0 if settings.time_mode == LOCKSTEP else int(indices[0])
        last = max(int(indices[-1]), first if expected is None or settings.time_mode != LOCKSTEP
                   else expected - 1)
        missing = np.setdiff1d(np.arange(first, last + 1), indices)
    spans = []
    if missing.size:
        breaks = np.flatnonzero(np.diff(missing) > 1)
        for start, end in zip(np.r_[0, breaks + 1], np.r_[breaks, missing.size - 1],
                              strict=True):
            spans.append(f'{missing[start] / rate:.3f}-{missing[end] / rate:.3f} s')
    return {'expected': expected, 'recorded': int(indices.size),
            'missing_from_every_topic': int(missing.size),
            'missing_spans': ', '.join(spans[:5]) + (', ...' if len(spans) > 5 else ''),
            'duration': duration, 'sensor_rate': rate}


def samples_lost(results):
    """Return one line saying what the trial's bag lacks, or '' when it lacks nothing.

    Ticks missing from every sensor topic, fewer ticks than expected (lockstep), or messages
    the recorder's middleware reported lost on a topic other than diagnostics (node health
    at a wall-clock rate, not a tick).
    """
    ticks, parts = results['ticks'], []
    lockstep = results['time_mode'] == LOCKSTEP
    if lockstep and ticks['missing_from_every_topic']:
        parts.append(f'{ticks["missing_from_every_topic"]} ticks missing from every sensor topic '
                     f'({ticks["missing_spans"]})')
    if lockstep and ticks['expected'] is not None and ticks['recorded'] < ticks['expected']:
        parts.append(f'{ticks["recorded"]} of {ticks["expected"]} ticks recorded')
    lost = {name: count for name, count in (results['recorder_lost'] or {}).items()
            if count and name != DIAGNOSTICS.name}
    if lost:
        parts.append('lost by the middleware: ' + ', '.join(
            f'{name} {count}' for name, count in lost.items()))
    return '; '.join(parts)


def analyse(record, settings, duration=None):
    """Compute the report's numbers and flags from a TrialRecord and the trial's settings.

    Returns
    -------
    dict
        JSON-ready: ``tracking`` [m], ``convergence`` [1/s], ``conditions``, ``timing`` [s],
        ``messages``, ``plant`` and ``controller`` counters, and ``flags``.
    """
    status, time, error = record.status, record.time, record.status['tracking_error']
    flags = []
    settled_after = analysis.transient_end(time, error)
    tracking = dict(analysis.tracking_metrics(time, error, settled_after),
                    transient_end=settled_after, duration=float(time[-1] - time[0]))
    convergence = _convergence(record, settings, flags)
    conditions = _conditions(status, flags)
    flags.extend(f'beyond the rig: {problem}' for problem in settings.rig_problems())
    timing = analysis.loop_timing(status['period'][1:], status['compute_time'],
                                  status['sensor_latency'], settings.control_period)
    if timing['missed_periods']:
        flags.append(f'{timing["missed_periods"]} control periods missed (longer than 1.5 x '
                     f'{1e3 * settings.control_period:g} ms)')
    messages, ticks = _messages(record, settings, duration, flags)
    counters = _node_counters(record, flags)
    return _finite({
        'law': settings.law, 'params_source': settings.source,
        'tracking': tracking, 'convergence': convergence, 'conditions': conditions,
        'timing': timing, 'messages': messages, 'ticks': ticks, 'recorder_lost': record.lost,
        'plant': counters[PLANT_NODE],
        'controller': counters[CONTROLLER_NODE],
        'flags': flags})


def _convergence(record, settings, flags):
    """Return the decay rate of |e|, and Theorem 1's rate and bound for a law it is about."""
    status, model, gains = record.status, settings.model, settings.gains
    time, error = record.time, status['tracking_error']
    fit = analysis.fit_decay_rate(time, error)
    convergence = {'fitted_rate': fit.rate if fit else None,
                   'fit': fit._asdict() if fit else None}
    if not law_named(settings.law).theorem_1:
        convergence['theorem_rate'] = None
        return convergence
    theorem_rate = tracking_error_rate(model, gains)
    bound = tracking_error_bound(model, gains, error[0], status['lyapunov'][0], time - time[0])
    convergence.update(
        theorem_rate=theorem_rate, alpha=gains.alpha, mu=convergence_rate(model, gains),
        bound_exceeded_fraction=float(np.mean(np.abs(error) > bound)))
    if fit and fit.rate < theorem_rate:
        flags.append(f'|e| converged at {fit.rate:.3g}/s, slower than the {theorem_rate:.3g}'
                     f'/s Theorem 1 predicts')
    return convergence


def _conditions(status, flags):
    """Return the margins of (27), (49), (59), the force limit and the faults over the steps."""
    faults = {FAULT_NAMES[code]: int(np.count_nonzero(status['fault'] == code))
              for code in FAULT_NAMES if code and np.any(status['fault'] == code)}
    # A step refused for a bad measurement reports no margins; one whose state left the model
    # domain reports zeta = 0 without evaluating it (an evaluated zeta is never exactly 0).
    measured = status['fault'] != FAULT_BAD_MEASUREMENT
    evaluated = (status['zeta'] != 0.0) | (status['fault'] == FAULT_ZETA)
    conditions = {
        'pressure_margin_min': float(np.min(status['pressure_margin'][measured],
                                            initial=math.inf)),
        'spool_margin_min': float(np.min(status['spool_margin'][measured], initial=math.inf)),
        'spool_margin_violated_fraction': float(np.mean(status['spool_margin'][measured] < 0.0)),
        'zeta_min': float(np.min(status['zeta'][evaluated], initial=math.inf)),
        'force_limited_fraction': float(np.mean(status['law_force'] != status['force'])),
        'fault_steps': faults,
    }
    if conditions['pressure_margin_min'] <= 0.0:
        flags.append(f'condition (27) violated: a chamber pressure reached PT or PS '
                     f'(margin {conditions["pressure_margin_min"]:.3g} of PS - PT)')
    if conditions['zeta_min'] <= 0.0:
        flags.append(f'zeta (49) not positive (min {conditions["zeta_min"]:.3g}): the law '
                     f'was singular')
    if conditions['spool_margin_min'] < 0.0:
        flags.append(f'condition (59) gamma |z| <= 1 violated on '
                     f'{100 * conditions["spool_margin_violated_fraction"]:.3g} % of the steps '
                     f'(min margin {conditions["spool_margin_min"]:.3g}; sufficient only)')
    if conditions['force_limited_fraction'] > 0.0:
        flags.append(f'the law asked for more than the solenoid force limit on '
                     f'{100 * conditions["force_limited_fraction"]:.3g} % of the steps: the '
                     f'reference or the load asks more than the valve can deliver')
    flags.extend(f'controller fault on {count} steps: {name}' for name, count in faults.items())
    return conditions


def _messages(record, settings, duration, flags):
    """Return the messages per topic and the ticks; flag what is missing or was lost."""
    messages = {name: {'count': count} for name, count in record.counts.items()}
    # Bags from before the settings topic have none: the parameter file stands in for it.
    flags.extend(f'no messages on {name}' for name, count in record.counts.items()
                 if not count and name != CONTROLLER_SETTINGS.name)
    stamped = {name: series.stamp for name, series in record.signals.items()
               if series.stamp is not None and series.stamp.size}
    if len(stamped) > 1:
        for name, unmatched in analysis.unmatched_stamps(stamped).items():
            messages[name]['unmatched_stamps'] = unmatched
            if unmatched:
                flags.append(f'{name}: {unmatched} plant ticks recorded on other sensor topics '
                             f'are missing')
    ticks = tick_accounting(stamped, settings, duration)
    if settings.time_mode == LOCKSTEP and ticks['missing_from_every_topic']:
        flags.append(f'{ticks["missing_from_every_topic"]} sensor ticks are missing from every '
                     f'sensor topic: {ticks["missing_spans"]}')
    if settings.time_mode == LOCKSTEP and ticks['expected'] is not None \
            and ticks['recorded'] < ticks['expected']:
        flags.append(f'{ticks["recorded"]} of the {ticks["expected"]} sensor ticks expected '
                     f'({duration_text(ticks)}) are in the bag')
    lost = {name: count for name, count in (record.lost or {}).items() if count}
    if any(name != DIAGNOSTICS.name for name in lost):
        flags.append('the recorder lost messages (the middleware reported them lost): '
                     + ', '.join(f'{name} {count}' for name, count in lost.items()))
    return messages, ticks


def _node_counters(record, flags):
    """Return each node's diagnostics counters; flag their alarms and any ERROR."""
    counters = {node: _counters(record.diagnostics.get(node, []))
                for node in (PLANT_NODE, CONTROLLER_NODE)}
    for node, alarms in ALARMS.items():
        for key, meaning in alarms.items():
            if counters[node].get(key, {}).get('during_trial'):
                flags.append(f'{meaning}: {counters[node][key]["during_trial"]:g} times during '
                             f'the trial')
    for name, entries in record.diagnostics.items():
        errors = {message for _, level, message, _ in entries if level == ord(ERROR)}
        flags.extend(f'{name} diagnostics at ERROR: {message}' for message in sorted(errors))
    return counters


def _counters(entries):
    """Numeric diagnostics values: the last, and the growth of those that never decrease.

    Counters and clocks (``watchdog_trips``, ``simulated_time [s]``) never decrease: their
    ``during_trial`` is the growth over the recording.  A value that does (a rate, a position)
    is a reading: ``min`` and ``max`` instead, as a difference of two readings means nothing.
    """
    keys = {key for _, _, _, values in entries for key in values}
    counters = {}
    for key in sorted(keys):
        try:
            values = np.array([float(values[key]) for _, _, _, values in entries
                               if key in values])
        except ValueError:
            continue  # not a number (state, law, problems)
        if np.all(np.diff(values) >= 0.0):
            counters[key] = {'last': values[-1], 'during_trial': values[-1] - values[0]}
        else:
            counters[key] = {'last': values[-1], 'min': values.min(), 'max': values.max()}
    return counters


# Plots -------------------------------------------------------------------------------------

def _span(record):
    """Return (first, last) [s] of the control run: every time plot's x range."""
    return record.time[0], record.time[-1]


def _figure(title, ylabel, span):
    """One time plot over ``span`` = (first, last) [s] of the control run."""
    figure, axes = pyplot.subplots(figsize=FIGURE_SIZE, layout='constrained')
    axes.set_title(title)
    axes.set_xlabel(TIME_LABEL)
    axes.set_ylabel(ylabel)
    axes.set_xlim(*span)
    axes.grid(True, alpha=0.3)
    return figure, axes


def _log_limits(axes, values, top):
    """Log axis from just below the 1st percentile of the positive ``values`` to ``top``."""
    positive = values[np.isfinite(values) & (values > 0.0)]
    if positive.size:
        axes.set_ylim(0.3 * np.percentile(positive, 1.0), 3.0 * max(top, np.max(positive)))


def _save(figure, axes, path):
    for each in np.atleast_1d(axes):
        if each.get_legend_handles_labels()[0]:
            each.legend(loc='best', fontsize='small')
    figure.savefig(path, dpi=DPI)
    pyplot.close(figure)
    return path


def _to_the_nanosecond(seconds):
    """Return times [s] rounded to the clocks' 1 ns.

    Values apart only by rounding (the periods of a lockstep run) then fall in one histogram
    bin: 100 bins over a range of 1e-19 s cannot be made.
    """
    return np.round(seconds, 9)


def plot(record, settings, results, output):
    """Write the PNG plots into ``output`` (one per function of ``PLOTS``); return their paths."""
    return [draw(record, settings, results, output) for draw in PLOTS]


def _plot_position(record, settings, results, output):
    """Plot the piston position against the reference."""
    status = record.status
    time, span = record.time, _span(record)
    signals = record.signals
    figure, axes = _figure('Piston position and reference', 'position x [mm]', span)
    axes.plot(time, 1e3 * status['reference_position'], label='reference $x_d$', lw=2.0)
    cylinder = signals['cylinder/position']
    axes.plot(cylinder.time, 1e3 * cylinder.value, '--', label='measured x (encoder)')
    return _save(figure, axes, output / 'position.png')


def _plot_tracking_error(record, settings, results, output):
    """Plot |e| on a log scale, the fitted envelope and, for a Theorem 1 law, the bound (58)."""
    status, model = record.status, settings.model
    time, span = record.time, _span(record)
    convergence, tracking = results['convergence'], results['tracking']
    error = np.abs(status['tracking_error'])
    bounded = bool(convergence.get('theorem_rate'))
    figure, axes = _figure('Tracking error |e| = |x_d - x|'
                           + (' and the bound of eq. (58)' if bounded else ''), '|e| [m]', span)
    axes.semilogy(time, error, lw=0.8, label='|e| (controller/status)')
    top = error[0]
    if bounded:
        bound = tracking_error_bound(model, settings.gains, status['tracking_error'][0],
                                     status['lyapunov'][0], time - time[0])
        axes.semilogy(time, bound, 'k--', label=f'eq. (58) bound, rate '
                      f'{convergence["theorem_rate"]:.0f}/s')
        top = max(top, bound[0])
    if convergence['fit']:
        fit = convergence['fit']
        window = (time >= fit['start']) & (time <= fit['end'])
        axes.semilogy(time[window], np.exp(fit['log_amplitude'] - fit['rate'] * time[window]),
                      'r:', lw=2.0, label=f'fitted envelope, rate {fit["rate"]:.0f}/s')
    axes.axhline(tracking['rms_settled'], color='g', lw=1.0,
                 label=f'RMS after the transient: {1e6 * tracking["rms_settled"]:.3g} µm')
    axes.axvline(tracking['transient_end'], color='grey', lw=0.8, ls='-.',
                 label=f'transient end {tracking["transient_end"]:.2f} s')
    _log_limits(axes, error, top)
    return _save(figure, axes, output / 'tracking_error.png')


def _plot_pressures(record, settings, results, output):
    """Plot the chamber pressures between PT and PS, condition (27)."""
    model = settings.model
    span = _span(record)
    signals = record.signals
    figure, axes = _figure('Chamber pressures and condition (27): PT < PP, PR < PS',
                           'pressure [MPa]', span)
    for name, label in (('cylinder/piston_pressure', 'piston side $P_P$'),
                        ('cylinder/rod_pressure', 'rod side $P_R$')):
        axes.plot(signals[name].time, 1e-6 * signals[name].value, lw=0.8, label=label)
    axes.axhline(1e-6 * model.supply_pressure, color='r', ls='--', label='supply $P_S$')
    axes.axhline(1e-6 * model.tank_pressure, color='b', ls='--', label='tank $P_T$')
    return _save(figure, axes, output / 'pressures.png')


def _plot_spool(record, settings, results, output):
    """Plot the spool position against +-1/gamma (59) and its stops."""
    model = settings.model
    span = _span(record)
    signals = record.signals
    figure, axes = _figure('Spool position and condition (59): |z| <= 1/gamma',
                           'spool position z [mm]', span)
    spool = signals['spool/position']
    axes.plot(spool.time, 1e3 * spool.value, lw=0.8, label='z (LVDT)')
    for sign in (1.0, -1.0):
        axes.axhline(sign * 1e3 / model.flow_smoothing, color='k', ls='--',
                     label='$\\pm 1/\\gamma$' if sign > 0 else None)
        axes.axhline(sign * 1e3 * model.spool_travel_limit, color='r', ls=':',
                     label='spool stops $\\pm z_{max}$' if sign > 0 else None)
    return _save(figure, axes, output / 'spool.png')


def _plot_force(record, settings, results, output):
    """Plot the force command against +-F_max, and the coil current."""
    model = settings.model
    span = _span(record)
    signals = record.signals
    figure, (force_axes, current_axes) = pyplot.subplots(
        2, 1, figsize=(FIGURE_SIZE[0], 1.4 * FIGURE_SIZE[1]), sharex=True, layout='constrained')
    force_axes.set_title('Solenoid force command and coil current')
    command = signals[FORCE_COMMAND.name]
    force_axes.plot(command.time, command.value, lw=0.8, label='force command u')
    for sign in (1.0, -1.0):
        force_axes.axhline(sign * model.solenoid_force_limit, color='r', ls='--',
                           label='$\\pm F_{max}$' if sign > 0 else None)
    force_axes.set_ylabel('force [N]')
    current = signals['solenoid/current']
    current_axes.plot(current.time, current.value, lw=0.8, color='tab:purple',
                      label='coil current i')
    current_axes.set_ylabel('current [A]')
    current_axes.set_xlabel(TIME_LABEL)
    current_axes.set_xlim(*span)
    for each in (force_axes, current_axes):
        each.grid(True, alpha=0.3)
    return _save(figure, (force_axes, current_axes), output / 'force.png')


def _plot_lyapunov(record, settings, results, output):
    """Plot V (60) against V(0) exp(-2 mu t)."""
    status = record.status
    time, span = record.time, _span(record)
    convergence = results['convergence']
    figure, axes = _figure('Lyapunov function V of eq. (60), weighted', 'V [J]', span)
    lyapunov = np.where(status['lyapunov'] > 0.0, status['lyapunov'], np.nan)  # 0: not run
    axes.semilogy(time, lyapunov, lw=0.8, label='V (steps where the law ran)')
    if convergence.get('theorem_rate'):
        mu = convergence['mu']
        axes.semilogy(time, status['lyapunov'][0] * np.exp(-2.0 * mu * (time - time[0])), 'k--',
                      label=f'V(0) exp(-2 mu t), mu = {mu:.0f}/s')
    _log_limits(axes, lyapunov, status['lyapunov'][0])
    return _save(figure, axes, output / 'lyapunov.png')


def _plot_timing(record, settings, results, output):
    """Plot the loop's periods, latencies and compute times."""
    status = record.status
    figure, (period_axes, latency_axes) = pyplot.subplots(
        1, 2, figsize=FIGURE_SIZE, layout='constrained')
    figure.suptitle('Control-loop timing (controller/status)')
    period_axes.hist(1e3 * _to_the_nanosecond(status['period'][1:]), bins=100, log=True)
    period_axes.axvline(1e3 * settings.control_period, color='k', ls='--', label='nominal')
    period_axes.set_xlabel('period between control steps [ms]')
    period_axes.set_ylabel('steps')
    latency = 1e6 * _to_the_nanosecond(status['sensor_latency'])
    compute_time = 1e6 * _to_the_nanosecond(status['compute_time'])
    bins = np.histogram_bin_edges(np.concatenate([latency, compute_time]), bins=100)
    latency_axes.hist(latency, bins=bins, log=True, color='tab:orange',
                      label='sensor to command latency')
    latency_axes.hist(compute_time, bins=bins, log=True, color='tab:green', alpha=0.7,
                      label='step compute time')
    latency_axes.set_xlabel('time [µs]')
    for each in (period_axes, latency_axes):
        each.grid(True, alpha=0.3)
    return _save(figure, (period_axes, latency_axes), output / 'timing.png')


PLOTS = (_plot_position, _plot_tracking_error, _plot_pressures, _plot_spool, _plot_force,
         _plot_lyapunov, _plot_timing)


def write_report(bag, output=None, params_file=None, namespace='/', plots=True,
                 incomplete=None, duration=None):
    """Read ``bag``, analyse it, write report.json and (unless not ``plots``) the plots.

    ``incomplete``: why the trial ended early (None for a complete one), reported as
    ``incomplete`` in the JSON and as the summary's last line.  ``duration`` [s]: the trial's,
    for the ticks expected.  Returns the results dict.
    """
    return report_record(read_bag(bag, namespace), bag, output, params_file, plots, incomplete,
                         duration)


def report_folder(bag, output=None):
    """Return the folder for the report of ``bag``: ``output``, else the bag's parent."""
    return Path(output) if output is not None else Path(bag).resolve().parent


def report_record(record, bag, output=None, params_file=None, plots=True, incomplete=None,
                  duration=None):
    """:func:`write_report` for a TrialRecord already read from ``bag``."""
    bag = Path(bag)
    output = report_folder(bag, output)
    output.mkdir(parents=True, exist_ok=True)
    if params_file is not None:
        settings = trial_settings(Path(params_file).read_text(), str(params_file))
    elif record.parameters_text is not None:
        settings = trial_settings(record.parameters_text, 'stored in the bag')
    else:
        default = config_file()
        settings = trial_settings(default.read_text(), f'{default} (default configuration)')
    if record.settings:  # what the controller resolved: the law and gains that ran
        settings = settings_from_values(record.settings[0][2],
                                        f'{CONTROLLER_SETTINGS.name} in the bag', settings.text)
    if settings.time_mode == LOCKSTEP:
        record = in_simulated_time(record)
    results = analyse(record, settings, duration)
    # After the start-up settings: the changes, and the settings a controller that started
    # again published (nothing changed).
    restarts = [reference_time for reference_time, changed, _ in record.settings[1:]
                if not changed]
    results['settings'] = {'source': settings.source, 'restarts': restarts, 'changes': [
        {'time': reference_time, 'parameters': {name: parameters[name] for name in changed}}
        for reference_time, changed, parameters in record.settings[1:] if changed]}
    results['flags'].extend(f'the controller started again (its settings published anew at '
                            f'reference time {time:.3f} s)' for time in restarts)
    results.update(_finite(time_base(record, settings)))
    results['flags'].extend(
        f'the runtime change at {time:.3f} s made the reference x_d jump {1e3 * jump:+.3g} mm '
        f'(the tracking error jumps with it)'
        for time, jump in results['offline_twin']['reference_jumps']
        if abs(jump) > REFERENCE_JUMP_FLAG)
    results['pressure_reference'] = {
        'on_the_wire': 'absolute' if record.ambient_pressure else 'gauge',
        'ambient_pressure': record.ambient_pressure}
    results['bag'] = str(bag)
    results['incomplete'] = incomplete
    results['plots'] = ([str(path) for path in plot(record, settings, results, output)]
                        if plots else [])
    (output / 'report.json').write_text(json.dumps(results, indent=2) + '\n')
    return results


def in_simulated_time(record):
    """Return the record of a lockstep trial on simulated time, 0 at the first status.

    Each status is placed at its reference time (the tick it answers, the reference clock
    having started at t = 0) and each stamped sample at its stamp, exactly, whatever order and
    delay they reached the recorder with; unstamped topics keep their log times.  A record
    whose reference clock started over (a controller restart) is returned as it is.
    """
    ticks = record.status['time']
    if len(ticks) < 2 or np.any(np.diff(ticks) <= 0.0):
        return record
    origin = ticks[0]
    signals = {name: series if series.stamp is None else replace(
        series, time=series.stamp * 1e-9 - origin) for name, series in record.signals.items()}
    return replace(record, time=ticks - origin, signals=signals)


def real_time_factor(record):
    """Return simulated seconds per wall second over the trial, from the plant diagnostics."""
    entries = [(float(values['simulated_time [s]']), float(values['wall_time [s]']))
               for _, _, _, values in record.diagnostics.get(PLANT_NODE, [])
               if 'wall_time [s]' in values and float(values['simulated_time [s]']) > 0.0]
    if len(entries) < 2 or entries[-1][1] <= entries[0][1]:
        return None
    return (entries[-1][0] - entries[0][0]) / (entries[-1][1] - entries[0][1])


def time_base(record, settings):
    """``time_mode``, ``real_time_factor`` and, in lockstep, the ``offline_twin`` comparison.

    A lockstep trial must equal the offline simulation of its parameter file step for step;
    in wall mode the twin's values are None (the loop there runs on the machine's timing).
    """
    twin = {'steps': None, 'max_force_difference': None, 'max_error_difference': None,
            'reference_jumps': []}
    if settings.time_mode == LOCKSTEP:
        comparison = offline_twin(settings.text, record.status,
                                  [change for change in record.settings[1:] if change[1]])
        twin = {key: comparison[key] for key in twin}
    return {'time_mode': settings.time_mode, 'real_time_factor': real_time_factor(record),
            'offline_twin': twin}


def summary_lines(results):
    """Return the summary for the terminal, a few lines."""
    tracking, convergence, timing = (results['tracking'], results['convergence'],
                                     results['timing'])

    def micro(value):
        return 'n/a' if value is None else f'{1e6 * value:.3g} µm'

    def rate(value):
        return 'n/a' if value is None else f'{value:.3g}/s'

    def times(spread):
        return '/'.join('n/a' if spread[k] is None else f'{1e6 * spread[k]:.0f}'
                        for k in ('p50', 'p99', 'max'))

    lines = [
        f'law {results["law"]}, {tracking["duration"]:.2f} s of control, parameters: '
        f'{results["params_source"]}',
        f'tracking error: RMS {micro(tracking["rms"])}, max {micro(tracking["max"])}; after '
        f'{tracking["transient_end"]:.2f} s: RMS {micro(tracking["rms_settled"])}, max '
        f'{micro(tracking["max_settled"])}',
        f'convergence: fitted {rate(convergence["fitted_rate"])}, Theorem 1 '
        f'{rate(convergence.get("theorem_rate"))}',
        f'conditions: (27) margin min {results["conditions"]["pressure_margin_min"]:.3g}, '
        f'(59) margin min {results["conditions"]["spool_margin_min"]:.3g}, zeta min '
        f'{results["conditions"]["zeta_min"]:.3g}',
        f'loop: {timing["rate"] or math.nan:.1f} Hz, period jitter '
        f'{1e6 * (timing["jitter"] or math.nan):.0f} µs, {timing["missed_periods"]} missed; '
        f'latency p50/p99/max {times(timing["sensor_latency"])} µs; step '
        f'{times(timing["compute_time"])} µs',
    ]
    lines += [f'runtime change at {change["time"]:.3f} s: ' + ', '.join(
        f'{name} = {value!r}' for name, value in change['parameters'].items())
        for change in results['settings']['changes']]
    ticks = results['ticks']
    lost = results['recorder_lost']
    lines.append(
        f'ticks: {"?" if ticks["expected"] is None else ticks["expected"]} expected, '
        f'{ticks["recorded"]} recorded, {ticks["missing_from_every_topic"]} missing from every '
        f'sensor topic; recorder lost: ' + ('n/a' if lost is None else ', '.join(
            f'{name} {count}' for name, count in lost.items() if count) or 'nothing'))
    twin = results['offline_twin']
    factor = results['real_time_factor']
    lines.append(f'time: {results["time_mode"]}, real-time factor '
                 f'{"n/a" if factor is None else f"{factor:.3g}"}' + (
                     f'; offline twin: {twin["steps"]} steps, max difference '
                     f'{twin["max_force_difference"]:.3g} N in force, '
                     f'{twin["max_error_difference"]:.3g} m in tracking error'
                     if twin['steps'] is not None else ''))
    lines += [f'FLAG: {flag}' for flag in results['flags']] or ['no flags']
    if results.get('incomplete'):
        lines.append(f'INCOMPLETE: the trial ended early ({results["incomplete"]}); this '
                     f'reports what the bag holds')
    return lines


def main(args=None):
    """Command line (the module docstring has the usage)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('bag', type=Path, help='rosbag2 bag directory (or .mcap file)')
    parser.add_argument('--output', '-o', type=Path,
                        help='folder for report.json and the plots (default: next to the bag)')
    parser.add_argument('--params-file', type=Path,
                        help='parameter file the nodes ran with (default: the one stored in '
                             'the bag, else the default configuration)')
    parser.add_argument('--namespace', default='/',
                        help='namespace the trial topics were recorded under (default: /)')
    parser.add_argument('--no-plots', action='store_true',
                        help='write report.json only (the plots take most of the time)')
    options = parser.parse_args(args)
    require_bag(parser, options.bag)
    try:
        results = write_report(options.bag, options.output, options.params_file,
                               options.namespace, plots=not options.no_plots)
    except ValueError as error:
        parser.exit(1, f'report: {error}\n')
    print('\n'.join(summary_lines(results)))
    print(f'report: {report_folder(options.bag, options.output) / "report.json"} and '
          f'{len(results["plots"])} plots')


if __name__ == '__main__':
    main()
