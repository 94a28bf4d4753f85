"""Launch a closed-loop trial on a ROS 2 Jazzy install: plant, controller, and a bag of the topics.

    ros2 launch hydro_backstepping trial.launch.py
    ros2 launch hydro_backstepping trial.launch.py params_file:=my.yaml bag:=trials/run1 \
        duration:=30.0 time_mode:=wall record:=ros2bag namespace:=rig1
    ros2 run hydro_backstepping report trials/run1

The plant and the controller are managed nodes (``LifecycleNode``, docs/nodes.md): with
``autostart:=true`` (the default) each configures and activates itself; ``autostart:=false``
leaves them unconfigured for a lifecycle manager or ``ros2 lifecycle set <node> configure``,
then ``activate``.  They read the same parameter file (default: config/default.yaml of
the installed package) with ``time_mode`` set by the argument (default ``lockstep``: the plant
is the clock, see docs/time-modes.md).  ``record:=package`` (the default) records with the
package's recorder (a node of this launch, so it gets the launch's signal itself and closes
the bag), which stores the parameter file in the bag; ``record:=ros2bag`` runs ``ros2 bag
record -s mcap`` on the topics of ``hydro_backstepping.nodes.topics.TRIAL_TOPICS`` (give the report
``--params-file`` then); ``record:=none`` records nothing.  Both recorders log in simulated
time in lockstep.  ``namespace:=NS`` puts the nodes, their topics and the recorder under
``/NS`` and remaps ``/clock`` to ``/NS/clock``, so two rigs share a domain.

``duration`` means what it means to ``scripts/trial``: in lockstep, seconds of simulated time
(the plant stops at it by itself, ``lockstep_duration``, and says so); in wall mode, seconds of
wall time.  Then the nodes stop first (SIGINT to the controller and the plant), the recorder
once both have ended, and the launch with it: the recorder has the nodes' last messages.  A
node or recorder that ends before that (bad parameters, rosbag2 not installed, an existing
bag folder) ends the launch with the reason and a nonzero exit code.
"""

import os  # noqa: I001  (ruff counts the launch/ folder of this repository as package launch)

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import (
    DeclareLaunchArgument,
    EmitEvent,
    ExecuteProcess,
    LogInfo,
    OpaqueFunction,
    RegisterEventHandler,
    Shutdown,
    TimerAction,
)
from launch.event_handlers import OnProcessExit, OnProcessIO
from launch.events import matches_action
from launch.events.process import ShutdownProcess
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode, Node

from hydro_backstepping.nodes.time_modes.plant_lockstep import END_MESSAGE
from hydro_backstepping.nodes.topics import CONTROLLER_NODE, PLANT_NODE, TRIAL_TOPICS

RECORDER_NODE = 'trial_recorder'


class TrialEnd:
    """The order a trial ends in: the nodes first, the recorder once both ended, then all.

    ``stopping`` is set once the duration is over; an exit before that is premature, and
    ends the launch with an error (``ros2 launch`` exits nonzero).
    """

    def __init__(self, nodes, recorder):
        self.nodes, self.recorder = nodes, recorder
        self.stopping = False
        self._ended = []

    def stop_nodes(self, reason):
        """Return the actions that stop the nodes (once): the trial's duration is over."""
        if self.stopping:
            return []
        self.stopping = True
        return [LogInfo(msg=f'{reason}: stopping the controller and the plant, then the '
                            f'recorder'),
                *(EmitEvent(event=ShutdownProcess(process_matcher=matches_action(node)))
                  for node in self.nodes)]

    def on_plant_output(self, event):
        """Lockstep: once the plant says it reached the end, stop the nodes."""
        if END_MESSAGE in event.text.decode(errors='replace'):
            return self.stop_nodes('the plant reached the trial duration')
        return None

    def on_exit(self, event, _context):
        """Take the next step of the ending when a node or the recorder ended, or fail.

        Raises
        ------
        RuntimeError
            When it ended before the trial's duration was over (launch reports the message
            and exits nonzero).
        """
        action = event.action
        if not self.stopping:
            raise RuntimeError(
                f'{action.name} ended (exit {event.returncode}) before the trial did'
                + (' (is rosbag2 installed? does the bag folder exist already?): no bag'
                   if action is self.recorder else '') + '; its output above says why')
        self._ended.append(action)
        nodes_ended = all(any(node is ended for ended in self._ended) for node in self.nodes)
        if action is self.recorder or (nodes_ended and self.recorder is None):
            return [Shutdown(reason='trial complete')]
        if nodes_ended:
            return [EmitEvent(event=ShutdownProcess(
                process_matcher=matches_action(self.recorder)))]
        return None


