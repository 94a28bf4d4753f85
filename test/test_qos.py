"""The package's QoS profiles have one home, nodes/qos.py, and keep what each topic needs."""

from pathlib import Path

from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy

from hydro_backstepping.nodes import qos

ROOT = Path(__file__).resolve().parents[1]
# The recorder derives its readers' profiles from each writer's: not a profile of its own.
DERIVED = {Path('hydro_backstepping/tools/recorder.py')}


def test_the_profiles_are_what_the_topics_need():
    expected = {  # depth, reliability, durability
        'QOS': (10, ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE),
        'SENSOR_READER_QOS': (1, ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE),
        'COMMAND_QOS': (10, ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE),
        'LOCKSTEP_QOS': (5000, ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL),
        'LOCKSTEP_READER_QOS': (100, ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE),
        'NEWEST_QOS': (1, ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE),
        'CLOCK_QOS': (1, ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE),
        'SETTINGS_QOS': (100, ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL),
    }
    for name, (depth, reliability, durability) in expected.items():
        profile = getattr(qos, name)
        assert (profile.depth, profile.reliability, profile.durability,
                profile.history) == (depth, reliability, durability, HistoryPolicy.KEEP_LAST)


def test_no_node_tool_or_benchmark_defines_a_profile_of_its_own():
    defining = {path.relative_to(ROOT)
                for folder in ('hydro_backstepping', 'benchmarks')
                for path in (ROOT / folder).rglob('*.py')
                if 'QoSProfile(' in path.read_text()}
    assert defining == {Path('hydro_backstepping/nodes/qos.py')} | DERIVED
