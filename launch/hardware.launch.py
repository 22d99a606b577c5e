"""Drive a real robot: inverse_node alone, managed (lifecycle), wired to a tendon controller and a mocap.

    ros2 launch pcr_ros hardware.launch.py
    ros2 launch pcr_ros hardware.launch.py commands_topic:=/tendon_controller/commands \
        pose_topic:=/vrpn_mocap/pcr_platform/pose frame_id:=world feedback:=true
    ros2 launch pcr_ros hardware.launch.py params_file:=my_robot.yaml robot:=my_robot.yaml autostart:=false
    ros2 launch pcr_ros hardware.launch.py --show-args

Starts ``inverse_lifecycle_node`` (node name ``inverse_node``) and, unless ``autostart:=false``,
configures it and activates it once configured (launch_ros lifecycle events); with
``autostart:=false`` it waits for ``ros2 lifecycle set /inverse_node configure`` / ``activate``. The
commands go to ``commands_topic`` (std_msgs/Float64MultiArray, N, tension order leg0_t0 ... leg2_t2:
the ``~/commands`` topic of a ros2_controllers forward_command_controller); the feedback comes from a
motion-capture driver on ``pose_topic`` (geometry_msgs/PoseStamped; ``position_from_pose`` lets its
position close the loop) or ``position_topic`` (PointStamped); both subscriptions are best-effort, so
sensor-data publishers match, and a message in a frame other than ``frame_id`` is refused. An empty
argument leaves its parameter to ``params_file`` (or the node's default); the others win over the file.
Wiring a robot step by step: docs/hardware.md. The launch packages are imported where they are used:
the tables and ``inverse_node_settings`` below load without them (the tests use them).
"""

#: launch argument -> (default, description)
ARGUMENTS = {
    "namespace": ("", "namespace of inverse_node (its relative topics move with it)"),
    "commands_topic": (
        "/tendon_controller/commands",
        "where the tensions go (remap of tensions): Float64MultiArray, N, tension order; the "
        "forward_command_controller's ~/commands",
    ),
    "tension_state_topic": ("tension_state", "the same command as a stamped JointState (remap)"),
    "measured_tensions_topic": (
        "measured_tensions",
        "the actuator's applied tensions, JointState effort N (load cells), read at activation (remap)",
    ),
    "pose_topic": (
        "platform_pose",
        "motion-capture PoseStamped of the platform (remap of platform_pose; best-effort input)",
    ),
    "position_topic": (
        "platform_position",
        "measured platform position, PointStamped (remap of platform_position; best-effort input)",
    ),
    "robot": ("", "robot file or preset ('' = the robot the model was trained for)"),
    "model_path": ("", "inverse model file or directory ('' = the shipped model)"),
    "params_file": ("", "ROS parameter file with an inverse_node section ('' = none)"),
    "frame_id": ("", "base frame of targets and measurements, e.g. the mocap's frame ('' = pcr_base)"),
    "feedback": ("", "true: integral correction from the measurements (feedback_enabled)"),
    "position_from_pose": ("true", "the position of pose_topic's poses closes the position loop"),
    "mode": ("", "inverse mode: ann | ann+refine | physics"),
    "tension_min": ("", "lowest tension ever published, N"),
    "tension_max": ("", "highest tension ever published, N"),
    "max_slew_rate": ("", "largest tension change rate, N/s"),
    "command_timeout": ("", "no valid target for this long -> timeout_action, s (0 = off)"),
    "timeout_action": ("", "hold | release (ramp to tension_min)"),
    "startup_wait": ("", "wait this long for measured_tensions at activation, s"),
    "autostart": ("true", "configure and activate at once (false: wait for ros2 lifecycle set)"),
    "log_level": ("info", "log level of inverse_node (debug, info, warn, error)"),
}
#: inverse_node topic -> the launch argument that remaps it
REMAPS = {
    "tensions": "commands_topic",
    "tension_state": "tension_state_topic",
    "measured_tensions": "measured_tensions_topic",
    "platform_pose": "pose_topic",
    "platform_position": "position_topic",
}
#: inverse_node parameter -> (launch argument, type); an empty argument sets nothing
PARAMETERS = {
    "robot": ("robot", "str"),
    "model_path": ("model_path", "str"),
    "frame_id": ("frame_id", "str"),
    "feedback_enabled": ("feedback", "bool"),
    "position_from_pose": ("position_from_pose", "bool"),
    "mode": ("mode", "str"),
    "tension_min": ("tension_min", "float"),
    "tension_max": ("tension_max", "float"),
    "max_slew_rate": ("max_slew_rate", "float"),
    "command_timeout": ("command_timeout", "float"),
    "timeout_action": ("timeout_action", "str"),
    "startup_wait": ("startup_wait", "float"),
}


def _typed(text: str, kind: str):
    if kind == "bool":
        if text.lower() not in ("true", "false"):
            raise ValueError(f"expected true or false, got {text!r}")
        return text.lower() == "true"
    return float(text) if kind == "float" else text


def inverse_node_settings(arg: dict) -> tuple[list, list]:
    """(parameters, remappings) of inverse_node from the launch arguments' values (strings): the
    params_file first, then every non-empty argument's parameter (they win); a remap for each topic
    argument that names another topic. Plain Python (the tests start the node with it, no launch)."""
    parameters = [arg["params_file"]] if arg["params_file"] else []
    parameters.append({p: _typed(arg[a], kind) for p, (a, kind) in PARAMETERS.items() if arg[a] != ""})
    remappings = [(topic, arg[a]) for topic, a in REMAPS.items() if arg[a] != topic]
    return parameters, remappings


def _inverse_node(context):
    from launch.actions import EmitEvent, RegisterEventHandler
    from launch.conditions import IfCondition
    from launch.events import matches_action
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import LifecycleNode
    from launch_ros.event_handlers import OnStateTransition
    from launch_ros.events.lifecycle import ChangeState
    from lifecycle_msgs.msg import Transition

    arg = {name: LaunchConfiguration(name).perform(context) for name in ARGUMENTS}
    parameters, remappings = inverse_node_settings(arg)
    node = LifecycleNode(
        package="pcr_ros",
        executable="inverse_lifecycle_node",
        name="inverse_node",
        namespace=arg["namespace"],
        output="screen",
        parameters=parameters,
        remappings=remappings,
        arguments=["--ros-args", "--log-level", arg["log_level"]],
    )
    autostart = IfCondition(LaunchConfiguration("autostart"))
    configure = EmitEvent(
        event=ChangeState(
            lifecycle_node_matcher=matches_action(node), transition_id=Transition.TRANSITION_CONFIGURE
        ),
        condition=autostart,
    )
    activate = RegisterEventHandler(  # after the first configure only: later ones are the operator's
        OnStateTransition(
            target_lifecycle_node=node,
            start_state="configuring",
            goal_state="inactive",
            handle_once=True,
            entities=[
                EmitEvent(
                    event=ChangeState(
                        lifecycle_node_matcher=matches_action(node),
                        transition_id=Transition.TRANSITION_ACTIVATE,
                    )
                )
            ],
        ),
        condition=autostart,
    )
    return [activate, node, configure]


def generate_launch_description():
    """Every argument of ARGUMENTS declared (``--show-args`` lists them), then inverse_node."""
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction

    args = [
        DeclareLaunchArgument(name, default_value=default, description=description)
        for name, (default, description) in ARGUMENTS.items()
    ]
    return LaunchDescription(args + [OpaqueFunction(function=_inverse_node)])
