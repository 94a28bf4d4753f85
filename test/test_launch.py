"""launch/trial.launch.py, by its own actions: launch and launch_ros are not installed here.

The launch file is loaded against stand-ins (``support.launch_stubs``) that keep each action's
arguments; its OpaqueFunction runs with the launch arguments, and its event handlers'
callbacks are called as ``ros2 launch`` calls them, with the events a run would bring.
"""

import inspect
from types import SimpleNamespace

import pytest
from rclpy.executors import ExternalShutdownException

from hydro_backstepping.nodes.executors import run_node
from hydro_backstepping.nodes.time_modes.plant_lockstep import END_MESSAGE
from hydro_backstepping.nodes.topics import CONTROLLER_NODE, DIAGNOSTICS, PLANT_NODE, TRIAL_TOPICS
from hydro_backstepping.tools.installed_files import SOURCE_ROOT
from hydro_backstepping.tools.recorder import Recorder

from support.launch_stubs import SHARE, stubbed_launch, trial_actions


@pytest.fixture(scope='module')
def launch_file():
    with stubbed_launch() as module:
        yield module


def kind(action):
    return type(action).__name__


def of_kind(actions, name):
    return [action for action in actions if kind(action) == name]


def processes(actions):
    """Return the controller, plant and recorder actions."""
    nodes = {action.kwargs.get('name'): action for action in actions
             if kind(action) in ('Node', 'LifecycleNode', 'ExecuteProcess')}
    return nodes[CONTROLLER_NODE], nodes[PLANT_NODE], nodes.get('trial_recorder') or nodes.get(
        'ros2_bag_record')


def handlers(actions):
    """{(event handler kind, target): handler} of the registered handlers."""
    return {(kind(action.args[0]), id(action.args[0].kwargs['target_action'])):
            action.args[0] for action in of_kind(actions, 'RegisterEventHandler')}


def exited(action, returncode=0):
    return SimpleNamespace(action=action, returncode=returncode)


def emitted_targets(actions, candidates):
    """Return the candidates each EmitEvent(ShutdownProcess) of ``actions`` matches."""
    return [[candidate for candidate in candidates
             if action.kwargs['event'].kwargs['process_matcher'](candidate)]
            for action in of_kind(actions, 'EmitEvent')]


def test_the_recorder_is_a_node_of_the_launch_with_the_parameter_file(launch_file):
    """Not behind ``ros2 run``: the launch's signal reaches the recorder, which closes the bag."""
    controller, plant, recorder = processes(trial_actions(launch_file, bag='run1'))
    assert kind(recorder) == 'Node'
    assert (recorder.package, recorder.executable) == ('hydro_backstepping', 'recorder')
    params = f'{SHARE}/config/default.yaml'
    assert recorder.arguments == ['--output', 'run1', '--params-file', params,
                                  '--simulated-time']
    for node, executable in ((controller, 'controller_node'), (plant, 'plant_node')):
        assert kind(node) == 'LifecycleNode'  # managed: ros2 lifecycle and launch see states
        assert node.executable == executable
        assert node.parameters[0] == params
    setup = (SOURCE_ROOT / 'setup.py').read_text()
    for executable in ('controller_node', 'plant_node', 'recorder'):
        assert f"'{executable} = hydro_backstepping." in setup


def test_duration_is_simulated_time_in_lockstep_and_wall_time_in_wall_mode(launch_file):
    """As scripts/trial: lockstep hands the duration to the plant, wall mode to a timer."""
    actions = trial_actions(launch_file, duration='6.0')
    _, plant, _ = processes(actions)
    assert plant.parameters[1] == {'time_mode': 'lockstep', 'autostart': True,
                                   'lockstep_duration': 6.0}
    assert not of_kind(actions, 'TimerAction')
    actions = trial_actions(launch_file, duration='6.0', time_mode='wall')
    _, plant, recorder = processes(actions)
    assert plant.parameters[1] == {'time_mode': 'wall', 'autostart': True}
    assert '--simulated-time' not in recorder.arguments
    (timer,) = of_kind(actions, 'TimerAction')
    assert timer.period == 6.0


def test_autostart_false_leaves_both_nodes_to_a_lifecycle_manager(launch_file):
    controller, plant, _ = processes(trial_actions(launch_file, autostart='false'))
    assert controller.parameters[1]['autostart'] is False
    assert plant.parameters[1]['autostart'] is False


