"""Launch the inverse, simulator and trajectory nodes (a ROS 2 Jazzy install with ros2launch).

    ros2 launch pcr_ros pcr.launch.py
    ros2 launch pcr_ros pcr.launch.py cycles:=1 exit_when_done:=true bag_path:=run1
    ros2 launch pcr_ros pcr.launch.py namespace:=pcr mode:=ann feedback:=true shape:=figure8
    ros2 launch pcr_ros pcr.launch.py shape:=waypoints waypoints_file:=/path/to/points.csv
    ros2 launch pcr_ros pcr.launch.py mode:=physics qos_depth:=10 cpu_dma_latency_us:=0 rate_hz:=1000.0
    ros2 launch pcr_ros pcr.launch.py robot:=config/robots/four_leg_two_tendon.yaml mode:=physics
    ros2 launch pcr_ros pcr.launch.py --show-args

Without ros2 launch (pip installs), ``ros2 run pcr_ros bringup`` runs the same three nodes in one
process. Topics are relative, so ``namespace`` moves all of them (e.g. /pcr/target, /pcr/tensions).
With ``exit_when_done:=true`` the trajectory node ends after ``cycles`` cycles and the whole launch
shuts down with it (exit code 0); by default (false) the nodes run until Ctrl-C.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, RegisterEventHandler, Shutdown
from launch.conditions import IfCondition
from launch.event_handlers import OnProcessExit
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

#: launch argument -> (default, description, value type, choices)
ARGUMENTS = {
    "namespace": ("", "namespace of the three nodes", None, None),
    "robot": (
        "",
        "robot of the three nodes: a preset (accurate, paper) or a robot file, e.g. "
        "config/robots/four_leg_two_tendon.yaml ('' = the shipped model's robot; a robot no ANN "
        "was trained for needs mode:=physics)",
        str,
        None,
    ),
    "mode": ("ann", "inverse_node mode", str, ["ann", "ann+refine", "physics"]),
    "model_path": ("", "inverse model file or directory; '' = the shipped model", str, None),
    "feedback": ("false", "integral correction from platform_position", bool, ["true", "false"]),
    "noise_std": ("0.0", "simulated measurement noise, m", float, None),
    "shape": ("circle", "setpoint path", str, ["circle", "figure8", "helix", "line", "waypoints"]),
    "size": ("0.01", "path size (radius, half-width, amplitude), m", float, None),
    "period": ("4.0", "duration of one cycle, s", float, None),
    "cycles": ("0", "cycles to run (0 = until stopped)", int, None),
    "rate_hz": ("50.0", "setpoint rate, Hz", float, None),
    "waypoints_file": ("", "shape waypoints: CSV (x,y,z rows, m) or YAML list of [x, y, z]", str, None),
    "output_csv": ("", "tracking samples written to this CSV at the end ('' = none)", str, None),
    "output_plot": ("", "tracking figure written to this PNG at the end ('' = none)", str, None),
    "bag_path": ("", "record the run to this new rosbag2 (MCAP) directory ('' = no recording)", str, None),
    "exit_when_done": (
        "false",
        "end the trajectory node after the last cycle and shut the launch down",
        bool,
        ["true", "false"],
    ),
    "qos_depth": (
        "1",
        "inverse_node's input queue (1 = latest wins; 10 for a 1 kHz physics stream)",
        int,
        None,
    ),
    "cpu_dma_latency_us": (
        "-1",
        "inverse and simulator nodes: keep the CPUs out of idle states slower than this "
        "to leave, us (0 = poll; needs write access to /dev/cpu_dma_latency; -1 = system)",
        int,
        None,
    ),
}


def _value(name):
    value_type = ARGUMENTS[name][2]
    return ParameterValue(LaunchConfiguration(name), value_type=value_type)


def generate_launch_description():
    args = [
        DeclareLaunchArgument(
            name, default_value=default, description=description, **({"choices": choices} if choices else {})
        )
        for name, (default, description, _type, choices) in ARGUMENTS.items()
    ]
    namespace = LaunchConfiguration("namespace")
    inverse = Node(
        package="pcr_ros",
        executable="inverse_node",
        name="inverse_node",
        namespace=namespace,
        output="screen",
        parameters=[
            {
                "robot": _value("robot"),
                "mode": _value("mode"),
                "model_path": _value("model_path"),
                "feedback_enabled": _value("feedback"),
                "qos_depth": _value("qos_depth"),
                "cpu_dma_latency_us": _value("cpu_dma_latency_us"),
            }
        ],
    )
    simulator = Node(
        package="pcr_ros",
        executable="simulator_node",
        name="simulator_node",
        namespace=namespace,
        output="screen",
        parameters=[
            {
                "robot": _value("robot"),
                "noise_std": _value("noise_std"),
                "cpu_dma_latency_us": _value("cpu_dma_latency_us"),
            }
        ],
    )
    trajectory = Node(
        package="pcr_ros",
        executable="trajectory_node",
        name="trajectory_node",
        namespace=namespace,
        output="screen",
        parameters=[
            {
                name: _value(name)
                for name in (
                    "robot",
                    "shape",
                    "size",
                    "period",
                    "cycles",
                    "rate_hz",
                    "waypoints_file",
                    "output_csv",
                    "output_plot",
                    "bag_path",
                    "exit_when_done",
                )
            }
        ],
    )
    done = RegisterEventHandler(
        OnProcessExit(target_action=trajectory, on_exit=[Shutdown(reason="trajectory finished")]),
        condition=IfCondition(LaunchConfiguration("exit_when_done")),
    )
    return LaunchDescription(args + [inverse, simulator, trajectory, done])
