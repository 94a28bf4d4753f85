"""Wall mode: which event runs a control step, a complete sensor tick or the timer."""

import itertools

import pytest

from hydro_backstepping.nodes.time_modes.wall_trigger import TIMER_AFTER, WallTrigger
from hydro_backstepping.nodes.topics import STAMPED_SENSORS

NAMES = [topic.name for topic in STAMPED_SENSORS]
PERIOD_NS = 1_000_000
STALE_LIMIT = 5e-3  # [s]
START_NS = 1_797_000_000_123_456_789  # wall stamps: any origin, any phase


def deliver(trigger, stamp_ns, names=NAMES, now=None):
    """Deliver one sample of each of ``names``; return what each delivery answered.

    At steady time ``now`` [s], by default the stamp's offset from START_NS.
    """
    now = (stamp_ns - START_NS) * 1e-9 if now is None else now
    return [trigger.sample(name, stamp_ns, now) for name in names]


@pytest.mark.parametrize('order', list(itertools.permutations(NAMES))[::5])
def test_a_tick_steps_once_when_its_last_sample_arrives_in_any_order(order):
    trigger = WallTrigger(PERIOD_NS, PERIOD_NS, STALE_LIMIT)
    assert deliver(trigger, START_NS, order) == [False, False, False, True]
    assert deliver(trigger, START_NS, order) == [False] * 4  # the same tick again
    assert deliver(trigger, START_NS + PERIOD_NS, order) == [False, False, False, True]


def test_samples_of_different_ticks_do_not_step():
    trigger = WallTrigger(PERIOD_NS, PERIOD_NS, STALE_LIMIT)
    deliver(trigger, START_NS, NAMES[:3])
    assert deliver(trigger, START_NS + PERIOD_NS, NAMES[3:]) == [False]
    assert deliver(trigger, START_NS + PERIOD_NS, NAMES[:3]) == [False, False, True]


def test_a_control_period_of_two_sensor_periods_steps_on_every_other_tick():
    trigger = WallTrigger(2 * PERIOD_NS, PERIOD_NS, STALE_LIMIT)
    stepped = [deliver(trigger, START_NS + k * PERIOD_NS)[-1] for k in range(6)]
    assert stepped == [True, False, True, False, True, False]


def test_the_timer_steps_only_when_no_tick_came_for_longer_than_the_stale_limit():
    trigger = WallTrigger(PERIOD_NS, PERIOD_NS, STALE_LIMIT)
    assert trigger.timer(0.0)  # nothing yet: the loop waits on its own
    deliver(trigger, START_NS, now=1.0)
    assert not trigger.timer(1.0 + 0.9e-3)  # the samples come on time: they run the loop
    assert not trigger.timer(1.0 + 2.5e-3)  # late: the next tick steps when it comes
    assert not trigger.timer(1.0 + 0.99 * STALE_LIMIT)
    assert trigger.timer(1.0 + 1.01 * STALE_LIMIT)  # they stopped: to coast and hold
    assert trigger.timer(1.0 + 1.01 * STALE_LIMIT + 1e-3)  # every period after that
    deliver(trigger, START_NS + 7 * PERIOD_NS, now=1.007)
    assert not trigger.timer(1.0076)


def test_a_long_stale_limit_still_leaves_the_timer_stepping_within_timer_after():
    """The timer steps after TIMER_AFTER when the stale limit is longer.

    A stale limit of 40 ms (20 periods at 500 Hz) would leave the plant without a command for
    longer than its 20 ms watchdog when the samples stop.
    """
    trigger = WallTrigger(2 * PERIOD_NS, 2 * PERIOD_NS, 40e-3)
    deliver(trigger, START_NS, now=1.0)
    assert not trigger.timer(1.0 + 0.99 * TIMER_AFTER)
    assert trigger.timer(1.0 + 1.01 * TIMER_AFTER)


def test_a_plant_that_started_again_steps_on_its_first_tick():
    trigger = WallTrigger(2 * PERIOD_NS, PERIOD_NS, STALE_LIMIT)
    deliver(trigger, START_NS)
    assert deliver(trigger, START_NS - 10 * PERIOD_NS)[-1]