def test_a_normal_end_stops_the_nodes_then_the_recorder_then_the_launch(launch_file):
    """Lockstep: the plant's end line stops both nodes; their exits stop the recorder."""
    actions = trial_actions(launch_file)
    controller, plant, recorder = processes(actions)
    registered = handlers(actions)
    output = registered[('OnProcessIO', id(plant))]
    on_exit = {action: registered[('OnProcessExit', id(action))].on_exit
               for action in (controller, plant, recorder)}
    candidates = (controller, plant, recorder)
    assert output.on_stderr(SimpleNamespace(text=b'[INFO] tick')) is None
    stopping = output.on_stderr(SimpleNamespace(text=f'[INFO] {END_MESSAGE}: t = 10'.encode()))
    assert emitted_targets(stopping, candidates) == [[controller], [plant]]
    assert output.on_stdout(SimpleNamespace(text=END_MESSAGE.encode())) == []  # once
    assert on_exit[plant](exited(plant), None) is None  # the controller still runs
    stop_recorder = on_exit[controller](exited(controller), None)
    assert emitted_targets(stop_recorder, candidates) == [[recorder]]
    (shutdown,) = on_exit[recorder](exited(recorder), None)
    assert kind(shutdown) == 'Shutdown'


def test_a_wall_trial_ends_in_the_same_order_when_its_timer_fires(launch_file):
    actions = trial_actions(launch_file, time_mode='wall')
    controller, plant, recorder = processes(actions)
    (timer,) = of_kind(actions, 'TimerAction')
    (function,) = timer.actions
    stopping = function.function(None)
    assert emitted_targets(stopping, (controller, plant, recorder)) == [[controller], [plant]]


@pytest.mark.parametrize('record', ['package', 'ros2bag'])
def test_a_recorder_that_cannot_start_ends_the_launch_with_an_error(launch_file, record):
    """An exit before the duration is over raises: ros2 launch reports it and exits nonzero."""
    actions = trial_actions(launch_file, record=record)
    _, _, recorder = processes(actions)
    on_exit = handlers(actions)[('OnProcessExit', id(recorder))].on_exit
    with pytest.raises(RuntimeError, match='ended \\(exit 1\\) before the trial did .*rosbag2'):
        on_exit(exited(recorder, 1), None)


def test_a_node_that_refuses_its_parameters_ends_the_launch_with_an_error(launch_file):
    actions = trial_actions(launch_file)
    controller, _, _ = processes(actions)
    on_exit = handlers(actions)[('OnProcessExit', id(controller))].on_exit
    with pytest.raises(RuntimeError, match='ended \\(exit 2\\) before the trial did; its '):
        on_exit(exited(controller, 2), None)


def test_ros2_bag_record_gets_the_trial_topics_the_recorder_records(launch_file):
    _, _, recorder = processes(trial_actions(launch_file, record='ros2bag', bag='b'))
    command = recorder.cmd
    assert command[:7] == ['ros2', 'bag', 'record', '-s', 'mcap', '-o', 'b']
    assert command[7] == '--use-sim-time'
    assert command[8:] == [topic.path() for topic in TRIAL_TOPICS]
    assert inspect.signature(Recorder).parameters['topics'].default is TRIAL_TOPICS


def test_without_a_recorder_the_launch_ends_when_both_nodes_have(launch_file):
    actions = trial_actions(launch_file, record='none', time_mode='wall')
    controller, plant, recorder = processes(actions)
    assert recorder is None
    registered = handlers(actions)
    of_kind(actions, 'TimerAction')[0].actions[0].function(None)
    assert registered[('OnProcessExit', id(plant))].on_exit(exited(plant), None) is None
    (shutdown,) = registered[('OnProcessExit', id(controller))].on_exit(exited(controller),
                                                                         None)
    assert kind(shutdown) == 'Shutdown'


def test_a_namespace_moves_the_nodes_the_recorder_and_the_clock(launch_file):
    """Lockstep needs /clock under the namespace, or two rigs in one domain hear each other."""
    controller, plant, recorder = processes(trial_actions(launch_file, namespace='rig1'))
    for node in (controller, plant):
        assert node.namespace == 'rig1'
        assert node.remappings == [('/clock', '/rig1/clock')]
    assert recorder.namespace == 'rig1'
    controller, _, bag_record = processes(trial_actions(launch_file, namespace='rig1',
                                                        record='ros2bag'))
    assert f'/rig1/{TRIAL_TOPICS[0].name}' in bag_record.cmd
    assert DIAGNOSTICS.name in bag_record.cmd  # absolute: the diagnostics tools look there
    controller, _, _ = processes(trial_actions(launch_file))
    assert controller.remappings == []


@pytest.mark.parametrize('interruption', [KeyboardInterrupt, ExternalShutdownException])
def test_a_node_interrupted_while_it_starts_exits_130_without_a_traceback(interruption):
    """A launch that ends while a node is being built (the plant compiles for a while)."""
    def make_node():
        raise interruption()

    assert run_node('plant', make_node, ['plant_node']) == 130
