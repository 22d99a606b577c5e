"""pcr_core: GVS statics, learning and inverse models of a tendon-driven parallel continuum robot.

Physics only here at import time (no torch, no ROS): ``InverseModel`` is imported lazily.
"""

from pcr_core.errors import ConvergenceError, PCRError, PCRInputError
from pcr_core.rod import Rod

__version__ = "0.1.0"

__all__ = [
    "ParallelRobot",
    "RobotConfig",
    "Rod",
    "InverseModel",
    "PCRError",
    "PCRInputError",
    "ConvergenceError",
    "__version__",
]


def __getattr__(name):
    if name in ("ParallelRobot", "Equilibrium", "BatchEquilibrium"):
        from pcr_core import closed_chain

        return getattr(closed_chain, name)
    if name == "RobotConfig":
        from pcr_core.config import RobotConfig

        return RobotConfig
    if name == "InverseModel":
        from pcr_core.learning.model import InverseModel

        return InverseModel
    raise AttributeError(f"module 'pcr_core' has no attribute {name!r}")
