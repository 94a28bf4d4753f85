"""Launch a closed-loop trial on a ROS 2 Jazzy install: plant, controller, and a bag of the topics.

    ros2 launch hydro_backstepping trial.launch.py
    ros2 launch hydro_backstepping trial.launch.py params_file:=my.yaml bag:=trials/run1 \
        duration:=30.0
    ros2 run hydro_backstepping report trials/run1 --params-file my.yaml

The plant and the controller read the same parameter file (default: config/default.yaml of
the installed package), ``ros2 bag record -s mcap`` records the topics of
``hydro_backstepping.topics.TRIAL_TOPICS`` (the recorder's list), and the launch shuts down
after ``duration`` seconds.  The report then reads the bag; give it the parameter file, since
``ros2 bag record`` does not store it.  Without this launch file, ``scripts/trial`` (or
``ros2 run hydro_backstepping trial``) runs the same trial with the package's own recorder.
"""

import os  # noqa: I001  (ruff counts the launch/ folder of this repository as package launch)

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess, Shutdown, TimerAction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from hydro_backstepping.topics import TRIAL_TOPICS


def generate_launch_description():
    """Plant and controller nodes with one parameter file, ros2 bag record, a time limit."""
    default_params = os.path.join(get_package_share_directory('hydro_backstepping'), 'config',
                                  'default.yaml')
    params_file = LaunchConfiguration('params_file')
    return LaunchDescription([
        DeclareLaunchArgument('params_file', default_value=default_params,
                              description='ROS 2 parameter file for both nodes'),
        DeclareLaunchArgument('bag', default_value='trial_bag',
                              description='bag directory to create (must not exist)'),
        DeclareLaunchArgument('duration', default_value='10.0',
                              description='seconds until the launch shuts down'),
        ExecuteProcess(
            cmd=['ros2', 'bag', 'record', '-s', 'mcap', '-o', LaunchConfiguration('bag'),
                 *[topic.name for topic in TRIAL_TOPICS]],
            output='screen'),
        Node(package='hydro_backstepping', executable='plant_node', name='hydraulic_plant',
             parameters=[params_file], output='screen'),
        Node(package='hydro_backstepping', executable='controller_node',
             name='backstepping_controller', parameters=[params_file], output='screen'),
        TimerAction(period=LaunchConfiguration('duration'),
                    actions=[Shutdown(reason='trial duration reached')]),
    ])
