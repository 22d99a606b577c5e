"""Where the nodes get their robot and inverse model from (pcr_core; errors become StartupError)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

PRESETS = ("accurate", "paper")


def load_model(path: str = ""):
    """``InverseModel`` from ``path`` ('' = the shipped default model)."""
    from pcr_core import InverseModel
    from pcr_core.errors import PCRError

    try:
        return InverseModel.load(path or None)
    except (PCRError, OSError) as exc:
        raise ValueError(f"cannot load inverse model {path or '(shipped default)'}: {exc}") from None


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
        return ParallelRobot.from_file(spec)
    except (PCRError, OSError) as exc:
        raise ValueError(f"cannot build robot {spec or '(from model)'}: {exc}") from None


def train_hint(spec: str) -> str:
    """The commands that train an ANN for the robot ``spec`` (a file or preset name)."""
    name = Path(spec).stem if spec else "robot"
    return (
        f"train one with `pcr generate --robot {spec} --out out/data/{name}` then "
        f"`pcr train out/data/{name} --robot {spec} --out out/model/{name}` and pass "
        f"model_path:=out/model/{name}"
    )


def node_inverse_model(model_path: str, spec: str):
    """(InverseModel or None, ParallelRobot, note) for inverse_node: the model of ``model_path`` ('' =
    the shipped one) and the robot ``spec`` (as ``load_robot``; '' = the model's robot). A model
    trained for another robot (its fingerprint differs) is refused when ``model_path`` names it; the
    shipped one is dropped instead (None: the node runs mode physics) and ``note`` says so in one line
    ('' when the model matches). ValueError with the reason on anything else."""
    from pcr_core.learning.model import ModelMismatchError

    if model_path or not spec:
        model = load_model(model_path)
        robot = load_robot(spec, model)
    else:
        robot = load_robot(spec)  # a bad robot file is the reason, whether a model is installed or not
        try:
            model = load_model("")
        except ValueError:
            model = None
    warm_inverse_kernels(robot)
    if model is None:
        return None, robot, f"no inverse model installed: mode physics (ann needs one: {train_hint(spec)})"
    try:
        model.check_robot(robot)
    except ModelMismatchError as exc:
        if model_path:
            raise ValueError(f"model_path {model_path}: {exc}") from None
        return (
            None,
            robot,
            f"no ANN is trained for robot {spec} (the shipped model is for robot "
            f"{str(model.robot_fingerprint)[:12]}, this one is {robot.fingerprint()[:12]}): running mode "
            f"physics (mode ann / ann+refine need one: {train_hint(spec)})",
        )
    return model, robot, ""


def warm_inverse_kernels(robot) -> None:
    """Load the statics kernels that the physics inverse's tracking step reaches only on some targets
    (``retract`` and ``linearise`` of a state) and its compiled tracking step for ``robot`` now: after
    start-up nothing may compile or load (pcr_core.warmup.LateWork). The tracking step is reached by a
    point at an equilibrium (reachable on any robot, a thin reachable shell too), solved cold and then
    tracked without a time budget: a node's budgeted warm-up may be cut short on a loaded machine."""
    lo, hi = (np.array(b, float) for b in robot.tension_bounds)
    eq = robot.solve(lo)
    x = robot.retract(eq.state[None], np.zeros((1, robot.nx)), np.ones(1))[0]
    robot.linearise(x, lo)
    if robot.n_tensions >= 3:  # a robot that takes position targets
        target = robot.solve(0.5 * (lo + hi)).position
        robot.inverse(target + np.array([1e-5, 0.0, 0.0]), guess=robot.inverse(target))


def pose_refusal(robot) -> str:
    """Why ``robot`` takes no pose targets (one line: too few tensions for six DOF), or '' if it does."""
    from pcr_core.errors import PCRInputError
    from pcr_core.inverse import check_actuation

    try:
        check_actuation(robot, pose=True)
    except PCRInputError as exc:
        return str(exc)
    return ""


def no_model_reason(mode: str, spec: str) -> str:
    """Why ``mode`` cannot run without an ANN for the robot (one line), or '' (mode physics)."""
    if mode == "physics":
        return ""
    return f"mode {mode} needs an ANN trained for robot {spec}; {train_hint(spec)}; or use mode:=physics"


def overridden(node, name: str) -> bool:
    """True if parameter ``name`` was given at start-up (--ros-args -p, a params file, launch), not
    left at its default."""
    return name in getattr(node, "_parameter_overrides", {})


def command_bounds(robot, tension_min: float, tension_max: float):
    """Per-tendon bounds (lo (n,), hi (n,)) N of inverse_node's published commands: the robot's own
    bounds (robot file, per tendon) intersected with [tension_min, tension_max]; ValueError unless
    tension_min < tension_max, both lie within the robot's overall range [min lo, max hi] and every
    tendon keeps a non-empty interval."""
    lo, hi = (np.asarray(b, float) for b in robot.tension_bounds)
    if not tension_min < tension_max:
        raise ValueError(f"tension_min ({tension_min:g}) must be < tension_max ({tension_max:g})")
    if tension_min < lo.min() or tension_max > hi.max():
        raise ValueError(
            f"[tension_min, tension_max] = [{tension_min:g}, {tension_max:g}] N must lie "
            f"within the robot's bounds [{lo.min():g}, {hi.max():g}] N"
        )
    clo, chi = np.maximum(lo, tension_min), np.minimum(hi, tension_max)
    empty = np.flatnonzero(clo >= chi)
    if empty.size:
        i = int(empty[0])
        raise ValueError(
            f"[tension_min, tension_max] = [{tension_min:g}, {tension_max:g}] N leaves no tension for "
            f"{robot.tension_names[i]} (its bounds [{lo[i]:g}, {hi[i]:g}] N in the robot file)"
        )
    return clo, chi


def default_robot(spec: str = ""):
    """Robot for the simulator / trajectory nodes: '' = the shipped model's robot (the 'accurate'
    preset if no model is installed), else as ``load_robot``."""
    if spec:
        return load_robot(spec)
    try:
        return load_model("").make_robot()
    except ValueError:
        return load_robot("accurate")


def load_workspace(robot, log=None, **options):
    """Reachable workspace of ``robot`` (pcr_core.workspace): the shipped one when it matches the
    robot's fingerprint, else the one cached on disk for this robot and ``options`` (of
    compute_workspace), else computed now (seconds) and cached; ``log``: the node's logger, for the
    cache's lines (loaded, computed, or why a cache file was ignored)."""
    from pcr_core.workspace import ReachableWorkspace

    return ReachableWorkspace.load_or_compute(robot, log=log, **options)


#: trajectory_node's workspace (it only places the path): fewer samples, a hull inside the inverse's
PLACEMENT_WORKSPACE = {"n_directions": 100, "n_random": 500}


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
            "added to every applied tension (one value per tendon, N, tension order: 9 for the paper "
            "robot; e.g. a miscalibrated load cell); unset = the plant file's (none)",
            length=0,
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
            "a plant with a lag or a delay runs on this clock: stepped at each command and at this "
            "rate, measured (platform_position, platform_pose, measured_tensions) at this rate only, Hz "
            "(0 = stepped and measured at each command only)",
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
        if v["stiffness_scale"] != 1.0:  # on top of the file's: one number or one per leg
            try:
                scale = np.asarray(kw.get("stiffness_scale", 1.0), float) * v["stiffness_scale"]
                kw["stiffness_scale"] = scale.tolist()
            except (TypeError, ValueError):
                pass  # not numbers: the plant refuses them with its reason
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
