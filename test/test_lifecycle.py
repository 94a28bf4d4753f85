"""Both nodes as managed nodes over real DDS: every transition through their lifecycle services.

Each node runs in its own process with ``autostart: false`` and is driven from the test node
through ``<node>/change_state`` and ``<node>/get_state`` (hydro_backstepping.tools.lifecycle),
as ``ros2 lifecycle set`` would.  What each state does is judged by what the node publishes:
nothing on the sensor or command topics before it is active, its topics on their grid while
active, 0 N held (plant) or one last 0 N (controller) once deactivated.  Every wait is for an
event with a generous deadline; no verdict depends on how fast the machine is.
"""

import math
import time

from diagnostic_msgs.msg import DiagnosticStatus
import numpy as np
import pytest
import rclpy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from hydro_backstepping.nodes import topics
from hydro_backstepping.nodes.controller_reporting import INACTIVE_MESSAGE as INACTIVE_COMMANDS
from hydro_backstepping.nodes.diagnostics import find_status
from hydro_backstepping.nodes.managed import AUTOSTART, ManagedNode
from hydro_backstepping.nodes.plant_reporting import INACTIVE_MESSAGE
from hydro_backstepping.nodes.qos import CLOCK_QOS
from hydro_backstepping.nodes.sensor_messages import stamp_nanoseconds
from hydro_backstepping.tools.installed_files import config_file
from hydro_backstepping.tools.lifecycle import LifecycleClient

from support.fault_support import (
    Tape,
    diagnostics_topic,
    plant_status,
    status_values,
)
from support.nodes import CONTROLLER_MODULE, PLANT_MODULE, start_feed, start_talker
from support.polling import wait_for

PLANT = f'/{topics.PLANT_NODE}'
CONTROLLER = f'/{topics.CONTROLLER_NODE}'
QUIET = 1.0  # [s] a window in which a node that should publish nothing is listened to
TALKER_FORCE = 20.0  # [N] the talker's command, within the force limit
EVENT_TIMEOUT = 30.0  # [s] for anything another process does
OK = DiagnosticStatus.OK
LOCKSTEP_TIMEOUT = 5.0  # [s] the plant's, shorter than its pause in the lockstep test


@pytest.fixture
def lifecycle(ros_node):
    """``lifecycle(target)``: a LifecycleClient of ``target`` in the test node's context."""
    clients = []

    def make(target):
        clients.append(LifecycleClient(target, context=ros_node.context))
        return clients[-1]

    yield make
    for client in clients:
        client.close()


def start_managed(node_process, module, name, *parameters):
    """Start ``module`` with autostart false and ``-p`` ``parameters`` (``name:=value``)."""
    arguments = [f'{AUTOSTART.name}:=false', *parameters]
    return node_process(module, '--ros-args', '--params-file', config_file(),
                        *[item for parameter in arguments for item in ('-p', parameter)],
                        name=name)


def quiet(ros_node, topic, msg_type):
    """Return the messages on ``topic`` within QUIET s of a subscription matching its publisher.

    The publisher exists (a configured node made it): only a matched reader can tell silence.
    """
    received = []
    subscription = ros_node.node.create_subscription(msg_type, topic, received.append, 10)
    try:
        wait_for(f'a match on {topic}', lambda: subscription.get_publisher_count() > 0,
                 EVENT_TIMEOUT)
        time.sleep(QUIET)
    finally:
        ros_node.node.destroy_subscription(subscription)
    return received


def publishers_gone(ros_node, topic):
    wait_for(f'no publisher of {topic}', lambda: ros_node.node.count_publishers(topic) == 0,
             EVENT_TIMEOUT)


def inactive_status(tape, since):
    """Values and level of the first plant status after ``since`` [s] that says inactive."""
    item = tape.wait_first(
        'diagnostics',
        lambda msg: getattr(find_status(msg, topics.PLANT_NODE), 'message', '') ==
        INACTIVE_MESSAGE, since, 'the inactive plant diagnostics', EVENT_TIMEOUT)
    return status_values(item.msg, topics.PLANT_NODE)


def on_the_grid(samples, period_ns=1_000_000):
    """Whether the stamps of ``samples`` rise in whole sensor periods."""
    stamps = np.array([stamp_nanoseconds(item.msg.header.stamp) for item in samples])
    steps = np.diff(stamps)
    return bool(np.all(steps > 0) and np.all(steps % period_ns == 0))


