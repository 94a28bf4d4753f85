"""Launch a closed-loop trial on a ROS 2 Jazzy install: plant, controller, and a bag of the topics.

    ros2 launch hydro_backstepping trial.launch.py
    ros2 launch hydro_backstepping trial.launch.py params_file:=my.yaml bag:=trials/run1 \
        duration:=30.0 time_mode:=wall record:=ros2bag
    ros2 run hydro_backstepping report trials/run1

The plant and the controller read the same parameter file (default: config/default.yaml of
the installed package) with ``time_mode`` set by the argument (default ``lockstep``: the plant
is the clock, see docs/time-modes.md).  ``record:=package`` (the default) records with the
package's recorder, which stores the parameter file in the bag; ``record:=ros2bag`` runs
``ros2 bag record -s mcap`` on the topics of ``hydro_backstepping.nodes.topics.TRIAL_TOPICS`` (give
the report ``--params-file`` then); ``record:=none`` records nothing.  Both recorders log in
simulated time in lockstep.  If the recorder ends before the trial does (rosbag2 not
installed, an existing bag folder), the launch shuts down with the reason instead of running
on without a bag.  It shuts down after ``duration`` seconds of wall time; without this launch
file, ``scripts/trial`` (or ``ros2 run hydro_backstepping trial``) runs the same trial for a
duration of simulated time.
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
from launch.conditions import IfCondition
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown as ShutdownEvent
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node

from hydro_backstepping.nodes.topics import CONTROLLER_NODE, PLANT_NODE, TRIAL_TOPICS


def _recorder(context):
    """Return the chosen recorder, and a shutdown with the reason should it end early."""
    kind = LaunchConfiguration('record').perform(context)
    bag = LaunchConfiguration('bag').perform(context)
    lockstep = LaunchConfiguration('time_mode').perform(context) == 'lockstep'
    if kind == 'none':
        return []
    if kind == 'package':
        command = ['ros2', 'run', 'hydro_backstepping', 'recorder', '--output', bag,
                   '--params-file', LaunchConfiguration('params_file').perform(context),
                   *(['--simulated-time'] if lockstep else [])]
    else:
        command = ['ros2', 'bag', 'record', '-s', 'mcap', '-o', bag,
                   *(['--use-sim-time'] if lockstep else []),
                   *[topic.name for topic in TRIAL_TOPICS]]
    recorder = ExecuteProcess(cmd=command, output='screen')
    return [recorder, RegisterEventHandler(OnProcessExit(target_action=recorder, on_exit=[
        LogInfo(msg=f'the recorder ({kind}) ended before the trial did (is rosbag2 installed? '
                    f'does {bag} exist already?): no bag, shutting down'),
        EmitEvent(event=ShutdownEvent(reason='the recorder could not run'))]))]


def generate_launch_description():
    """Plant and controller nodes with one parameter file, a recorder, a time limit."""
    default_params = os.path.join(get_package_share_directory('hydro_backstepping'), 'config',
                                  'default.yaml')
    params_file = LaunchConfiguration('params_file')
    time_mode = LaunchConfiguration('time_mode')
    lockstep = PythonExpression(["'", time_mode, "' == 'lockstep'"])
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
                              description='seconds (wall time) until the launch shuts down'),
        OpaqueFunction(function=_recorder),
        Node(package='hydro_backstepping', executable='controller_node', name=CONTROLLER_NODE,
             parameters=[params_file, {'time_mode': time_mode}], output='screen'),
        Node(package='hydro_backstepping', executable='plant_node', name=PLANT_NODE,
             parameters=[params_file, {'time_mode': time_mode}], output='screen'),
        LogInfo(msg='lockstep: the plant waits at t = 0 until the controller answers',
                condition=IfCondition(lockstep)),
        TimerAction(period=LaunchConfiguration('duration'),
                    actions=[Shutdown(reason='trial duration reached')]),
    ])
