"""Start detector, tracker and servo with config/diver_follow.yaml (ROS 2 Jazzy install).

    ros2 launch diver_follow diver_follow.launch.py camera_topic:=/camera/image_raw
    ros2 launch diver_follow diver_follow.launch.py source:=sim use_sim_time:=false

Arguments: camera_topic (remapped to the detector's ``image``), input (raw|compressed),
params_file, use_sim_time (pass true when a bag is played with --clock), source
(camera|sim: sim also starts the closed-loop simulator node, which publishes ``image``),
enabled_at_start (the servo starts enabled: default false on a robot, true with
``source:=sim`` so the simulated camera follows the diver at once).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution, PythonExpression
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare


def generate_launch_description():
    params = LaunchConfiguration("params_file")
    sim_time = LaunchConfiguration("use_sim_time")
    camera = LaunchConfiguration("camera_topic")
    common = [params, {"use_sim_time": sim_time}]
    return LaunchDescription([
        DeclareLaunchArgument(
            "params_file",
            default_value=PathJoinSubstitution([FindPackageShare("diver_follow"), "config",
                                                "diver_follow.yaml"]),
            description="parameter YAML for the three nodes"),
        DeclareLaunchArgument("camera_topic", default_value="image",
                              description="camera topic the detector reads"),
        DeclareLaunchArgument("input", default_value="raw",
                              description="raw (sensor_msgs/Image) or compressed"),
        DeclareLaunchArgument("use_sim_time", default_value="false",
                              description="true when a bag is replayed with /clock"),
        DeclareLaunchArgument("source", default_value="camera",
                              description="camera (or a bag) | sim (closed-loop simulator)"),
        DeclareLaunchArgument(
            "enabled_at_start",
            default_value=PythonExpression(["'true' if '", LaunchConfiguration("source"),
                                            "' == 'sim' else 'false'"]),
            description="start the servo enabled (default: false, true with source:=sim)"),
        Node(package="diver_follow", executable="sim", name="sim", output="screen",
             parameters=common, remappings=[("image", camera)],
             condition=IfCondition(PythonExpression(["'", LaunchConfiguration("source"),
                                                     "' == 'sim'"]))),
        Node(package="diver_follow", executable="detector", name="detector", output="screen",
             parameters=common + [{"input": LaunchConfiguration("input")}],
             remappings=[("image", camera),
                         ("image/compressed", [camera, "/compressed"])]),
        Node(package="diver_follow", executable="tracker", name="tracker", output="screen",
             parameters=common),
        Node(package="diver_follow", executable="servo", name="servo", output="screen",
             parameters=common + [{"enabled_at_start": ParameterValue(
                 LaunchConfiguration("enabled_at_start"), value_type=bool)}]),
    ])
