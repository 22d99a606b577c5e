"""One inverse facade for every caller (inverse_node, ``pcr inverse``): the three inverse modes, their
warm-start rules, the reachable-workspace pre-check and the physics time budget, written once.

Modes (``INVERSE_MODES``):

- ``ann``: ``InverseModel.predict`` (microseconds); a target outside the model's training workspace
  is refused (``Unreachable``).
- ``ann+refine``: ``ParallelRobot.inverse`` (physics-consistent, least effort) started from the ANN
  guess; while the target moves less than ``WARM_RADIUS_M`` from the previous answer's target, the
  previous answer (tensions + equilibrium + Hessian model) is the warm start instead.
- ``physics``: ``ParallelRobot.inverse`` warm-started from the previous answer (cold from the slack
  robot for the first target).

Both physics modes first classify the target with the reachable workspace: farther than
``WORKSPACE_SLACK_M`` outside its hull -> ``Unreachable`` without solving (the hull can fall slightly
inside the true set between its support points, hence the slack); inside, the inverse has the last
word (not reachable -> ``Unreachable``). ``max_solve_time`` (s) bounds one physics solve: a solve that
runs out of it is ``Unreachable`` with ``timed_out = True`` (the warm start is kept).

No ROS here (pcr_core never imports the ROS client library).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

# loaded with the facade (its callers' start-up), never at the first physics solve or mode switch
import pcr_core.inverse
from pcr_core.errors import PCRInputError
from pcr_core.workspace import ReachableWorkspace

INVERSE_MODES = ("ann", "ann+refine", "physics")
#: ann+refine: targets within this distance of the previous answer's target warm-start from it, m.
WARM_RADIUS_M = 0.002
#: physics modes: targets farther than this outside the reachable-workspace hull are refused, m.
WORKSPACE_SLACK_M = 0.0005


class Unreachable(Exception):
    """The target is refused or not reachable (``reason`` says why; ``timed_out``: out of time)."""

    def __init__(self, reason: str, timed_out: bool = False):
        super().__init__(reason)
        self.reason = reason
        self.timed_out = timed_out


@dataclass
class InverseAnswer:
    """Tensions (n_tensions,) N for a target. ``error_m`` / ``rotation_error_rad``: the physics inverse's own
    residual (None in mode ann, which has no physics estimate); ``result``: the InverseResult (physics
    modes) or None."""

    tensions: np.ndarray
    reachable: bool
    error_m: float | None
    rotation_error_rad: float | None
    solve_time_s: float
    timed_out: bool = False
    result: object = None


def _takes_poses(robot) -> bool:
    """Whether the physics inverse takes pose targets on ``robot`` (enough tensions, see
    :func:`pcr_core.inverse.check_actuation`)."""
    try:
        pcr_core.inverse.check_actuation(robot, pose=True)
    except PCRInputError:
        return False
    return True


class InverseSolver:
    """``solve(target, orientation=None)`` in one of ``INVERSE_MODES`` (see the module docstring).

    model: InverseModel (modes ann, ann+refine); robot: ParallelRobot (physics modes; default: the
    model's robot); workspace: reachable workspace of the robot (physics modes; default: the shipped
    one when it matches the robot, else computed now, a few seconds); max_solve_time: s, None = none.
    """

    def __init__(
        self, mode: str, model=None, robot=None, workspace=None, max_solve_time: float | None = None
    ):
        if mode not in INVERSE_MODES:
            raise ValueError(f"mode {mode!r} is not one of {', '.join(INVERSE_MODES)}")
        if mode != "physics" and model is None:
            raise ValueError(f"mode {mode!r} needs an inverse model")
        if max_solve_time is not None and not (np.isfinite(max_solve_time) and max_solve_time > 0):
            raise ValueError(f"max_solve_time must be > 0 s or None, got {max_solve_time!r}")
        self.mode = mode
        self.model = model
        self.max_solve_time = None if max_solve_time is None else float(max_solve_time)
        self.robot = robot
        self.workspace = workspace
        if mode != "ann":
            if self.robot is None:
                self.robot = model.make_robot()
            if self.workspace is None:
                self.workspace = ReachableWorkspace.load_or_compute(self.robot)
        self._last = None  # previous InverseResult (warm start)
        self._checked = None  # (point, signed distance) of the last workspace evaluation
        if model is not None:
            from pcr_core.learning.model import OutsideWorkspaceError

            self._outside_error = OutsideWorkspaceError

    def warm_up(self, target, modes=None) -> None:
        """Run every path a caller can reach, then forget it: the first real messages pay no lazy
        import, first-call kernel load or cold cache. ``modes``: the modes to warm (default: this one;
        a node that can switch warms ``INVERSE_MODES`` at start-up). Per physics mode: a point cold
        and tracking, a pose after a point, a pose after a pose, a point after a pose, a pose cold and
        a jump of more than ``WARM_RADIUS_M`` (refused warm-up targets are fine; no poses for a robot
        with fewer than six tensions, which takes position targets only)."""
        target = np.asarray(target, float)
        for mode in (self.mode,) if modes is None else modes:
            solver = self if mode == self.mode else self._sibling(mode)
            solver._warm_paths(target)
            solver.reset()

    def _sibling(self, mode: str) -> InverseSolver:
        """A solver of ``mode`` sharing this one's model, robot and workspace (loaded once)."""
        other = InverseSolver(mode, self.model, self.robot, self.workspace, self.max_solve_time)
        self.robot = self.robot if self.robot is not None else other.robot
        self.workspace = self.workspace if self.workspace is not None else other.workspace
        return other

    def _warm_paths(self, target: np.ndarray) -> None:
        dx = np.array([1e-4, 0.0, 0.0])
        R = None
        try:
            R = self.solve(target).result  # cold point
            self.solve(target + dx)  # tracking point
        except Unreachable:
            pass
        R = getattr(R, "rotation", None)
        if R is None:
            R = np.eye(3)
        c, s = math.cos(0.01), math.sin(0.01)
        tilted = np.asarray(R, float) @ np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
        jump = target + [1.5 * WARM_RADIUS_M, 0.0, 0.0]
        steps = [
            (target + 2 * dx, R),  # a pose after a point
            (target + 3 * dx, tilted),  # a pose after a pose
            (target + 2 * dx, None),  # a point after a pose
            None,  # forget: a pose cold
            (target, tilted),
            (jump, None),  # a jump (ann+refine: from the ANN again)
            (jump, tilted),
        ]
        # a robot with too few tensions for a pose (e.g. a single robot of four tendons) takes none
        poses = self.robot is None or _takes_poses(self.robot)
        for step in steps:
            if step is None:
                self.reset()
                continue
            if step[1] is not None and not poses:
                continue
            try:
                self.solve(step[0], orientation=step[1])
            except Unreachable:
                pass
        if self.robot is not None:  # the tracking QP retracts only when its first iteration does not
            nx = self.robot.nx  # converge: whether the paths above did depends on the machine's load
            self.robot.retract(np.zeros((1, nx)), np.zeros((1, nx)), np.ones(1))

    def reset(self) -> None:
        """Forget the warm start (next physics solve starts from the ANN or cold) and the last
        workspace check."""
        self._last = None
        self._checked = None

    def solve(self, target, orientation=None, fallback=None) -> InverseAnswer:
        """Tensions for ``target`` (3,) m, base frame (``orientation``: None, (3, 3) or quaternion
        (x, y, z, w), physics modes only). ``fallback``: a second target tried when ``target`` is
        refused for being outside a workspace (e.g. the uncorrected target of an integral correction).
        Raises ``Unreachable``."""
        try:
            return self._solve(np.asarray(target, float), orientation)
        except Unreachable as exc:
            if fallback is None or exc.timed_out:
                raise
            return self._solve(np.asarray(fallback, float), orientation)

    def _check_workspace(self, target: np.ndarray) -> None:
        """Unreachable if ``target`` lies more than WORKSPACE_SLACK_M outside the hull. The hull's
        signed distance is 1-Lipschitz (a max of unit-normal plane distances), so a target within
        (slack - distance) of the last checked point passes without evaluating it."""
        last = self._checked
        if last is not None and math.dist(last[0], target.tolist()) <= WORKSPACE_SLACK_M - last[1]:
            return
        outside = float(self.workspace.signed_distance(target)[0])
        if outside > WORKSPACE_SLACK_M:
            raise Unreachable(
                f"target {np.round(target, 4).tolist()} m is at least {outside * 1e3:.3g} mm outside "
                "the reachable workspace"
            )
        self._checked = (target.tolist(), outside)

    def _solve(self, target: np.ndarray, orientation) -> InverseAnswer:
        t0 = time.perf_counter()
        if self.mode == "ann":
            if orientation is not None:
                raise Unreachable("mode 'ann' has no orientation input; use ann+refine or physics")
            try:
                tensions = self.model.predict(target)
            except self._outside_error as exc:
                raise Unreachable(str(exc)) from None
            return InverseAnswer(np.asarray(tensions, float), True, None, None, time.perf_counter() - t0)
        self._check_workspace(target)
        prev = self._last
        if self.mode == "ann+refine" and (
            prev is None or np.linalg.norm(target - prev.target) > WARM_RADIUS_M
        ):
            guess = self.model.predict(target, outside="allow")  # a jump: start from the ANN
        else:
            guess = prev  # tracking warm start (None: cold)
        res = self.robot.inverse(target, guess=guess, orientation=orientation, max_time=self.max_solve_time)
        elapsed = time.perf_counter() - t0
        # only a solve the inverse cut short is timed out: a finished answer is kept even if the
        # process was preempted past the budget (wall time is not iteration time)
        if res.timed_out:
            if res.equilibrium is not None:
                self._last = res  # progress so far: the next (re-sent) target continues from it
            raise Unreachable(
                f"target {np.round(target, 4).tolist()} m: no answer within max_solve_time "
                f"{self.max_solve_time * 1e3:.3g} ms ({elapsed * 1e3:.3g} ms)",
                timed_out=True,
            )
        if not bool(res.reachable):
            raise Unreachable(
                f"target {np.round(target, 4).tolist()} m not reachable (closest point "
                f"{float(res.error) * 1e3:.3g} mm away)"
            )
        self._last = res
        return InverseAnswer(
            np.asarray(res.tensions, float),
            True,
            float(res.error),
            float(res.rotation_error),
            elapsed,
            False,
            res,
        )