def namespaced(namespace, name):
    """Return the absolute name of ``name`` under ``namespace`` ('' for the root).

    An absolute ``name`` (``/diagnostics``) stays as it is.
    """
    if name.startswith('/'):
        return name
    return f'/{namespace.strip("/")}/{name}' if namespace.strip('/') else f'/{name}'


def _recorder(kind, bag, params_file, namespace, lockstep):
    """Return the chosen recorder's action (None for ``none``)."""
    if kind == 'none':
        return None
    if kind == 'package':
        return Node(package='hydro_backstepping', executable='recorder', name=RECORDER_NODE,
                    namespace=namespace, output='screen',
                    arguments=['--output', bag, '--params-file', params_file,
                               *(['--simulated-time'] if lockstep else [])])
    command = ['ros2', 'bag', 'record', '-s', 'mcap', '-o', bag,
               *(['--use-sim-time'] if lockstep else []),
               *[namespaced(namespace, topic.name) for topic in TRIAL_TOPICS]]
    return ExecuteProcess(cmd=command, output='screen', name='ros2_bag_record')


def _trial(context):
    """Return the nodes, the recorder and the handlers that end the trial in order."""
    def argument(name):
        return LaunchConfiguration(name).perform(context)

    params_file, time_mode, namespace = (argument(name) for name in
                                         ('params_file', 'time_mode', 'namespace'))
    lockstep = time_mode == 'lockstep'
    duration = float(argument('duration'))
    remappings = [('/clock', namespaced(namespace, 'clock'))] if namespace.strip('/') else []

    autostart = argument('autostart') == 'true'

    def node(executable, name, **extra):
        return LifecycleNode(package='hydro_backstepping', executable=executable, name=name,
                             namespace=namespace, remappings=remappings, output='screen',
                             parameters=[params_file, {'time_mode': time_mode,
                                                       'autostart': autostart, **extra}])

    controller = node('controller_node', CONTROLLER_NODE)
    plant = node('plant_node', PLANT_NODE,
                 **({'lockstep_duration': duration} if lockstep else {}))
    recorder = _recorder(argument('record'), argument('bag'), params_file, namespace, lockstep)
    end = TrialEnd((controller, plant), recorder)
    actions = [controller, plant] if recorder is None else [recorder, controller, plant]
    actions += [RegisterEventHandler(OnProcessExit(target_action=action, on_exit=end.on_exit))
                for action in actions]
    if lockstep:
        actions += [LogInfo(msg='lockstep: the plant waits at t = 0 until the controller '
                                'answers'),
                    RegisterEventHandler(OnProcessIO(target_action=plant,
                                                     on_stderr=end.on_plant_output,
                                                     on_stdout=end.on_plant_output))]
    else:
        actions.append(TimerAction(period=duration, actions=[OpaqueFunction(
            function=lambda _: end.stop_nodes('trial duration reached'))]))
    return actions


def generate_launch_description():
    """Plant and controller nodes with one parameter file, a recorder, an ordered end."""
    default_params = os.path.join(get_package_share_directory('hydro_backstepping'), 'config',
                                  'default.yaml')
    return LaunchDescription([
        DeclareLaunchArgument('params_file', default_value=default_params,
                              description='ROS 2 parameter file for both nodes'),
        DeclareLaunchArgument('time_mode', default_value='lockstep',
                              choices=['lockstep', 'wall'],
                              description='lockstep: simulated time; wall: steady clock'),
        DeclareLaunchArgument('record', default_value='package',
                              choices=['package', 'ros2bag', 'none'],
                              description='which recorder writes the bag'),
        DeclareLaunchArgument('bag', default_value='trial_bag',
                              description='bag directory to create (must not exist)'),
        DeclareLaunchArgument('duration', default_value='10.0',
                              description='seconds of control: simulated in lockstep, wall '
                                          'time in wall mode (as scripts/trial)'),
        DeclareLaunchArgument('autostart', default_value='true', choices=['true', 'false'],
                              description='true: each node configures and activates itself; '
                                          'false: they wait unconfigured for a lifecycle '
                                          'manager or ros2 lifecycle set'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of the nodes and topics; /clock is '
                                          'remapped under it'),
        OpaqueFunction(function=_trial),
    ])
