"""The robot's tension vector: its order and names, uniform samples in the bounds, and
re-simulation (tensions applied to the forward statics, the platform compared with targets).

Order everywhere (config files, arrays, datasets, models, ROS messages): leg-major, then each leg's
tendon list (``RobotConfig.tension_names`` / ``ParallelRobot.tension_names``); for the paper robot
``[leg0 t0, leg0 t1, leg0 t2, leg1 t0, ..., leg2 t2]``, tendon k of a leg at ``tendon_angles_deg[k]``
about its body z. Units: N (tensions), m (positions). The constants below are the paper robot's
(the presets); a robot file's sizes come from its ``RobotConfig``.
"""

from __future__ import annotations

import numpy as np

#: legs of the paper robot (the presets)
N_LEGS = 3
#: tendons per leg of the paper robot
TENDONS_PER_LEG = 3
#: length of the paper robot's tension vector
N_TENSIONS = N_LEGS * TENDONS_PER_LEG
#: names of the tension vector's entries, in order
TENSION_NAMES = tuple(f"leg{i}_t{k}" for i in range(N_LEGS) for k in range(TENDONS_PER_LEG))
#: the physics inverse's pretension floor (N): every tendon stays at least this taut; also the
#: default lower tension bound of the reachable workspace
PRETENSION_N = 0.5


def uniform_tensions(lo, hi, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, N_TENSIONS) tensions (N), each tendon uniform in [lo, hi]: ``lo + (hi - lo) U[0, 1)``
    with ``rng.random((n, N_TENSIONS))`` (so equal seeds give equal arrays in every caller)."""
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    return lo + (hi - lo) * rng.random((int(n), lo.shape[0]))


def random_tensions(robot, n: int, seed: int) -> np.ndarray:
    """(n, M) tensions uniform in ``robot.tension_bounds``, from ``numpy.random.default_rng(seed)``."""
    lo, hi = robot.tension_bounds
    return uniform_tensions(lo, hi, n, np.random.default_rng(int(seed)))


def resimulate(robot, tensions) -> tuple[np.ndarray, np.ndarray]:
    """Apply tensions (N, M) N, clipped to ``robot.tension_bounds``, to ``robot.solve_batch``;
    -> (platform positions (N, 3) m, converged (N,) bool)."""
    lo, hi = robot.tension_bounds
    batch = robot.solve_batch(np.clip(np.asarray(tensions, float), lo, hi))
    return np.asarray(batch.positions, float), np.asarray(batch.converged, bool)


def resimulated_error(robot, targets, tensions) -> np.ndarray:
    """Distance (m) between each target (N, 3) and the platform position its tensions (N, M) reach
    (see :func:`resimulate`); inf where the forward solve did not converge."""
    positions, converged = resimulate(robot, tensions)
    err = np.linalg.norm(positions - np.asarray(targets, float), axis=1)
    return np.where(converged, err, np.inf)
