"""Rigs of the declared envelope: drawn as declared; no law lost on its defaults unwarned.

The law a rig runs by default (``default_law``) is lost on none, and warns of nothing.
"""

import math
import statistics

import pytest

from hydro_backstepping.core.capability import HEADROOM, reference_demand, within_capability
from hydro_backstepping.core.laws import DEFAULT_LAW, LAWS, UNRESOLVED_MODES_LAW
from hydro_backstepping.core.reference import within_stroke
from hydro_backstepping.sim.envelope import (
    DEVIATIONS,
    ENVELOPE,
    draw_rigs,
    moving_mass,
    run_rig,
)

RIGS = draw_rigs(40, seed=11)


# Eight rigs at every control rate of the envelope, and eight whose control rate the laws are
# declared for (every mode they invert turns at most 1 rad a period).
FIXED = RIGS[:8]
WITHIN = [rig for rig in RIGS if rig.within_rates('backstepping')][:8]
# The paper's unweighted law is ill-conditioned in SI units (docs/paper.md): it is not a
# default and is not held to the envelope.
HELD = [law for law in LAWS if law != 'backstepping_paper']
RECOMMENDED = 'backstepping_predictive'  # within its rates (docs/laws.md)


def test_the_draw_is_the_declared_envelope_and_repeats_with_its_seed():
    assert [rig.name for rig in draw_rigs(40, seed=11)] == [rig.name for rig in RIGS]
    assert [rig.name for rig in draw_rigs(5, seed=4)] != [rig.name for rig in RIGS[:5]]
    for rig in RIGS:
        assert ENVELOPE['bore'][0] <= rig.bore <= ENVELOPE['bore'][1]
        assert ENVELOPE['rod_ratio'][0] <= rig.rod / rig.bore <= ENVELOPE['rod_ratio'][1]
        assert ENVELOPE['stroke'][0] <= rig.stroke <= ENVELOPE['stroke'][1]
        load = rig.model.load_mass - moving_mass(rig.bore, rig.rod, rig.stroke)
        assert ENVELOPE['mass'][0] <= load * (1 + 1e-12) and load <= ENVELOPE['mass'][1]
        assert ENVELOPE['supply'][0] <= rig.model.supply_pressure <= ENVELOPE['supply'][1]
        assert rig.sensors.pressure_range_high >= 1.2 * rig.model.supply_pressure
        assert within_stroke(rig.reference, rig.model)
        assert within_capability(rig.model, rig.reference)
        assert reference_demand(rig.model, rig.reference).fraction <= HEADROOM * 0.6 + 1e-9
    assert {rig.deviation for rig in RIGS} == set(DEVIATIONS)


def test_the_fixed_rigs_span_the_envelope():
    assert len(FIXED) == 8
    bores = [rig.bore for rig in FIXED]
    masses = [rig.model.load_mass - moving_mass(rig.bore, rig.rod, rig.stroke) for rig in FIXED]
    assert max(bores) / min(bores) > 3 and max(masses) / min(masses) > 50
    assert len({rig.control_rate for rig in FIXED}) == 4
    assert len({rig.deviation for rig in FIXED}) >= 6


def test_the_rigs_within_the_rates_are_a_spread_and_the_rest_warn():
    assert len(WITHIN) == 8 and len({rig.control_rate for rig in WITHIN}) == 2
    masses = [rig.model.load_mass for rig in WITHIN]
    assert max(masses) / min(masses) > 20
    for rig in FIXED:
        for law in HELD:
            problems = rig.scenario(law).problems()
            assert rig.within_rates(law) == (not problems), problems
            if problems:
                assert f'law {law} at {rig.control_rate:g} Hz inverts the' in problems[0]
                assert 'raise control_rate' in problems[0]
        assert rig.scenario('pid').problems() == []


def _cases():
    for rig in FIXED + [rig for rig in WITHIN if rig not in FIXED]:
        name = rig.name.split(':')[0]
        for law in HELD:
            yield pytest.param(rig, law, id=f'{name}-{law}')


@pytest.mark.slow
@pytest.mark.timeout(300)
@pytest.mark.parametrize(('rig', 'law'), list(_cases()))
def test_no_loop_is_lost_without_a_warning(rig, law):
    """Short runs; a loop is lost when |e| exceeds a quarter of the reference's half span.

    Within the law's rates none may be lost; beyond them the start-up check has warned.
    """
    result = run_rig(rig, law, duration=2.0)
    warned = rig.scenario(law).problems()
    assert warned or not result['diverged'], \
        f'{law} lost on {rig.name} ({rig.deviation}) with no warning: {result}'
    assert warned or math.isfinite(result['rms_um'])


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_the_recommended_law_beats_pid_within_its_rates_where_the_model_is_wrong():
    """RMS over PID with the model's feedforward: the median over the model-error rigs < 1."""
    ratios = [run_rig(rig, RECOMMENDED, 2.0)['rms_um'] / run_rig(rig, 'pid', 2.0)['rms_um']
              for rig in WITHIN if rig.deviation != 'none']
    assert len(ratios) >= 6
    assert statistics.median(ratios) < 1.0, ratios


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_the_default_law_is_lost_on_no_rig_and_warns_of_nothing():
    """The predictive law within its rates, the PID beyond: each rig gets one, unwarned."""
    chosen = set()
    for rig in FIXED + [rig for rig in WITHIN if rig not in FIXED]:
        scenario = rig.scenario(None)
        chosen.add(scenario.law_name)
        assert scenario.problems() == [], (rig.name, scenario.problems())
        result = run_rig(rig, None, duration=2.0)
        assert not result['diverged'], f'the default law lost on {rig.name}: {result}'
    assert chosen == {DEFAULT_LAW, UNRESOLVED_MODES_LAW}


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.parametrize(('seed', 'index'), [(1, 123), (5, 107)])
def test_the_default_law_holds_the_rigs_the_papers_law_loses_within_its_rates(seed, index):
    """Flow gains 20 % low, one period of delay: unwarned, backstepping loses them."""
    rig = draw_rigs(index + 1, seed)[index]
    assert rig.within_rates('backstepping') and rig.scenario(None).law_name == DEFAULT_LAW
    assert run_rig(rig, 'backstepping', duration=2.0)['diverged']
    assert not run_rig(rig, None, duration=2.0)['diverged']
