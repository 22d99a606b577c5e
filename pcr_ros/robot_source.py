"""Where the nodes get their robot and inverse model from (pcr_core; errors become StartupError)."""

from __future__ import annotations

PRESETS = ("accurate", "paper")


def load_model(path: str = ""):
    """``InverseModel`` from ``path`` ('' = the shipped default model)."""
    from pcr_core import InverseModel
    from pcr_core.errors import PCRError

    try:
        return InverseModel.load(path or None)
    except (PCRError, OSError) as exc:
        raise ValueError(f"cannot load inverse model {path or '(shipped default)'}: {exc}") from None


def node_robot(robot, spec: str):
    """``robot`` (a ParallelRobot or its RobotConfig) if the nodes' messages can carry its tensions
    (today the paper robot's layout: legs x tendons of ``pcr_ros.messages``), else ValueError saying
    what the nodes take and what still works (pcr_core solves and inverts any robot file)."""
    from pcr_ros import messages

    if tuple(robot.tension_names) != tuple(messages.TENSION_NAMES):
        raise ValueError(
            f"robot {spec or '(from model)'} has {robot.n_tensions} tensions "
            f"({robot.n_legs} legs); the nodes take {messages.N_TENSIONS} "
            f"({messages.N_LEGS} legs x {messages.TENDONS_PER_LEG} tendons, {messages.TENSION_NAMES[0]} .. "
            f"{messages.TENSION_NAMES[-1]}) for now: use pcr solve / pcr inverse --robot for this robot"
        )
    return robot


def load_robot(spec: str = "", model=None):
    """``ParallelRobot``: '' = the robot the model was trained for (shipped model if ``model`` is None),
    a preset name ('accurate', 'paper') or a YAML/JSON config file."""
    from pcr_core import ParallelRobot
    from pcr_core.errors import PCRError

    try:
        if not spec:
            return (model if model is not None else load_model("")).make_robot()
        if spec in PRESETS:
            return ParallelRobot.from_preset(spec)
        robot = ParallelRobot.from_file(spec)
    except (PCRError, OSError) as exc:
        raise ValueError(f"cannot build robot {spec or '(from model)'}: {exc}") from None
    return node_robot(robot, spec)


def default_robot(spec: str = ""):
    """Robot for the simulator / trajectory nodes: '' = the shipped model's robot (the 'accurate'
    preset if no model is installed), else as ``load_robot``."""
    if spec:
        return load_robot(spec)
    try:
        return load_model("").make_robot()
    except ValueError:
        return load_robot("accurate")


def load_workspace(robot):
    """Reachable workspace of ``robot`` (pcr_core.workspace): the shipped one when it matches the
    robot's fingerprint, else computed now (a few seconds)."""
    from pcr_core.workspace import ReachableWorkspace

    return ReachableWorkspace.load_or_compute(robot)


def plant_params():
    """simulator_node parameters of the plant effects (pcr_core.plant); all read-only. They act on top
    of what the ``robot`` parameter names (a preset, a robot file, or a plant file such as
    config/plant_mismatch.yaml)."""
    from pcr_ros.params import Param

    return (
        Param(
            "stiffness_scale",
            1.0,
            "multiplies E and G of the simulated robot (on top of a plant file's stiffness_scale)",
            range=(0.01, 100.0),
            read_only=True,
        ),
        Param(
            "gravity",
            None,
            "gravity (x, y, z) on the simulated legs and platform, m/s^2, base frame; "
            "unset = the plant file's / robot's (none by default)",
            length=3,
            read_only=True,
        ),
        Param(
            "payload_mass",
            0.0,
            "mass added to the simulated platform (payload), kg; acts with gravity",
            range=(0.0, 100.0),
            read_only=True,
        ),
        Param(
            "actuator_time_constant",
            0.0,
            "first-order lag of every applied tension, s (0 = the plant file's, none without one)",
            range=(0.0, 10.0),
            read_only=True,
        ),
        Param(
            "tension_bias",
            None,
            "added to every applied tension (9 values, N, tension order; e.g. a "
            "miscalibrated load cell); unset = the plant file's (none)",
            length=9,
            read_only=True,
        ),
        Param(
            "measurement_delay",
            0.0,
            "platform_position / platform_pose show the plant this long ago, s "
            "(0 = the plant file's, none without one)",
            range=(0.0, 10.0),
            read_only=True,
        ),
        Param(
            "plant_rate_hz",
            100.0,
            "a plant with a lag or a delay is also stepped and published at this "
            "rate between commands, Hz (0 = on commands only)",
            range=(0.0, 2000.0),
            read_only=True,
        ),
    )


def load_plant(spec: str, v: dict, noise_std: float = 0.0, seed: int = 0):
    """``pcr_core.plant.Plant`` for simulator_node: ``spec`` as ``default_robot`` or a plant file (YAML/
    JSON with plant keys, e.g. config/plant_mismatch.yaml), with the node's plant parameters ``v``
    (plant_params), measurement noise (m) and seed applied on top; ValueError with the reason."""
    from pcr_core.errors import PCRError
    from pcr_core.plant import Plant, read_plant_file

    try:
        if spec and spec not in PRESETS:
            robot, kw = read_plant_file(spec)
        else:
            robot, kw = default_robot(spec), {}
        node_robot(robot, spec)  # before the plant sizes its effects from it
        kw["stiffness_scale"] = float(kw.get("stiffness_scale", 1.0)) * v["stiffness_scale"]
        if v["gravity"] is not None:
            kw["gravity"] = v["gravity"]
        if v["payload_mass"]:
            config = robot if not hasattr(robot, "config") else robot.config
            kw["platform_mass"] = float(kw.get("platform_mass", config.platform_mass)) + v["payload_mass"]
        for key in ("actuator_time_constant", "measurement_delay"):
            if v[key]:
                kw[key] = v[key]
        if v["tension_bias"] is not None:
            kw["tension_bias"] = v["tension_bias"]
        if noise_std:
            kw["measurement_noise_std"] = noise_std
        if seed:
            kw["seed"] = seed
        plant = Plant(robot, **kw)
    except (PCRError, OSError) as exc:
        raise ValueError(f"cannot build the simulated plant {spec or '(from model)'}: {exc}") from None
    return plant
