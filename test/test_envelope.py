"""Rigs of the declared envelope: drawn as declared; no law lost on its defaults but the known."""

import math

import pytest

from hydro_backstepping.core.capability import HEADROOM, reference_demand, within_capability
from hydro_backstepping.core.laws import LAWS
from hydro_backstepping.core.reference import within_stroke
from hydro_backstepping.sim.envelope import (
    DEVIATIONS,
    ENVELOPE,
    draw_rigs,
    moving_mass,
    run_rig,
)

RIGS = draw_rigs(40, seed=11)


# Eight rigs at every control rate of the envelope.
FIXED = RIGS[:8]
# The paper's unweighted law is ill-conditioned in SI units (docs/paper.md): it is not a
# default and is not held to the envelope.
HELD = [law for law in LAWS if law != 'backstepping_paper']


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


# Loops the envelope benchmark loses too (docs/envelope.md): the predictive law at 250 Hz on a
# light load behind a large bore.  strict: a fix shows here as an unexpected pass.
KNOWN_LOST = {('rig 4', 'backstepping_predictive'), ('rig 5', 'backstepping_predictive')}


def _cases():
    for rig in FIXED:
        name = rig.name.split(':')[0]
        for law in HELD:
            marks = (pytest.mark.xfail(strict=True, reason='lost on its defaults, '
                                       'docs/envelope.md'),) if (name, law) in KNOWN_LOST else ()
            yield pytest.param(rig, law, id=f'{name}-{law}', marks=marks)


@pytest.mark.slow
@pytest.mark.timeout(300)
@pytest.mark.parametrize(('rig', 'law'), list(_cases()))
def test_no_law_is_lost_on_its_model_defaults(rig, law):
    """Short runs; a loop is lost when |e| exceeds a quarter of the reference's half span."""
    result = run_rig(rig, law, duration=2.0)
    assert not result['diverged'], f'{law} lost on {rig.name} ({rig.deviation}): {result}'
    assert math.isfinite(result['rms_um'])
