"""The controller's drivers on a fake node: when each time mode steps, and what goes out."""

from types import SimpleNamespace

from rosgraph_msgs.msg import Clock as ClockMessage

from hydro_backstepping.core.control_loop import seconds
from hydro_backstepping.core.sensor_watch import RUNNING, WAITING
from hydro_backstepping.nodes import cdr, topics
from hydro_backstepping.nodes.ros_parameters import rig_clock
from hydro_backstepping.nodes.time_modes import drivers

NAMES = [topic.name for topic in topics.STAMPED_SENSORS]
PERIOD_NS = 1_000_000
ENCODER = topics.CYLINDER_POSITION.name


class Publisher:
    """A publisher that notes what it sends in the node's common record, matched at once."""

    def __init__(self, sent, topic_name):
        self._sent, self.topic_name = sent, topic_name

    def publish(self, data):
        self._sent.append((self.topic_name, data))

    def get_subscription_count(self):
        return 1

    def wait_for_all_acked(self, timeout):
        return True


class Timer:
    def __init__(self, callback):
        self.callback, self.canceled = callback, False

    def cancel(self):
        self.canceled = True

    def reset(self):
        self.canceled = False


class FakeClock:
    """A ROS clock at ``ros_time_ns`` [ns] until it is set."""

    def __init__(self, ros_time_ns):
        self.ros_time_ns = ros_time_ns

    def now(self):
        return SimpleNamespace(nanoseconds=self.ros_time_ns)

    def set_ros_time_override(self, time):
        self.ros_time_ns = time.nanoseconds


class FakeNode:
    """What a driver asks of an rclpy node: publishers, timers, the graph, clock and log.

    Its one subscription is rclpy's own to ``/clock`` (``use_sim_time`` true).
    """

    def __init__(self, ros_time_ns=5_000_000_000):
        self.sent, self.timers, self.errors = [], [], []
        self.clock = FakeClock(ros_time_ns)
        self.subscriptions = [SimpleNamespace(topic_name='/clock', msg_type=ClockMessage)]

    def resolve_topic_name(self, topic_name):
        return topic_name

    def destroy_subscription(self, subscription):
        self.subscriptions.remove(subscription)
        return True

    def create_lifecycle_publisher(self, msg_type, topic_name, qos):
        return Publisher(self.sent, topic_name)

    def create_timer(self, period, callback, clock=None):
        self.timers.append(Timer(callback))
        return self.timers[-1]

    def count_subscribers(self, topic_name):
        return 1

    def get_clock(self):
        return self.clock

    def get_logger(self):
        return SimpleNamespace(error=lambda line, **_: self.errors.append(line))


class Loop:
    """A control loop that commands 1.5 N at every step and notes the times it was given."""

    def __init__(self, state=RUNNING):
        self.steps = []
        self.watch = SimpleNamespace(state=state, stale_limit=0.02)

    def step(self, now, state_time=None):
        self.steps.append((now, state_time))
        return SimpleNamespace(force=1.5, status=None)

    def finite(self, force):
        return force


class Monitor:
    def __init__(self):
        self.stepped_at = []

    def stepped(self, now, output):
        self.stepped_at.append(now)


def controller_driver(mode):
    node, loop, monitor = FakeNode(), Loop(), Monitor()
    clock = rig_clock({'time_mode': mode, 'sensor_rate': 1000.0, 'control_rate': 1000.0})
    driver = drivers(mode).controller(node, clock)
    driver.new_run(loop, monitor)
    driver.start()
    return driver, node, loop


def deliver(driver, stamp_ns, names=NAMES, reason=None):
    for name in names:
        driver.took(name, stamp_ns, reason)


def test_lockstep_answers_a_complete_tick_at_its_time_the_stamped_command_first():
    driver, node, loop = controller_driver('lockstep')
    stamp_ns = 7 * PERIOD_NS
    deliver(driver, stamp_ns, NAMES[:-1])
    assert loop.steps == []
    deliver(driver, stamp_ns, NAMES[-1:])
    assert loop.steps == [(seconds(stamp_ns), None)]  # the loop's time is the stamps'
    assert [topic for topic, _ in node.sent] == [
        topics.FORCE_COMMAND_STAMPED.name, topics.FORCE_COMMAND.name]
    stamped = cdr.joint_state(bytes(node.sent[0][1]))
    assert (stamped.stamp_ns, stamped.effort[0]) == (stamp_ns, 1.5)
    assert driver.receive_time() == seconds(stamp_ns)  # the coil current's receipt
    assert driver.receive_time(0.25) == 0.25


def test_lockstep_sets_the_nodes_clock_to_each_complete_tick_without_taking_clock():
    driver, node, _ = controller_driver('lockstep')
    assert node.subscriptions == []  # rclpy's /clock subscription is destroyed
    stamp_ns = 3 * PERIOD_NS
    deliver(driver, stamp_ns, NAMES[:-1])
    assert node.clock.ros_time_ns == 5_000_000_000
    deliver(driver, stamp_ns, NAMES[-1:])
    assert node.clock.ros_time_ns == stamp_ns


def test_lockstep_sends_its_answer_again_on_the_encoders_sample_of_an_answered_tick():
    driver, node, loop = controller_driver('lockstep')
    deliver(driver, 0)
    node.sent.clear()
    deliver(driver, 0)  # the plant sends the tick again: its answer was late
    assert len(loop.steps) == 1
    assert node.sent and [topic for topic, _ in node.sent] == [topics.FORCE_COMMAND_STAMPED.name]
    assert cdr.joint_state(bytes(node.sent[0][1])).stamp_ns == 0


def test_lockstep_ignores_a_sample_of_no_tick_and_an_off_grid_tick_until_it_waits():
    driver, node, loop = controller_driver('lockstep')
    driver.took(NAMES[0], None, 'did not decode')
    assert driver.silence() == 0.0  # no sample of a tick yet
    deliver(driver, PERIOD_NS // 2)
    assert node.errors == []
    deliver(driver, PERIOD_NS // 2)  # sent again: the plant waits for it (logged, throttled)
    assert loop.steps == [] and node.errors
    assert all('is not a tick of this controller (1000 Hz)' in line for line in node.errors)


def test_wall_steps_on_a_complete_tick_with_the_state_age_in_ros_time():
    driver, node, loop = controller_driver('wall')
    deliver(driver, 3 * PERIOD_NS, NAMES[:-1])
    assert loop.steps == []
    deliver(driver, 3 * PERIOD_NS, NAMES[-1:])
    assert len(loop.steps) == 1 and loop.steps[0][1] == 5.0  # the fake node's ROS time
    assert [topic for topic, _ in node.sent] == [topics.FORCE_COMMAND.name]
    assert driver.silence() == 0.0 and driver.JUDGES_RATE


def test_wall_holds_at_once_on_an_invalid_sample_while_the_law_runs_only():
    driver, node, loop = controller_driver('wall')
    driver.took(NAMES[0], None, 'did not decode')
    assert len(loop.steps) == 1
    loop.watch.state = WAITING
    driver.took(NAMES[0], None, 'did not decode')
    driver.took(NAMES[0], PERIOD_NS, 'not finite')
    assert len(loop.steps) == 1


def test_wall_timer_steps_before_the_first_complete_tick_and_stops_with_the_node():
    driver, node, loop = controller_driver('wall')
    (timer,) = node.timers
    timer.callback()
    assert len(loop.steps) == 1
    driver.stop()
    assert timer.canceled
