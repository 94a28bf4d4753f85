"""The report on synthetic trial bags written with rosbags: numbers, flags, settings, plots."""

from dataclasses import replace
import json
import math

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
import yaml

from hydro_backstepping.core.backstepping import BacksteppingGains
from hydro_backstepping.core.conditions import tracking_error_rate
from hydro_backstepping.core.control_loop import STATUS_FIELDS
from hydro_backstepping.core.laws import DEFAULT_LAW
from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.core.tracking_controller import FAULT_DOMAIN, FAULT_NAMES
from hydro_backstepping.nodes.diagnostics import value_text
from hydro_backstepping.nodes.settings_topic import decode_settings, settings_message
from hydro_backstepping.nodes.topics import (
    CUSTOM_DATA_PARAMETERS,
    CUSTOM_DATA_PARAMETERS_EARLIER,
    DIAGNOSTICS,
    TRIAL_TOPICS,
)
from hydro_backstepping.tools import report
from hydro_backstepping.tools.installed_files import config_file
from hydro_backstepping.tools.report import (
    TYPESTORE,
    Series,
    TrialRecord,
    in_simulated_time,
    main,
    node_parameters,
    read_bag,
    settings_from_values,
    trial_settings,
    write_report,
)

PERIOD = 1e-3  # [s]
START_NS = 1_700_000_000_000_000_000  # receive time of the first status message [ns]
DECAY_RATE = 40.0  # [1/s] of the synthetic transient
TYPES = TYPESTORE.types


def status_rows(duration=3.0):
    """Status columns of a run whose error decays at DECAY_RATE onto a 2 um ripple."""
    time = np.arange(0.0, duration, PERIOD)
    columns = {name: np.zeros_like(time) for name in STATUS_FIELDS}
    reference = 0.15 + 0.05 * np.sin(2.0 * math.pi * 0.5 * time)
    error = (3e-3 * np.exp(-DECAY_RATE * time) * np.cos(2.0 * math.pi * 9.0 * time)
             + 2e-6 * np.sin(2.0 * math.pi * 1.3 * time))
    columns.update(
        time=time, reference_position=reference, estimated_position=reference - error,
        tracking_error=error, lyapunov=1e-2 * np.exp(-2.0 * DECAY_RATE * time) + 1e-9,
        zeta=np.full_like(time, 0.8), pressure_margin=0.3 + 0.1 * np.sin(time),
        spool_margin=0.5 - 0.7 * np.abs(np.sin(2.0 * math.pi * time)),  # below 0 at times
        force=5.0 * np.sin(time), period=np.full_like(time, PERIOD),
        compute_time=np.full_like(time, 60e-6), sensor_latency=np.full_like(time, 300e-6))
    columns['law_force'] = columns['force'].copy()
    columns['law_force'][2000:2003] = 80.0  # three steps beyond the 60 N limit
    columns['force'][2000:2003] = 60.0
    columns['fault'][[1000, 1001]] = FAULT_DOMAIN
    columns['period'][[500, 1500, 2500]] = 2.2e-3  # three missed periods
    return columns


def header(stamp_ns):
    return TYPES['std_msgs/msg/Header'](
        TYPES['builtin_interfaces/msg/Time'](*divmod(stamp_ns, 1_000_000_000)), '')


def diagnostics_message(name, values, level=0):
    status = TYPES['diagnostic_msgs/msg/DiagnosticStatus'](
        level, name, 'running', 'test',
        [TYPES['diagnostic_msgs/msg/KeyValue'](key, value_text(value))
         for key, value in values.items()])
    return TYPES['diagnostic_msgs/msg/DiagnosticArray'](header(0), [status])


