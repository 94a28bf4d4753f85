"""Identification: the core on simulated rigs, the identify tool on a bag, the benchmark."""

import math

import numpy as np
import pytest
from rosbags.rosbag2 import Writer
import yaml

from benchmarks import identification as benchmark
from hydro_backstepping.core.control_loop import STATUS_FIELDS
from hydro_backstepping.core.model_parameters import ModelParameters
from hydro_backstepping.core.reference import Sine
from hydro_backstepping.core.tracking_controller import ControllerStatus
from hydro_backstepping.nodes.topics import CUSTOM_DATA_PARAMETERS, PLANT_NODE, TRIAL_TOPICS
from hydro_backstepping.sim.identification import (
    MODEL_ESTIMATES,
    Estimate,
    Identification,
    IdentificationOptions,
    RigRecord,
    identify,
)
from hydro_backstepping.sim.plant import PistonFriction, PlantOptions, PlantTruth
from hydro_backstepping.sim.simulation import simulate
from hydro_backstepping.tools.engine import Engine
from hydro_backstepping.tools.identify import identified_parameters, main
from hydro_backstepping.tools.installed_files import config_file
from hydro_backstepping.tools.report import TYPESTORE
from hydro_backstepping.tools.twin import build_twin, node_parameters

TYPES = TYPESTORE.types
START_NS = 1_700_000_000_000_000_000
TRUTH = {'piston_flow_gain': 1.1, 'rod_flow_gain': 0.9, 'bulk_modulus': 0.8, 'load_mass': 1.15,
         'internal_leakage': 2.0, 'external_leakage': 0.5}
FRICTION = {'coulomb': 150.0, 'breakaway': 250.0, 'stribeck_velocity': 0.01}


def excitation_parameters():
    """Return the default configuration with an excitation reference and a plant off the model."""
    document = yaml.safe_load(config_file().read_text())
    document[PLANT_NODE]['ros__parameters'].update(truth=dict(TRUTH), friction=dict(FRICTION))
    document['backstepping_controller']['ros__parameters']['reference'] = {
        'kind': 'excitation'}
    document['/**']['ros__parameters']['time_mode'] = 'lockstep'
    return yaml.safe_dump(document, sort_keys=False)


def header(stamp_ns):
    return TYPES['std_msgs/msg/Header'](
        TYPES['builtin_interfaces/msg/Time'](*divmod(stamp_ns, 1_000_000_000)), '')


def write_bag(path, parameters, trajectory):
    """Write the trial topics of an offline trajectory as a lockstep trial records them."""
    writer = Writer(path, version=9)
    writer.set_custom_data(CUSTOM_DATA_PARAMETERS, parameters)
    label = ','.join(STATUS_FIELDS)
    layout = TYPES['std_msgs/msg/MultiArrayLayout'](
        [TYPES['std_msgs/msg/MultiArrayDimension'](label, len(label), len(label))], 0)
    status = np.zeros((len(trajectory.time), len(STATUS_FIELDS)))
    status[:, :len(ControllerStatus._fields)] = trajectory.status
    with writer:
        connections = {t.name: writer.add_connection(f'/{t.name}', t.type, typestore=TYPESTORE)
                       for t in TRIAL_TOPICS}

        def write(name, receive_ns, msg):
            connection = connections[name]
            writer.write(connection, receive_ns,
                         TYPESTORE.serialize_cdr(msg, connection.msgtype))

        for index, (x, z, pp, pr, current) in enumerate(trajectory.measured):
            stamp = START_NS + index * 1_000_000
            for name, joint, value in (('spool/position', 'spool', z),
                                       ('cylinder/position', 'cylinder', x)):
                write(name, stamp + 100_000, TYPES['sensor_msgs/msg/JointState'](
                    header(stamp), [joint], np.array([value]), np.array([]), np.array([])))
            for name, value in (('cylinder/piston_pressure', pp), ('cylinder/rod_pressure', pr)):
                write(name, stamp + 100_000, TYPES['sensor_msgs/msg/FluidPressure'](
                    header(stamp), value, 0.0))
            write('solenoid/current', stamp + 100_000, TYPES['std_msgs/msg/Float64'](current))
            write('controller/status', stamp + 300_000,
                  TYPES['std_msgs/msg/Float64MultiArray'](layout, status[index].copy()))
    return path


