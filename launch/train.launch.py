"""Train over ROS 2 with a full ROS install: ``ros2 launch rvmtd_ros train.launch.py``.

Arguments: world (s1), method (rvmtd), episodes (100), seed (0), out (runs/launch), robots
(1: robots in one simulator, all learning into one model), shared_world (false: each
robot in a world of its own; true: one world, the robots obstacles to each other). The
same three nodes as ``rvmtd-train``: simulator in lockstep, learner, recorder.
"""

from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node

from launch import LaunchDescription


def generate_launch_description():
    world = LaunchConfiguration('world')
    out = LaunchConfiguration('out')
    seed = LaunchConfiguration('seed')
    robots = LaunchConfiguration('robots')
    return LaunchDescription([
        DeclareLaunchArgument('world', default_value='s1'),
        DeclareLaunchArgument('method', default_value='rvmtd'),
        DeclareLaunchArgument('episodes', default_value='100'),
        DeclareLaunchArgument('seed', default_value='0'),
        DeclareLaunchArgument('out', default_value='runs/launch'),
        DeclareLaunchArgument('robots', default_value='1'),
        DeclareLaunchArgument('shared_world', default_value='false'),
        Node(package='rvmtd_ros', executable='simulator', output='screen',
             parameters=[{'world': world, 'lockstep': True, 'seed': seed,
                          'robots': robots,
                          'shared_world': LaunchConfiguration('shared_world')}]),
        Node(package='rvmtd_ros', executable='learner', output='screen', parameters=[{
            'world': world, 'method': LaunchConfiguration('method'),
            'episodes': LaunchConfiguration('episodes'), 'seed': seed, 'robots': robots,
            'model_path': PathJoinSubstitution([out, 'model.npz']),
            'results_path': PathJoinSubstitution([out, 'results.csv'])}]),
        Node(package='rvmtd_ros', executable='recorder', output='screen',
             parameters=[{'bag_path': PathJoinSubstitution([out, 'bag']), 'robots': robots}]),
    ])
