"""Launch the inverse, simulator and trajectory nodes (full ROS 2 Jazzy installs).

    ros2 launch pcr_ros pcr.launch.py
    ros2 launch pcr_ros pcr.launch.py namespace:=pcr mode:=ann feedback:=true shape:=figure8 cycles:=0

Without ros2 launch (pip installs), ``ros2 run pcr_ros bringup`` runs the same three nodes in one
process. Topics are relative, so ``namespace`` moves all of them (e.g. /pcr/target, /pcr/tensions).
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue


def generate_launch_description():
    namespace = LaunchConfiguration("namespace")
    args = [
        DeclareLaunchArgument("namespace", default_value="", description="namespace of the three nodes"),
        DeclareLaunchArgument("mode", default_value="ann", choices=["ann", "ann+refine", "physics"],
                              description="inverse_node mode"),
        DeclareLaunchArgument("model_path", default_value="", description="'' = the shipped model"),
        DeclareLaunchArgument("feedback", default_value="false", choices=["true", "false"],
                              description="integral correction from platform_position"),
        DeclareLaunchArgument("shape", default_value="circle",
                              choices=["circle", "figure8", "helix", "line", "waypoints"]),
        DeclareLaunchArgument("size", default_value="0.01", description="path size, m"),
        DeclareLaunchArgument("period", default_value="4.0", description="path period, s"),
        DeclareLaunchArgument("cycles", default_value="0", description="cycles (0 = until stopped)"),
        DeclareLaunchArgument("rate_hz", default_value="50.0", description="setpoint rate, Hz"),
        DeclareLaunchArgument("noise_std", default_value="0.0", description="simulated measurement noise, m"),
    ]
    inverse = Node(
        package="pcr_ros", executable="inverse_node", name="inverse_node", namespace=namespace,
        output="screen",
        parameters=[{
            "mode": LaunchConfiguration("mode"),
            "model_path": LaunchConfiguration("model_path"),
            "feedback_enabled": ParameterValue(LaunchConfiguration("feedback"), value_type=bool),
        }],
    )
    simulator = Node(
        package="pcr_ros", executable="simulator_node", name="simulator_node", namespace=namespace,
        output="screen",
        parameters=[{"noise_std": ParameterValue(LaunchConfiguration("noise_std"), value_type=float)}],
    )
    trajectory = Node(
        package="pcr_ros", executable="trajectory_node", name="trajectory_node", namespace=namespace,
        output="screen",
        parameters=[{
            "shape": LaunchConfiguration("shape"),
            "size": ParameterValue(LaunchConfiguration("size"), value_type=float),
            "period": ParameterValue(LaunchConfiguration("period"), value_type=float),
            "cycles": ParameterValue(LaunchConfiguration("cycles"), value_type=int),
            "rate_hz": ParameterValue(LaunchConfiguration("rate_hz"), value_type=float),
            "exit_when_done": False,
        }],
    )
    return LaunchDescription(args + [inverse, simulator, trajectory])