@pytest.fixture(scope='module')
def excitation_bag(tmp_path_factory):
    parameters = excitation_parameters()
    loop, plant, sensors, sensor_period = build_twin(parameters)
    trajectory = simulate(loop.controller, plant, sensors, 8.0, sensor_period=sensor_period,
                          loop=loop)
    folder = tmp_path_factory.mktemp('trial')
    return write_bag(folder / 'bag', parameters, trajectory)


def test_identify_writes_a_parameter_file_the_nodes_load_and_a_report(excitation_bag, capsys):
    main([str(excitation_bag)])
    printed = capsys.readouterr().out
    assert 'bulk_modulus' in printed and 'identified.yaml' in printed
    text = (excitation_bag.parent / 'identified.yaml').read_text()
    document = yaml.safe_load(text)
    values = node_parameters(document, 'backstepping_controller')
    nominal = ModelParameters()
    model = ModelParameters.from_mapping({name: values[name] for name in
                                          ModelParameters.__dataclass_fields__})
    for name, factor in TRUTH.items():
        if name.endswith('leakage'):
            continue
        assert getattr(model, name) == pytest.approx(getattr(nominal, name) * factor,
                                                     rel=0.03), name
    assert '# [Pa] 95 %: [' in text  # the intervals as comments
    plant = node_parameters(document, PLANT_NODE)
    assert 'truth.bulk_modulus' not in plant
    assert plant['friction.coulomb'] == pytest.approx(FRICTION['coulomb'], rel=0.15)
    assert plant['friction.breakaway'] == pytest.approx(FRICTION['breakaway'], rel=0.15)
    build_twin(text)  # the nodes' parameter binding accepts it
    report = excitation_bag.parent / 'identification'
    summary = (report / 'identification.md').read_text()
    assert '| bulk_modulus |' in summary
    for name in ('fit_spool_position', 'fit_piston_force', 'twin_piston_position',
                 'twin_piston_pressure', 'twin_rod_pressure', 'twin_spool_position'):
        assert (report / f'{name}.png').is_file(), name


