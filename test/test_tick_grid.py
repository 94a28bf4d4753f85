"""The plant's wall ticks on its timer's grid: late calls catch up, a repeated one does nothing."""

from hydro_backstepping.nodes.time_modes.tick_grid import TickGrid

PERIOD_NS = 1_000_000
ORIGIN_NS = 5_000_123


def test_calls_on_the_grid_simulate_one_period_each_and_a_late_one_catches_up():
    grid = TickGrid(ORIGIN_NS, PERIOD_NS)
    calls = [ORIGIN_NS + k * PERIOD_NS + 20_000 for k in (7, 8, 9, 12, 13)]
    assert [grid.periods(now) for now in calls] == [1, 1, 1, 3, 1]
    assert grid.done == 13 and grid.overruns == 2


def test_a_second_call_for_one_grid_point_simulates_nothing():
    """As rclpy's EventsExecutor calls a timer on a loaded machine: twice, before the next point.

    Taken for the next tick, that call put the samples' stamps a period in the future.
    """
    grid = TickGrid(ORIGIN_NS, PERIOD_NS)
    assert grid.periods(ORIGIN_NS + PERIOD_NS + 10_000) == 1
    assert grid.periods(ORIGIN_NS + PERIOD_NS + 60_000) == 0
    assert grid.done == 1 and grid.overruns == 0
    assert grid.periods(ORIGIN_NS + 2 * PERIOD_NS + 5_000) == 1
    assert grid.done == 2


def test_a_tick_is_stamped_with_its_grid_point_however_late_the_call():
    offset_ns = 1_700_000_000_000_000_000  # ROS time minus steady time
    grid = TickGrid(ORIGIN_NS, PERIOD_NS, offset_ns)
    grid.periods(ORIGIN_NS + 4 * PERIOD_NS + 900_000)  # 0.9 periods late
    assert grid.stamp_ns() == offset_ns + ORIGIN_NS + 4 * PERIOD_NS