def write_trial_bag(path, columns, namespace='', parameters=None, dropped=(),
                    storage=StoragePlugin.MCAP, extra_topics=False, ambient_pressure=None,
                    parameters_key=CUSTOM_DATA_PARAMETERS):
    """Write a bag of every trial topic as the nodes would publish them, 1 kHz.

    ``dropped`` are tick indices missing from cylinder/piston_pressure alone.  With an
    ``ambient_pressure`` [Pa] the pressures are written absolute and controller/settings
    says so; without, they are gauge and there are no settings (an older bag).  Returns the
    bag path.
    """
    writer = Writer(path, version=9, storage_plugin=storage)
    if parameters is not None:
        writer.set_custom_data(parameters_key, parameters)
    with writer:
        connections = {t.name: writer.add_connection(t.path(namespace or '/'), t.type,
                                                     typestore=TYPESTORE)
                       for t in TRIAL_TOPICS}
        if extra_topics:  # what `ros2 bag record -a` adds
            rosout = writer.add_connection('/rosout', 'rcl_interfaces/msg/Log',
                                           typestore=TYPESTORE)
            writer.write(rosout, START_NS, TYPESTORE.serialize_cdr(
                TYPES['rcl_interfaces/msg/Log'](TYPES['builtin_interfaces/msg/Time'](0, 0), 20,
                                                'plant', 'hello', '', '', 0), rosout.msgtype))

        def write(name, receive_ns, msg):
            connection = connections[name]
            writer.write(connection, receive_ns,
                         TYPESTORE.serialize_cdr(msg, connection.msgtype))

        if ambient_pressure is not None:
            write('controller/settings', START_NS, TYPES['std_msgs/msg/String'](
                settings_message({'ambient_pressure': ambient_pressure}, 0.0).data))
        label = ','.join(STATUS_FIELDS)
        layout = TYPES['std_msgs/msg/MultiArrayLayout'](
            [TYPES['std_msgs/msg/MultiArrayDimension'](label, len(label), len(label))], 0)
        rows = np.column_stack([columns[name] for name in STATUS_FIELDS])
        for index, row in enumerate(rows):
            tick_ns = START_NS + index * 1_000_000
            x = columns['estimated_position'][index]
            sensor_ns = tick_ns - 300_000
            for name, joint, value in (('spool/position', 'spool', 1e-4),
                                       ('cylinder/position', 'cylinder', x)):
                write(name, sensor_ns, TYPES['sensor_msgs/msg/JointState'](
                    header(sensor_ns), [joint], np.array([value]), np.array([]), np.array([])))
            for name, value in (('cylinder/piston_pressure', 3e6),
                                ('cylinder/rod_pressure', 3.2e6)):
                if name == 'cylinder/piston_pressure' and index in dropped:
                    continue
                write(name, sensor_ns, TYPES['sensor_msgs/msg/FluidPressure'](
                    header(sensor_ns), value + (ambient_pressure or 0.0), 1e8))
            write('solenoid/current', sensor_ns, TYPES['std_msgs/msg/Float64'](0.2))
            write('solenoid/force_command', tick_ns,
                  TYPES['std_msgs/msg/Float64'](columns['force'][index]))
            write('controller/status', tick_ns,
                  TYPES['std_msgs/msg/Float64MultiArray'](layout, row.copy()))
            if index % 100 == 0:
                write(DIAGNOSTICS.name, tick_ns, diagnostics_message(
                    'hydraulic_plant', {'watchdog_trips': 1 + 2 * (index >= 2000),
                                        'rejected_non_finite': 0,
                                        'commands_received': index, 'watchdog_active': False}))
                write(DIAGNOSTICS.name, tick_ns, diagnostics_message(
                    '/backstepping_controller: control loop', {'late_periods': 3 * (index >= 2600),
                                                'state': 'running'}))
    return path


def parameters_text(law='backstepping', alpha=None):
    document = yaml.safe_load(config_file().read_text())
    controller = {'law': law, 'control_rate': 1000.0}
    if alpha is not None:
        controller['backstepping'] = {'alpha': alpha}
    document['backstepping_controller'] = {'ros__parameters': controller}
    return yaml.safe_dump(document)


@pytest.fixture(scope='module')
def columns():
    return status_rows()