def test_identify_names_what_is_missing(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main([str(tmp_path / 'nothing')])
    assert 'does not exist' in capsys.readouterr().err


def test_a_record_too_short_or_broken_is_refused():
    time = np.arange(3000) * 1e-3
    signals = [np.zeros_like(time)] * 6
    with pytest.raises(ValueError, match='needs at least'):
        identify(RigRecord(time, *signals), ModelParameters())
    broken = list(signals)
    broken[2] = np.full_like(time, math.nan)
    with pytest.raises(ValueError, match='piston_pressure has non-finite samples'):
        RigRecord(time, *broken)
    with pytest.raises(ValueError, match='spool_position has 10 samples'):
        RigRecord(time, signals[0], np.zeros(10), *signals[2:])


def test_the_plant_truth_of_the_tool_test_is_a_valid_departure():
    PlantTruth(**TRUTH)
    PistonFriction(**FRICTION)


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_two_envelope_rigs_on_two_workers_as_on_one():
    jobs = [(0, 20, 4), (0, 20, 9)]  # two rigs the backstepping law steers at 1 kHz
    with Engine(jobs=2) as engine:
        rigs = engine.map(benchmark.identify_rig, jobs)
    alone = benchmark.identify_rig(jobs[1])
    assert alone['parameters'] == rigs[1]['parameters']
    summary = benchmark.summarise(rigs)
    for name, target in benchmark.TARGETS.items():
        assert summary[name]['identified'] >= 1, (name, summary[name])
        assert summary[name]['worst_error'] <= target, (name, summary[name])
    covered = [row['covered'] for rig in rigs for row in rig['parameters'].values()
               if row['identified']]
    assert np.mean(covered) >= 0.85


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_a_light_load_on_a_large_bore_has_its_mass_identified():
    rig = benchmark.identify_rig((0, 20, 5))  # 5.6 kg on a 32 mm bore at 6 MPa
    assert rig['mass'] < 10.0
    mass = rig['parameters']['load_mass']
    assert mass['identified'], mass['reason']
    assert mass['covered'], mass
    assert abs(mass['error']) <= benchmark.TARGETS['load_mass'], mass


def test_a_negative_leakage_estimate_becomes_no_leakage():
    found = Identification({'external_leakage': Estimate(-3e-14, -9e-14, 2e-14, 'm^3/(s*Pa)'),
                            'internal_leakage': Estimate(2e-13, 1e-13, 3e-13, 'm^3/(s*Pa)')})
    assert found.model_changes() == {'external_leakage': 0.0, 'internal_leakage': 2e-13}
    ModelParameters().with_changes(**found.model_changes())


def test_what_the_trial_does_not_determine_keeps_its_configured_value():
    wide = Estimate(40.0, 10.0, 90.0, 'kg', identified=False, reason='too wide')
    found = Identification({
        'load_mass': wide, 'bulk_modulus': Estimate(8e8, 7.9e8, 8.1e8, 'Pa'),
        'coulomb': Estimate(120.0, 118.0, 122.0, 'N'),
        'breakaway': Estimate(900.0, 100.0, 2000.0, 'N', identified=False, reason='wide'),
        'stribeck_velocity': Estimate(0.3, 0.01, 0.9, 'm/s', identified=False, reason='wide')})
    assert found.model_changes() == {'bulk_modulus': 8e8}
    configured = PistonFriction(coulomb=50.0, breakaway=100.0, stribeck_velocity=0.02)
    assert found.friction(configured) == PistonFriction(coulomb=120.0, breakaway=120.0,
                                                        stribeck_velocity=0.02)
    assert wide.width() == pytest.approx(1.25)
    text = identified_parameters(config_file().read_text(), ModelParameters(), Identification(
        {**found.estimates, 'current_time_constant': Estimate(1e-4, 1e-5, 1e-3, 's', False,
                                                              'wide')}))
    assert 'load_mass: 20.0  # [kg] as given; not identified (too wide' in text
    assert node_parameters(yaml.safe_load(text), PLANT_NODE)['friction.coulomb'] == 120.0


def test_an_estimate_wider_than_the_largest_width_is_not_identified(excitation_bag):
    from hydro_backstepping.tools.identify import rig_record
    from hydro_backstepping.tools.report import read_bag
    record = rig_record(read_bag(excitation_bag))
    strict = identify(record, ModelParameters(),
                      options=IdentificationOptions(largest_width=1e-9))
    assert strict.model_changes() == {}
    for name, estimate in strict.estimates.items():
        if name != 'lvdt_offset':  # the sensor's, not the rig's: never judged
            assert not estimate.identified and 'does not determine it' in estimate.reason
    lenient = identify(record, ModelParameters(),
                       options=IdentificationOptions(largest_width=math.inf))
    assert lenient.estimates['load_mass'].value == strict.estimates['load_mass'].value
    assert set(lenient.model_changes()) == set(MODEL_ESTIMATES)


def test_every_tracking_rig_is_a_parameter_file_the_twin_loads():
    for name in benchmark.TRACKING_RIGS:
        model, sensors = benchmark.tracking_rig(name)
        reference = benchmark.tracking_reference(model)
        text = benchmark.rig_parameters(model, sensors, PlantOptions(), reference)
        loop, plant, _, _ = build_twin(text)
        assert loop.controller.model == model and loop.controller.law == 'backstepping'
        assert loop.controller.reference.sample(1.7)[0] == pytest.approx(
            reference.sample(1.7)[0], abs=1e-12)
    default = benchmark.tracking_reference(ModelParameters())
    for name in ('amplitude', 'frequency', 'offset'):  # the default sine on the default rig
        assert getattr(default, name) == pytest.approx(getattr(Sine(), name))


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_the_identified_model_tracks_within_the_target_of_the_true_one():
    rig = benchmark.track_rig((0, 'default rig (20 kg)', 0, 1.5, 3.0))
    assert not any(run['lost'] for run in rig['runs'].values())
    assert rig['ratio'] <= benchmark.TRACKING_TARGET
    assert rig['runs']['identified']['rms_um'] < rig['runs']['nominal']['rms_um']


def test_the_identified_file_reads_back_every_value_as_a_float():
    """A round value (a 10 MPa supply, a 1e-14 leakage) must not come back as a string."""
    model = ModelParameters().with_changes(supply_pressure=1.0e7, external_leakage=1.0e-14)
    found = Identification({name: Estimate(value, value, value, '') for name, value in {
        'current_time_constant': 2.0e-4, 'coulomb': 100.0, 'breakaway': 200.0,
        'stribeck_velocity': 0.01, 'bulk_modulus': 1.0e9}.items()})
    text = identified_parameters(config_file().read_text(), model, found)
    values = node_parameters(yaml.safe_load(text), 'backstepping_controller')
    assert values['supply_pressure'] == 1.0e7 and values['bulk_modulus'] == 1.0e9
    assert values['external_leakage'] == 1.0e-14
    build_twin(text)
