"""The finger graph for a normal ROS 2 install: `ros2 launch finger_bringup finger.launch.py`.

The same nodes and parameter files as `finger run` (config/run_pi.yaml). Arguments:
namespace (default finger), controller (pi), max_steps (0: run until stopped).
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

CONTROLLERS = {"pi": ("fmc_controller", "pi_controller", "pi_controller.yaml")}


def generate_launch_description():
    config = os.path.join(get_package_share_directory("finger_bringup"), "config")
    namespace = LaunchConfiguration("namespace")
    package, executable, params = CONTROLLERS["pi"]
    return LaunchDescription([
        DeclareLaunchArgument("namespace", default_value="finger"),
        DeclareLaunchArgument("max_steps", default_value="0", description="0: run until stopped"),
        Node(package="finger_sim", executable="finger_sim", name="finger_sim", namespace=namespace,
             parameters=[os.path.join(config, "finger_sim.yaml"), {"max_steps": LaunchConfiguration("max_steps")}]),
        Node(package="finger_sim", executable="reference_publisher", name="reference_publisher",
             namespace=namespace, parameters=[os.path.join(config, "reference_publisher.yaml")]),
        Node(package=package, executable=executable, name=executable, namespace=namespace,
             parameters=[os.path.join(config, params)]),
    ])
