"""Start the payload weighing on a ROS 2 machine: the three nodes, or all three in one process.

    ros2 launch excavator_payload payload.launch.py params:=/path/to/params.yaml
    ros2 launch excavator_payload payload.launch.py params:=params.yaml pipeline:=false
    use_sim_time:=true ros2 launch excavator_payload payload.launch.py params:=params.yaml
    namespace:=site1

`machine` defaults to the installed share/excavator_payload/config/machine.yaml;
`params` is the PARAMS.yaml written by `excavator-payload identify`. No node is
renamed: a `name` would rename all three nodes inside payload_pipeline.
`namespace` moves every topic and service of the suite (excavator/imu/...,
excavator/payload/...) under it; /diagnostics and /clock stay where ROS tools
expect them.
"""
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition, UnlessCondition
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

from launch import LaunchDescription

PACKAGE = 'excavator_payload'
NODES = ('sensor_ingest', 'torque_computation', 'payload_estimator')


def generate_launch_description() -> LaunchDescription:
    machine = LaunchConfiguration('machine')
    params = LaunchConfiguration('params')
    pipeline = LaunchConfiguration('pipeline')
    namespace = LaunchConfiguration('namespace')
    parameters = [machine, params, {'use_sim_time': LaunchConfiguration('use_sim_time'),
                                    'truck_target_kg': LaunchConfiguration('truck_target_kg')}]
    actions = [
        DeclareLaunchArgument('machine', default_value=PathJoinSubstitution(
            [FindPackageShare(PACKAGE), 'config', 'machine.yaml']),
                              description='machine description YAML'),
        DeclareLaunchArgument('params',
                              description='PARAMS.yaml written by `excavator-payload identify`'),
        DeclareLaunchArgument('pipeline', default_value='true',
                              description='true: payload_pipeline (one process); false: '
                                          'the three nodes'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='follow /clock (a bag replayed with its clock)'),
        DeclareLaunchArgument('truck_target_kg', default_value='0.0',
                              description='load target per truck [kg]'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of the suite (empty: the root namespace)'),
        Node(package=PACKAGE, executable='payload_pipeline', output='screen',
             parameters=parameters, namespace=namespace, condition=IfCondition(pipeline)),
    ]
    actions += [Node(package=PACKAGE, executable=name, output='screen', parameters=parameters,
                     namespace=namespace, condition=UnlessCondition(pipeline)) for name in NODES]
    return LaunchDescription(actions)