@pytest.fixture(scope='module')
def trial(tmp_path_factory, columns):
    """Return a synthetic trial bag with its parameter file stored, and the report on it."""
    folder = tmp_path_factory.mktemp('trial')
    bag = write_trial_bag(folder / 'bag', columns, parameters=parameters_text(alpha=30.0),
                          dropped=(1200, 1201))
    return bag, write_report(bag)


def test_rms_and_max_error_equal_those_of_the_recorded_arrays(trial, columns):
    """The report's RMS is sqrt(mean(e^2)) of what the bag holds, read back independently."""
    bag, results = trial
    record = read_bag(bag)
    np.testing.assert_array_equal(record.status['tracking_error'], columns['tracking_error'])
    error = columns['tracking_error']
    assert results['tracking']['rms'] == pytest.approx(math.sqrt(np.mean(error ** 2)), rel=1e-12)
    assert results['tracking']['max'] == pytest.approx(np.max(np.abs(error)), rel=1e-12)
    settled = error[columns['time'] >= results['tracking']['transient_end']]
    assert results['tracking']['rms_settled'] == pytest.approx(
        math.sqrt(np.mean(settled ** 2)), rel=1e-12)
    assert results['tracking']['duration'] == pytest.approx(2.999)


def test_transient_fit_and_theorem_rate_from_the_stored_parameters(trial, columns):
    """The 40/s decay is measured; Theorem 1's rate comes from alpha = 30/s of the bag's file.

    The envelope of a 9 Hz oscillation is a staircase, so the fit is within 10 %.  It beats
    the 30/s the theorem promises: no convergence flag.
    """
    _, results = trial
    convergence = results['convergence']
    assert convergence['fitted_rate'] == pytest.approx(DECAY_RATE, rel=0.1)
    model = default_model()
    gains = BacksteppingGains.from_rates(model, alpha=30.0)
    assert convergence['theorem_rate'] == tracking_error_rate(model, gains) == 30.0
    assert results['params_source'] == 'stored in the bag'
    assert not any('converged' in flag for flag in results['flags'])


def test_a_bag_recorded_before_the_parameter_file_had_its_own_key_still_gives_it(tmp_path,
                                                                               columns):
    text = parameters_text(alpha=30.0)
    bag = write_trial_bag(tmp_path / 'bag', columns, parameters=text,
                          parameters_key=CUSTOM_DATA_PARAMETERS_EARLIER)
    assert read_bag(bag).parameters_text == text


def test_flags_name_every_violation_and_nothing_else(trial):
    _, results = trial
    flags = results['flags']
    expected = [
        'condition (59)',  # the spool margin dips below 0
        'the law asked for more than the solenoid force limit on 0.1 % of the steps',
        f'controller fault on 2 steps: {FAULT_NAMES[FAULT_DOMAIN]}',
        '3 control periods missed',
        'cylinder/piston_pressure: 2 plant ticks',
        'plant command watchdog tripped: 2 times',  # 1 before the trial, 3 at the end
    ]
    assert len(flags) == len(expected), flags
    for start, flag in zip(expected, flags, strict=True):
        assert flag.startswith(start), (start, flag)
    conditions = results['conditions']
    assert conditions['pressure_margin_min'] == pytest.approx(0.3)  # sin >= 0 on [0, 3 s)
    assert conditions['spool_margin_min'] == pytest.approx(0.5 - 0.7, abs=1e-6)
    assert conditions['zeta_min'] == pytest.approx(0.8)
    assert conditions['force_limited_fraction'] == pytest.approx(3 / 3000)
    assert results['controller']['late_periods'] == {'last': 3.0, 'during_trial': 3.0}
    assert results['plant']['commands_received']['last'] == 2900.0


