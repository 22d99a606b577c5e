"""Where trajectory_node's default path goes (pure: numpy and the robot's statics, no ROS).

- In the workspace (:func:`place_in_workspace`): the shape about rest x, y at the middle of the
  heights where every point of it lies inside the workspace (the inverse model's training domain, or
  the robot's reachable hull), scaled down by ``PATH_SCALES`` in turn where it fits at no height.
- On a thin shell (:func:`place_on_shell`; the reachable set of a stiff rod that barely shortens,
  ``pcr_core.workspace.TangentFrame.thin``): the shape's offsets (x, y; the z part, which points off
  the shell, is dropped and said so) laid in the shell's tangent plane at the middle of the tension
  box, mapped to a closed loop of tensions (pseudo-inverse of dp/dT) and played as the forward
  equilibria of that loop (a periodic spline through them, ``SHELL_STEP`` apart): every setpoint is a
  position the robot reaches. One mechanism for every shape (circle, figure8, helix, line).
- Waypoints are the user's and never moved: :func:`unreachable_waypoints` names each one the physics
  inverse cannot reach and how far off it is.

Each returns what the node logs as ``notes`` (level, line) instead of logging itself.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

import pcr_core.inverse  # noqa: F401  (robot.inverse's module: imported at start-up, never in a callback)
from pcr_core.workspace import DEFAULT_MIN_TENSION, tension_box
from pcr_ros.trajectories import SampledPath, path, pose_path

#: The factors the path's size is scaled down by, in turn, where it fits the robot's workspace at no
#: height (or its loop of tensions leaves the box on a thin shell).
PATH_SCALES = (1.0, 0.7, 0.5, 0.35, 0.25, 0.18, 0.12, 0.08, 0.05)
#: Forward equilibria along a path on a thin shell per cycle (a periodic spline between them): at
#: least SHELL_SAMPLES, and at most SHELL_STEP m of path apart (the spline between them stays on
#: the shell to far below the inverse's 1e-6 m: a 2-turn helix at 128 samples left it by 4 um)
SHELL_SAMPLES = 128
SHELL_STEP = 2.5e-4
#: Shapes laid on a thin shell (waypoints are the user's points: never moved).
SHELL_SHAPES = ("circle", "figure8", "helix", "line")


@dataclass
class Placement:
    """A default path: ``centre`` (3,) m, ``size`` m and ``height`` m (helix) after any scaling,
    ``sampled`` (the path on a thin shell, else None: the shape about ``centre``), ``notes``
    ((level, line) for the node's log: "info" or "warn")."""

    centre: np.ndarray
    size: float
    height: float
    sampled: SampledPath | None = None
    notes: list = field(default_factory=list)

    def positions(self, shape: str, s, *, turns: int = 2, direction=(1.0, 0.0, 0.0)) -> np.ndarray:
        """Setpoint positions (N, 3) m at phases ``s`` (cycles), as trajectory_node streams them."""
        if self.sampled is not None:
            return self.sampled(s)
        return path(shape, s, self.centre, self.size, turns=turns, height=self.height, direction=direction)


def shape_offsets(shape: str, s, size: float, *, turns: int = 2, height: float = 0.01, direction=(1, 0, 0)):
    """Offsets (N, 3) m of ``shape`` from its centre at phases ``s`` (cycles)."""
    return path(shape, s, np.zeros(3), size, turns=turns, height=height, direction=direction)


def place_in_workspace(
    shape: str, size: float, rest, inside, z_range, *, scales=PATH_SCALES, what: str = "robot's", **shape_kw
) -> Placement:
    """The shape about (rest x, rest y, z) with z the middle of the heights in ``z_range`` (lo, hi) m
    (41 of them tried) where ``inside`` (a predicate on (N, 3) points) holds for every point, at the
    first of ``scales`` that fits (the helix's height scaled alike); centred on ``rest`` with a
    warning where none fits."""
    s = np.linspace(0.0, 1.0, 200, endpoint=False)
    height = float(shape_kw.pop("height", 0.01))
    ok = []
    for scale in scales:
        for z in np.linspace(z_range[0], z_range[1], 41):
            c = np.array([rest[0], rest[1], z])
            pts, _ = pose_path(shape, s, c, size * scale, height=height * scale, **shape_kw)
            if bool(np.all(inside(pts))):
                ok.append(z)
        if ok:
            break
    rest = np.asarray(rest, float)
    if not ok:
        line = (
            f"no height puts the whole path inside the {what} workspace; centring it "
            "on the rest position (targets outside will be refused by inverse_node)"
        )
        return Placement(rest.copy(), size, height, notes=[("warn", line)])
    notes = []
    if scale < 1.0:
        notes.append(
            (
                "warn",
                f"the {size * 1e3:g} mm {shape} fits the {what} workspace at no height: "
                f"scaled to {size * scale * 1e3:g} mm",
            )
        )
    centre = np.array([rest[0], rest[1], 0.5 * (min(ok) + max(ok))])
    return Placement(centre, size * scale, height * scale, notes=notes)


def place_on_shell(robot, frame, shape: str, size: float, *, scales=PATH_SCALES, **shape_kw) -> Placement:
    """The shape on the thin reachable shell of ``robot`` (see the module docstring): centre the
    equilibrium at ``frame`` (:class:`pcr_core.workspace.TangentFrame`, the middle of the tension
    box), scaled down (a warning) until the loop's tensions stay in the box; centred on the rest
    position with a warning where no scale does or the statics fail along the loop."""
    height = float(shape_kw.get("height", 0.01))
    rest = np.asarray(robot.rest_position, float)
    lo, hi = tension_box(robot, DEFAULT_MIN_TENSION)
    fine = shape_offsets(shape, np.arange(4096) / 4096, size, **shape_kw)[:, :2]
    length = float(np.linalg.norm(np.diff(np.vstack([fine, fine[:1]]), axis=0), axis=1).sum())
    k = max(SHELL_SAMPLES, int(np.ceil(length / SHELL_STEP)))
    offsets = shape_offsets(shape, np.arange(k) / k, size, **shape_kw)
    notes = []
    dropped = float(np.abs(offsets[:, 2]).max())
    if dropped > 0.0:
        notes.append(
            (
                "warn",
                f"the {shape}'s z offsets (up to {dropped * 1e3:g} mm) point off the robot's thin "
                "reachable shell: dropped, the path keeps its x, y offsets in the shell's tangent plane",
            )
        )
    for scale in scales:
        T = frame.loop_tensions(scale * offsets[:, :2])
        if np.all((T >= lo) & (T <= hi)):
            break
    else:
        line = (
            "no loop of tensions within the box lays the path on the robot's thin reachable shell; "
            "centring it on the rest position (targets off the shell will be refused by inverse_node)"
        )
        return Placement(rest.copy(), size, height, notes=notes + [("warn", line)])
    batch = robot.solve_batch(T)
    if not np.all(batch.converged):
        line = "the statics did not converge along the path on the thin shell; centring it on the rest"
        return Placement(rest.copy(), size, height, notes=notes + [("warn", line)])
    axes = np.round(frame.plane_axes(), 3).tolist()
    notes.insert(
        0,
        (
            "info",
            f"the robot's reachable set is a thin shell (thickness / extent {frame.thinness:.2g}): the "
            f"{shape} is laid on it, in its tangent plane (axes {axes}) at the middle of the tension "
            "box, as the forward equilibria of a loop of tensions",
        ),
    )
    if scale < 1.0:
        notes.append(
            (
                "warn",
                f"the {size * 1e3:g} mm {shape} leaves the tension box on the robot's thin "
                f"shell: scaled to {size * scale * 1e3:g} mm",
            )
        )
    return Placement(frame.position.copy(), size * scale, height, SampledPath(batch.positions), notes)


def default_placement(
    shape: str, size: float, rest, *, model=None, workspace=None, robot=None, frame=None, **shape_kw
) -> Placement:
    """trajectory_node's default path: in the model's training workspace where a model is trained
    for the robot, else on the thin shell where ``frame`` says the reachable set is
    one, else in the robot's reachable ``workspace`` (either workspace: scaled down where the path fits
    at no height); at the rest position
    without either, and always for waypoints (the user's points)."""
    rest = np.asarray(rest, float)
    height = float(shape_kw.get("height", 0.01))
    if (model is None and workspace is None) or shape == "waypoints":
        return Placement(rest.copy(), size, height)
    if model is None and frame is not None and frame.thin and shape in SHELL_SHAPES:
        return place_on_shell(robot, frame, shape, size, **shape_kw)
    if model is not None:
        lo, hi = model.domain.lo[2], model.domain.hi[2]
        return place_in_workspace(shape, size, rest, model.in_workspace, (lo, hi), what="model's", **shape_kw)
    (_, _, lo), (_, _, hi) = workspace.bounds
    return place_in_workspace(shape, size, rest, workspace.contains, (lo, hi), **shape_kw)


def unreachable_waypoints(robot, waypoints, *, max_time: float = 5.0) -> list:
    """One line per waypoint (N, 3) m the physics inverse cannot reach (position targets, tensions in
    the bounds, each solve within ``max_time`` s): its row (1-based), the point in mm and how far the
    closest position the inverse reaches is from it. Empty when every waypoint is reachable."""
    lines = []
    pts = np.asarray(waypoints, float)
    _, first = np.unique(pts, axis=0, return_index=True)  # a repeated row (a dwell) is solved once
    for i in np.sort(first):
        p = pts[i]
        res = robot.inverse(p, max_time=max_time)
        if not res.reachable:
            how = "timed out" if res.timed_out else "unreachable"
            lines.append(
                f"waypoint {i + 1} {np.round(p * 1e3, 3).tolist()} mm is {how}: the closest position the "
                f"robot reaches is {res.error * 1e3:.3g} mm away"
            )
    return lines
