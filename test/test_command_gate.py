"""The command gate: rejection of non-finite commands, limiting, watchdog and its counters."""

import math

import pytest

from hydro_backstepping.sim.command_gate import CommandCounters, CommandGate


def make_gate():
    return CommandGate(force_limit=60.0, timeout=0.02)


def test_no_command_yet_means_zero_force_without_a_trip():
    gate = make_gate()
    assert gate.command(0.0) == 0.0
    assert gate.watchdog_active
    assert gate.counters == CommandCounters()


def test_valid_command_is_held_until_the_timeout():
    gate = make_gate()
    assert gate.receive(12.5, now=1.0) == CommandGate.ACCEPTED
    assert gate.command(1.0) == 12.5
    assert gate.command(1.0199) == 12.5
    assert not gate.watchdog_active
    assert gate.command(1.0201) == 0.0
    assert gate.watchdog_active
    assert gate.counters.watchdog_trips == 1
    assert gate.command(1.5) == 0.0
    assert gate.counters.watchdog_trips == 1  # one trip per loss of commands


def test_watchdog_releases_with_the_next_valid_command():
    gate = make_gate()
    gate.receive(5.0, now=0.0)
    gate.command(0.1)
    gate.receive(-7.0, now=0.2)
    assert gate.command(0.2) == -7.0
    assert not gate.watchdog_active
    gate.command(0.3)
    assert gate.counters.watchdog_trips == 2


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
def test_non_finite_commands_are_rejected_and_do_not_feed_the_watchdog(bad):
    gate = make_gate()
    gate.receive(3.0, now=0.0)
    assert gate.receive(bad, now=0.01) == CommandGate.REJECTED
    assert gate.command(0.015) == 3.0  # the previous valid command stays
    assert gate.command(0.025) == 0.0  # and expires on its own schedule
    assert gate.counters.rejected_non_finite == 1
    assert gate.counters.received == 2


@pytest.mark.parametrize('large, limited', [(1e12, 60.0), (-61.0, -60.0), (60.0, 60.0)])
def test_large_commands_are_limited_to_the_solenoid_force(large, limited):
    gate = make_gate()
    outcome = gate.receive(large, now=0.0)
    assert gate.command(0.0) == limited
    assert gate.latest == limited
    assert (outcome == CommandGate.LIMITED) == (abs(large) > 60.0)
    assert gate.counters.limited == (1 if abs(large) > 60.0 else 0)


def test_timeout_can_change_and_is_validated():
    gate = make_gate()
    gate.receive(1.0, now=0.0)
    gate.timeout = 0.5
    assert gate.command(0.4) == 1.0
    with pytest.raises(ValueError, match='timeout must be a positive time'):
        gate.timeout = 0.0
    with pytest.raises(ValueError, match='force_limit must be positive'):
        CommandGate(force_limit=0.0, timeout=0.02)
