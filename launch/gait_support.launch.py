"""The three gait_support nodes for users with a full ROS 2 install (``ros2 launch``).

    ros2 launch gait_support gait_support.launch.py bag:=/path/to/walk.mcap output:=out/run

(The PyPI wheels have no ``launch``; there ``gait-support run`` does the same.) The nodes are the
console scripts of this package, each with its YAML file from config/.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess
from launch.substitutions import LaunchConfiguration


def generate_launch_description():
    share = get_package_share_directory("gait_support")
    cfg = lambda name: os.path.join(share, "config", f"{name}.yaml")  # noqa: E731
    bag, out, model, rate = (LaunchConfiguration(x) for x in ("bag", "output", "model", "rate"))
    return LaunchDescription([
        DeclareLaunchArgument("bag", description="MCAP of gait_support_msgs/GaitState"),
        DeclareLaunchArgument("output", default_value="out/run"),
        DeclareLaunchArgument("model", default_value="default"),
        DeclareLaunchArgument("rate", default_value="1.0"),
        ExecuteProcess(cmd=["gait-support-logger", "--ros-args", "--params-file", cfg("logger"),
                            "-p", ["output:=", out, "/support.mcap"],
                            "-p", ["rrd:=", out, "/support.rrd"]], output="screen"),
        ExecuteProcess(cmd=["gait-support-decomposition", "--ros-args", "--params-file",
                            cfg("decomposition"), "-p", ["model:=", model]], output="screen"),
        ExecuteProcess(cmd=["gait-support-replay", "--ros-args", "--params-file", cfg("replay"),
                            "-p", ["bag:=", bag], "-p", ["rate:=", rate],
                            "-p", "wait_for_subscribers:=2"], output="screen"),
    ])
