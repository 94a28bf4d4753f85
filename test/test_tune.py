"""The tuner: knobs from the parameter groups, candidate files, the search on the engine."""

import pytest
import yaml

from hydro_backstepping.core.backstepping import BacksteppingTuning
from hydro_backstepping.core.laws import LAWS
from hydro_backstepping.core.parameters import ModelParameters
from hydro_backstepping.core.pid import PidGains
from hydro_backstepping.tools.share import config_file
from hydro_backstepping.tools.tune import (
    MARGINS,
    PENALTY,
    candidate_document,
    knobs,
    main,
    run_case,
    tune,
    tuned_parameters,
)
from hydro_backstepping.tools.twin import build_twin, node_parameters

DEFAULT = yaml.safe_load(config_file().read_text())


def test_knobs_are_the_laws_positive_gains_about_their_model_defaults():
    period = 1.0 / DEFAULT['/**']['ros__parameters']['control_rate']
    backstepping = {knob.name: knob for knob in knobs(DEFAULT, 'backstepping')}
    tuning = BacksteppingTuning.for_model(ModelParameters(), period)
    assert set(backstepping) == {f'backstepping.{name}' for name in
                                 BacksteppingTuning.__dataclass_fields__}
    for name, knob in backstepping.items():
        assert knob.value == getattr(tuning, name.removeprefix('backstepping.'))
        assert knob.low == pytest.approx(knob.value / 4) and knob.high == pytest.approx(
            4 * knob.value)
    pid = {knob.name for knob in knobs(DEFAULT, 'pid')}
    gains = PidGains.for_model(ModelParameters(), period)
    assert pid == {f'pid.{name}' for name in PidGains.__dataclass_fields__
                   if isinstance(getattr(gains, name), float) and getattr(gains, name) > 0}
    assert {knob.name.split('.')[0] for knob in knobs(DEFAULT, 'backstepping_integral')} == {
        'backstepping', 'extension'}
    for law in LAWS:
        assert knobs(DEFAULT, law)
    with pytest.raises(ValueError, match='unknown law'):
        knobs(DEFAULT, 'fuzzy')


def test_a_candidate_sets_the_law_its_gains_and_the_margins_plant():
    document = candidate_document(DEFAULT, 'pid', {'pid.proportional': 1234.0}, flow=0.5)
    controller = node_parameters(document, 'backstepping_controller')
    assert controller['law'] == 'pid' and controller['pid.proportional'] == 1234.0
    plant = node_parameters(document, 'hydraulic_plant')
    assert plant['truth.piston_flow_gain'] == 0.5 and plant['truth.rod_flow_gain'] == 0.5
    assert 'truth' not in DEFAULT['hydraulic_plant']['ros__parameters']  # a copy
    build_twin(yaml.safe_dump(document))


def test_a_lost_loop_is_reported_lost():
    document = candidate_document(DEFAULT, 'backstepping', {'backstepping.k1': 1e8})
    assert run_case((yaml.safe_dump(document), 0, 1.5))['lost']


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_tuning_on_two_workers_gives_what_one_gives(tmp_path):
    text = config_file().read_text()
    alone = tune(text, 'backstepping', budget=6, duration=1.5, jobs=1, progress=False)
    parallel = tune(text, 'backstepping', budget=6, duration=1.5, jobs=2, progress=False)
    assert parallel['history'] == alone['history']
    assert alone['cost_after'] <= alone['cost_before'] < PENALTY
    tuned = tuned_parameters(text, alone)
    assert tuned.startswith('# Tuned by `tune`') and 'cost' not in yaml.safe_load(tuned)
    assert all(margin in tuned for margin in MARGINS)
    build_twin(tuned)
    path = tmp_path / 'rig.yaml'
    path.write_text(text)
    main(['--params-file', str(path), '--law', 'pid', '--budget', '2', '--duration', '1.5',
          '--jobs', '1', '--output', str(tmp_path / 'tuned.yaml')])
    assert node_parameters(yaml.safe_load((tmp_path / 'tuned.yaml').read_text()),
                           'backstepping_controller')['law'] == 'pid'