def test_the_plant_through_every_state(node_process, ros_node, lifecycle):
    plant_process = start_managed(node_process, PLANT_MODULE, 'plant')
    start_talker(node_process, TALKER_FORCE)
    plant = lifecycle(PLANT)
    assert plant.state() == 'unconfigured'
    assert ros_node.node.count_publishers('cylinder/position') == 0

    assert plant.change('configure')
    assert plant.state() == 'inactive'
    ros_node.wait_for_publishers('cylinder/position', timeout=EVENT_TIMEOUT)
    assert quiet(ros_node, 'cylinder/position', JointState) == []
    tape = Tape(ros_node, {'diagnostics': diagnostics_topic()})
    values, _ = plant_status(tape, time.monotonic(), timeout=EVENT_TIMEOUT)
    assert values['commands_received'] == '0'  # inactive, commands are ignored

    assert plant.change('activate')
    assert plant.state() == 'active'
    samples = ros_node.collect('cylinder/position', JointState, count=50, timeout=EVENT_TIMEOUT)
    assert on_the_grid(samples)
    values, _ = plant_status(
        tape, time.monotonic(),
        lambda found: float(found['applied_force_command [N]']) == TALKER_FORCE,
        'the talker force applied', timeout=EVENT_TIMEOUT)

    assert plant.change('deactivate')
    deactivated = time.monotonic()
    assert plant.state() == 'inactive'
    values, level = inactive_status(tape, deactivated)
    assert level == OK and float(values['applied_force_command [N]']) == 0.0
    assert quiet(ros_node, 'cylinder/position', JointState) == []
    later, _ = inactive_status(tape, time.monotonic())
    # Commands still come from the talker: ignored, and the rig stands still at 0 N.
    assert (later['commands_received'], later['simulated_time [s]']) == (
        values['commands_received'], values['simulated_time [s]'])
    assert float(later['applied_force_command [N]']) == 0.0

    assert plant.change('activate')  # again: the simulation goes on from where it stood
    samples = ros_node.collect('cylinder/position', JointState, count=50, timeout=EVENT_TIMEOUT)
    assert on_the_grid(samples)
    assert plant.change('deactivate') and plant.change('cleanup')
    assert plant.state() == 'unconfigured'
    publishers_gone(ros_node, 'cylinder/position')

    assert plant.change('configure')  # after a cleanup, from the declared parameters
    ros_node.wait_for_publishers('cylinder/position', timeout=EVENT_TIMEOUT)
    assert plant.change('shutdown')  # from inactive
    assert plant.state() == 'finalized'
    publishers_gone(ros_node, 'cylinder/position')
    assert plant_process.process.poll() is None  # still answering, finalized


def test_a_lockstep_plant_stands_still_while_inactive_and_goes_on_from_there(
        node_process, ros_node, lifecycle):
    """The clock stops; activated again, the awaited tick goes out anew and its wait restarts.

    Inactive for longer than ``lockstep_timeout``, the plant would run free when its first
    poll after the resume came before the controller's answer, if the wait counted from
    before the pause (test_lockstep.py checks the wait itself, without a race).
    """
    lockstep = 'time_mode:=lockstep'
    node_process(CONTROLLER_MODULE, '--ros-args', '--params-file', config_file(), '-p',
                 lockstep, name='controller')
    start_managed(node_process, PLANT_MODULE, 'plant', lockstep,
                  f'lockstep_timeout:={LOCKSTEP_TIMEOUT}')
    tape = Tape(ros_node, {'diagnostics': diagnostics_topic(),
                           'clock': ('/clock', Clock, CLOCK_QOS)})
    plant = lifecycle(PLANT)
    assert plant.change('configure') and plant.change('activate')
    wait_for('the lockstep to run', lambda: len(tape['clock']) >= 100, EVENT_TIMEOUT)

    assert plant.change('deactivate')
    values, _ = inactive_status(tape, time.monotonic())
    time.sleep(LOCKSTEP_TIMEOUT + QUIET)
    later, _ = inactive_status(tape, time.monotonic())
    assert later['simulated_time [s]'] == values['simulated_time [s]']
    stood = float(values['simulated_time [s]'])

    assert plant.change('activate')
    resumed = time.monotonic()
    going, _ = plant_status(
        tape, resumed, lambda found: float(found['simulated_time [s]']) > stood + 0.1,
        'the lockstep to go on', timeout=EVENT_TIMEOUT)
    assert (going['lockstep_timeouts'], going['lockstep_free_running']) == ('0', 'false')
    clocks = np.array([stamp_nanoseconds(item.msg.clock) for item in tape.since('clock', resumed)])
    assert np.all(np.diff(clocks) >= 0) and clocks[0] >= round((stood - 0.01) * 1e9)