def test_timing_and_message_counts(trial):
    _, results = trial
    timing = results['timing']
    assert timing['missed_periods'] == 3
    assert timing['sensor_latency'] == {'p50': pytest.approx(300e-6), 'p99': pytest.approx(300e-6),
                                        'max': pytest.approx(300e-6)}
    assert timing['rate'] == pytest.approx(1.0 / (PERIOD + 3 * 1.2e-3 / 2999), rel=1e-9)
    messages = results['messages']
    assert messages['controller/status'] == {'count': 3000}
    assert messages['cylinder/piston_pressure'] == {'count': 2998, 'unmatched_stamps': 2}
    assert messages['cylinder/rod_pressure'] == {'count': 3000, 'unmatched_stamps': 0}
    assert messages[DIAGNOSTICS.name] == {'count': 60}


def test_report_json_and_plots_are_written_next_to_the_bag(trial):
    bag, results = trial
    saved = json.loads((bag.parent / 'report.json').read_text())
    assert saved == results
    names = sorted(path.rsplit('/', 1)[-1] for path in results['plots'])
    assert names == ['force.png', 'lyapunov.png', 'position.png', 'pressures.png', 'spool.png',
                     'timing.png', 'tracking_error.png']
    for path in results['plots']:
        with open(path, 'rb') as png:
            assert png.read(8) == b'\x89PNG\r\n\x1a\n'


def test_pressures_read_gauge_from_an_absolute_bag_and_from_an_older_gauge_one(tmp_path,
                                                                              columns):
    short = {name: values[:300] for name, values in columns.items()}
    old = read_bag(write_trial_bag(tmp_path / 'old', short))
    new_bag = write_trial_bag(tmp_path / 'new', short, ambient_pressure=101325.0)
    new = read_bag(new_bag)
    assert (old.ambient_pressure, new.ambient_pressure) == (0.0, 101325.0)
    for name, gauge in (('cylinder/piston_pressure', 3e6), ('cylinder/rod_pressure', 3.2e6)):
        assert np.all(old.signals[name].value == gauge)
        assert np.all(new.signals[name].value == gauge)
    assert write_report(new_bag, plots=False)['pressure_reference'] == {
        'on_the_wire': 'absolute', 'ambient_pressure': 101325.0}


def test_periods_apart_only_by_rounding_are_plotted(tmp_path):
    """A lockstep run: every period 1 ms but for the last bit of the float."""
    columns = status_rows()
    columns['period'] = PERIOD + np.resize([0.0, 2.2e-19, -2.2e-19], len(columns['time']))
    bag = write_trial_bag(tmp_path / 'bag', columns, parameters=parameters_text())
    assert any(path.endswith('timing.png') for path in write_report(bag)['plots'])


@pytest.mark.parametrize('storage', [StoragePlugin.MCAP, StoragePlugin.SQLITE3])
def test_a_bag_as_ros2_bag_record_makes_it(tmp_path, columns, storage, capsys):
    """Namespaced topics, other topics besides, no stored parameters, MCAP or sqlite3.

    --params-file and --namespace give what the recorder's bag has built in; --no-plots
    writes report.json alone.
    """
    bag = write_trial_bag(tmp_path / 'recorded', columns, namespace='/rig1', storage=storage,
                          extra_topics=True)
    params = tmp_path / 'params.yaml'
    params.write_text(parameters_text(law='pid'))
    main([str(bag), '--namespace', '/rig1', '--params-file', str(params),
          '--output', str(tmp_path / 'out'), '--no-plots'])
    assert [path.name for path in (tmp_path / 'out').iterdir()] == ['report.json']
    results = json.loads((tmp_path / 'out' / 'report.json').read_text())
    assert results['law'] == 'pid'
    assert results['convergence']['theorem_rate'] is None  # Theorem 1 is about backstepping
    assert results['params_source'] == str(params)
    assert results['tracking']['rms'] == pytest.approx(
        math.sqrt(np.mean(columns['tracking_error'] ** 2)), rel=1e-12)
    printed = capsys.readouterr().out
    assert 'tracking error: RMS' in printed
    assert f'report: {tmp_path / "out" / "report.json"} and 0 plots' in printed


