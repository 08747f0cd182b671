"""The demo as a launch file: simulator + controller, and the recorder with record:=true.

    ros2 launch particle_sim demo.launch.py scene:=gas use_sim_time:=true record:=true
"""
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription


def generate_launch_description():
    scene = LaunchConfiguration('scene')
    use_sim_time = LaunchConfiguration('use_sim_time')
    return LaunchDescription([
        DeclareLaunchArgument('scene', default_value='fountain',
                              description='scene name (fountain, gas, curve_flow, orbit) or file path'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='controller and recorder follow the simulator /clock'),
        DeclareLaunchArgument('record', default_value='false', description='also record a bag under bags/'),
        Node(package='particle_sim', executable='simulator', name='simulator', output='screen',
             parameters=[{'scene': scene, 'use_sim_time': use_sim_time}]),
        Node(package='particle_sim', executable='controller', name='controller', output='screen',
             parameters=[{'use_sim_time': use_sim_time}]),
        Node(package='particle_sim', executable='recorder', name='recorder', output='screen',
             parameters=[{'use_sim_time': use_sim_time}], condition=IfCondition(LaunchConfiguration('record'))),
    ])