def test_an_invalid_parameter_fails_configure_and_the_node_stays_unconfigured(
        node_process, ros_node, lifecycle):
    plant_process = start_managed(node_process, PLANT_MODULE, 'plant', 'spool_mass:=100.0')
    plant = lifecycle(PLANT)
    assert plant.state() == 'unconfigured'
    assert not plant.change('configure')
    assert plant.state() == 'unconfigured'
    wait_for('the configure failure in the log',
             lambda: 'spool_mass is outside its allowed range' in
             plant_process.stderr_path.read_text(), EVENT_TIMEOUT)
    line, = [line for line in plant_process.stderr_path.read_text().splitlines()
             if 'configure failed' in line]
    assert 'invalid parameter: spool_mass is outside its allowed range [0.0001, 10] kg' in line
    assert 'correct the value in the parameter file' in line
    assert ros_node.node.count_publishers('cylinder/position') == 0
    assert not plant.change('configure')  # the same answer again, no crash
    assert plant.change('shutdown')  # from unconfigured
    assert plant.state() == 'finalized'
    assert plant_process.process.poll() is None


def test_the_controller_commands_only_while_active(node_process, ros_node, lifecycle):
    start_feed(node_process)
    start_managed(node_process, CONTROLLER_MODULE, 'controller')
    controller = lifecycle(CONTROLLER)
    assert controller.state() == 'unconfigured'
    assert ros_node.node.count_publishers(topics.FORCE_COMMAND.name) == 0

    assert controller.change('configure')
    ros_node.wait_for_publishers(topics.FORCE_COMMAND.name, timeout=EVENT_TIMEOUT)
    assert quiet(ros_node, topics.FORCE_COMMAND.name, Float64) == []

    tape = Tape(ros_node, {'diagnostics': diagnostics_topic()})
    commands = Tape(ros_node, {'command': (topics.FORCE_COMMAND.name, Float64, 10)})
    commands.wait_matched(EVENT_TIMEOUT)
    for _ in range(2):  # activate again after a deactivate: it starts afresh
        assert controller.change('activate')
        assert controller.state() == 'active'
        wait_for('50 commands', lambda: len(commands['command']) >= 50, EVENT_TIMEOUT)
        assert all(math.isfinite(item.msg.data) for item in commands['command'])
        assert controller.change('deactivate')
        assert controller.state() == 'inactive'
        # One last 0 N, then nothing; the diagnostics say so.
        wait_for('the last 0 N', lambda: commands['command'][-1].msg.data == 0.0,
                 EVENT_TIMEOUT)
        deactivated = time.monotonic()
        tape.wait_first('diagnostics', lambda msg: getattr(
            find_status(msg, topics.CONTROLLER_NODE), 'message', '') == INACTIVE_COMMANDS,
            deactivated, 'the inactive controller diagnostics', EVENT_TIMEOUT)
        count = len(commands['command'])
        time.sleep(QUIET)
        assert len(commands['command']) == count
        commands['command'].clear()

    assert controller.change('activate')
    wait_for('50 commands', lambda: len(commands['command']) >= 50, EVENT_TIMEOUT)
    assert controller.change('shutdown')  # from active: 0 N first
    assert controller.state() == 'finalized'
    wait_for('the last 0 N', lambda: commands['command'][-1].msg.data == 0.0, EVENT_TIMEOUT)
    publishers_gone(ros_node, topics.FORCE_COMMAND.name)


def test_cleanup_from_inactive_and_shutdown_from_unconfigured_of_the_controller(
        node_process, ros_node, lifecycle):
    start_managed(node_process, CONTROLLER_MODULE, 'controller')
    controller = lifecycle(CONTROLLER)
    assert controller.change('configure') and controller.change('cleanup')
    assert controller.state() == 'unconfigured'
    publishers_gone(ros_node, topics.FORCE_COMMAND.name)
    assert not controller.change('activate')  # not from unconfigured
    assert controller.change('configure')
    assert controller.change('shutdown')
    assert controller.state() == 'finalized'


class _Ticker(ManagedNode):
    """A managed node whose configure makes a publisher and a timer that publishes on it."""

    def __init__(self):
        super().__init__('managed_ticker')
        self.published = 0

    def configure(self):
        self.publisher = self.create_lifecycle_publisher(Float64, 'ticks', 10)
        self.timer = self.create_timer(3600.0, self._tick)
        self.timer.cancel()

    def _tick(self):
        self.publisher.publish(Float64(data=1.0))
        self.published += 1

    def activate(self):
        pass

    def deactivate(self):
        pass

    def cleanup(self):
        pass


def test_a_callback_dispatched_after_shutdown_destroyed_its_entities_does_nothing():
    """A queued timer event, dispatched after shutdown destroyed what its callback uses.

    The events executor dispatches it all the same: the callback returns, instead of raising
    in the executor (which ended the process before a get_state could be answered).
    """
    rclpy.init()
    try:
        node = _Ticker()
        node.trigger_configure()
        node.trigger_activate()
        queued = node.timer.callback
        queued()
        assert node.published == 1
        node.trigger_shutdown()
        queued()
        assert node.published == 1
        node.destroy_node()
    finally:
        rclpy.shutdown()