def default_model():
    """Return the model of the default configuration's shared section (not its clock)."""
    shared = yaml.safe_load(config_file().read_text())['/**']['ros__parameters']
    return ModelParameters.from_mapping(
        {name: value for name, value in shared.items()
         if name in ModelParameters.__dataclass_fields__})


def test_without_stored_or_given_parameters_the_default_configuration_is_used(tmp_path, columns):
    bag = write_trial_bag(tmp_path / 'bag', columns)
    results = write_report(bag, tmp_path / 'out', plots=False)
    assert results['params_source'].endswith('(default configuration)')
    assert results['law'] == DEFAULT_LAW  # the default rig's, at 1 kHz
    assert results['convergence']['theorem_rate'] is None  # not a law Theorem 1 is about


def test_missing_status_topic_is_an_error_that_names_the_namespace(tmp_path, columns, capsys):
    bag = write_trial_bag(tmp_path / 'bag', columns, namespace='/rig1')
    with pytest.raises(SystemExit) as ended:
        main([str(bag)])
    assert ended.value.code == 1
    error = capsys.readouterr().err
    assert 'no /controller/status messages' in error and '--namespace' in error


@pytest.mark.parametrize('make', [lambda bag: bag.mkdir(), lambda bag: bag.write_text('bag')],
                         ids=['empty folder', 'a file'])
def test_no_readable_bag_is_an_error_that_says_so(tmp_path, make, capsys):
    bag = tmp_path / 'bag'
    make(bag)
    with pytest.raises(SystemExit) as ended:
        main([str(bag)])
    assert ended.value.code == 1
    error = capsys.readouterr().err
    assert f'{bag} is not a readable rosbag2 bag' in error and 'Traceback' not in error


def test_node_parameters_merge_the_wildcard_section_then_the_node_section():
    document = yaml.safe_load("""
/**:
  ros__parameters: {load_mass: 20.0, law: pid}
backstepping_controller:
  ros__parameters:
    law: backstepping
    backstepping: {alpha: 100.0, k2: 300.0}
    backstepping.k3: 400.0
hydraulic_plant:
  ros__parameters: {load_mass: 99.0}
""")
    assert node_parameters(document, 'backstepping_controller') == {
        'load_mass': 20.0, 'law': 'backstepping', 'backstepping.alpha': 100.0,
        'backstepping.k2': 300.0, 'backstepping.k3': 400.0}


def test_the_gains_default_to_the_model_and_take_each_given_parameter_as_the_node_does():
    model = ModelParameters()
    assert settings_from_values({}, 'test').gains == BacksteppingGains.default(model)
    heavy = settings_from_values({'load_mass': 80.0}, 'test')
    assert heavy.gains == BacksteppingGains.default(heavy.model)  # the model's, not the default's
    given = settings_from_values({'backstepping.k1': 3000.0, 'backstepping.k4': 90.0,
                                  'backstepping.coupling_spool': 150.0}, 'test').gains
    default = BacksteppingGains.default(model)
    assert given.k1 == 3000.0 and given.k4 == 90.0
    assert given.spool_weight == pytest.approx(default.force_weight / 150.0 ** 2, rel=1e-12)
    assert (given.alpha, given.k2, given.k3) == (default.alpha, default.k2, default.k3)
    with pytest.raises(ValueError, match=r'k1.*-1.*outside'):
        settings_from_values({'backstepping.k1': -1.0}, 'test')
    paper = settings_from_values({'law': 'backstepping_paper'}, 'test').gains
    assert paper == default.paper_form()


