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
