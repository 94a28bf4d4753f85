"""The engine: results in argument order, the same on one worker and on a local cluster."""

import io

import cloudpickle
import numpy as np
import pytest

from hydro_backstepping.tools.engine import Engine, ProgressLine, evaluate, spawn_seeds


def _seeded_draw(seed):
    """Return a seeded draw that depends on its argument only."""
    generator = np.random.default_rng(seed)
    return float(generator.standard_normal(1000) @ generator.standard_normal(1000))


# The workers cannot import the test modules: this module's functions travel by value.
cloudpickle.register_pickle_by_value(__import__(__name__))


def _fails_on_three(value):
    if value == 3:
        raise ArithmeticError('three')
    return value


def test_in_process_keeps_the_order_and_reports_progress():
    seen = []
    results = evaluate(_seeded_draw, spawn_seeds(7, 5), jobs=1,
                       progress=lambda done, total: seen.append((done, total)))
    assert results == [_seeded_draw(seed) for seed in spawn_seeds(7, 5)]
    assert seen == [(1, 5), (2, 5), (3, 5), (4, 5), (5, 5)]


@pytest.mark.timeout(120)
def test_two_local_workers_give_what_one_gives():
    seeds = spawn_seeds(11, 12)
    alone = evaluate(_seeded_draw, seeds, jobs=1)
    with Engine(jobs=2) as engine:
        assert engine.describe() == 'local cluster of 2 worker processes'
        counts = []
        parallel = engine.map(_seeded_draw, seeds,
                              progress=lambda done, total: counts.append(done))
        assert parallel == alone
        assert sorted(counts) == list(range(1, 13))
        with pytest.raises(ArithmeticError, match='three'):
            engine.map(_fails_on_three, range(6))
        assert engine.map(_fails_on_three, [1, 2]) == [1, 2]  # the engine stays usable


def test_seeds_are_reproducible_and_distinct():
    assert spawn_seeds(3, 4) == spawn_seeds(3, 4)
    assert len(set(spawn_seeds(3, 50))) == 50


def test_progress_line_counts():
    stream = io.StringIO()
    line = ProgressLine('rigs', stream)
    line(1, 4)
    line.extra = 'best 1.5'
    line(4, 4)
    text = stream.getvalue()
    assert '1/4' in text and '4/4' in text and 'best 1.5' in text and text.endswith('\n')


def test_bad_jobs_is_named():
    with pytest.raises(ValueError, match='jobs must be a whole number'):
        Engine(jobs=0)
    with pytest.raises(RuntimeError, match='entered'):
        Engine(jobs=2).map(_seeded_draw, [1])