def test_a_lockstep_record_is_put_on_simulated_time_by_its_stamps():
    """Log times that lag (a recorder that caught up) do not move a sample off its tick."""
    ticks = np.arange(5) * 1e-3
    lagging = np.array([0.0, 0.0, 0.3, 0.3, 0.301])  # log times [s]
    stamped = Series(lagging, np.zeros(5), np.arange(5) * 1_000_000)
    unstamped = Series(lagging, np.zeros(5))
    record = TrialRecord(lagging, {'time': ticks}, {'stamped': stamped, 'current': unstamped},
                         {}, {})
    simulated = in_simulated_time(record)
    assert np.array_equal(simulated.time, ticks)
    assert np.allclose(simulated.signals['stamped'].time, ticks, rtol=0.0, atol=1e-15)
    assert simulated.signals['current'] is unstamped
    restarted = TrialRecord(lagging, {'time': np.array([0.0, 1e-3, 0.0, 1e-3, 2e-3])}, {}, {},
                            {})
    assert in_simulated_time(restarted) is restarted


def test_a_reference_beyond_the_rig_is_flagged_from_the_parameters():
    """The report rebuilds the reference the controller ran and checks it as the node does."""
    document = yaml.safe_load(config_file().read_text())
    controller = document['backstepping_controller']['ros__parameters']
    assert trial_settings(yaml.safe_dump(document), 'test').rig_problems() == []
    controller['reference']['frequency'] = 1.3  # 0.41 m/s, more than the rig gives
    problems = trial_settings(yaml.safe_dump(document), 'test').rig_problems()
    assert len(problems) == 1 and 'of what the valve can give' in problems[0]
    controller['reference']['frequency'] = 1.0
    document['/**']['ros__parameters']['control_rate'] = 250.0
    assert trial_settings(yaml.safe_dump(document), 'test').rig_problems() == []  # the PID's
    controller['law'] = 'backstepping'
    problems = trial_settings(yaml.safe_dump(document), 'test').rig_problems()
    assert len(problems) == 1 and problems[0].startswith('law backstepping at 250 Hz inverts')


def test_a_reading_that_falls_gets_its_range_not_a_growth():
    """A rate that fell is no -603 Hz: only values that never decrease are differenced."""
    entries = [(0.0, 0, 'ok', {'achieved_rate [Hz]': '1000.0', 'watchdog_trips': '1'}),
               (1.0, 0, 'ok', {'achieved_rate [Hz]': '397.0', 'watchdog_trips': '4'})]
    counters = report._counters(entries)
    assert counters['achieved_rate [Hz]'] == {'last': 397.0, 'min': 397.0, 'max': 1000.0}
    assert counters['watchdog_trips'] == {'last': 4.0, 'during_trial': 3.0}


def test_settings_published_anew_by_a_restarted_controller_are_a_restart_not_a_change(
        tmp_path, columns):
    bag = write_trial_bag(tmp_path / 'bag', columns, parameters=parameters_text())
    values = {'law': 'backstepping', 'control_rate': 1000.0}
    record = replace(read_bag(bag), settings=(
        (0.0, [], values), (1.5, ['law'], dict(values, law='pid')), (0.0, [], values)))
    results = report.report_record(record, bag, tmp_path / 'out', plots=False)
    assert results['settings']['changes'] == [{'time': 1.5, 'parameters': {'law': 'pid'}}]
    assert results['settings']['restarts'] == [0.0]
    assert any(flag.startswith('the controller started again') for flag in results['flags'])
    lines = report.summary_lines(results)
    assert [line for line in lines if line.startswith('runtime change')] == [
        "runtime change at 1.500 s: law = 'pid'"]


def test_settings_are_standard_json_with_the_unknown_ranges_given_back():
    """A value that is no finite number goes as a string, so any JSON reader reads the topic."""
    data = settings_message({'pressure_range_high': math.inf, 'pressure_range_low': -math.inf,
                             'reference.phases': [0.0, math.nan], 'law': 'pid'}, 1.5).data

    def refuse(constant):
        raise ValueError(f'not JSON: {constant}')

    json.loads(data, parse_constant=refuse)
    time, changed, parameters = decode_settings(data)
    assert (time, changed, parameters['law']) == (1.5, [], 'pid')
    assert parameters['pressure_range_high'] == math.inf
    assert parameters['pressure_range_low'] == -math.inf
    assert parameters['reference.phases'][0] == 0.0
    assert math.isnan(parameters['reference.phases'][1])
