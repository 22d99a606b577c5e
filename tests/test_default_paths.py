"""Every example robot's default paths are reachable, and the tilt it reports (pure: no DDS).

- For every robot file in config/robots/ and every default path kind (circle, figure8, helix, line;
  trajectory_node's defaults: 10 mm, 2 helix turns, 10 mm helix height, line along x), the path as
  trajectory_node places it (pcr_ros.path_placement.default_placement: the shipped model's training
  workspace for its robot, the thin shell for Till's steel rod, the reachable hull otherwise) is
  reached by the physics inverse from a cold start at phases between the shell's samples:
  re-simulated <= 1e-6 m.
- Waypoints are never moved; each unreachable one is named with how far off it is.
- The clamped-leg robot (fixed_joints_3x3): its tilt over the workspace is finite and non-zero, and
  a tilted pose inside it is reached (re-simulated <= 1e-6 m, the orientation to the inverse's
  tolerance); at a held position its orientation follows its position.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from pcr_core import InverseModel, ParallelRobot
from pcr_core.workspace import (
    DEFAULT_MIN_TENSION,
    cached_workspace,
    normal_tilt,
    tangent_frame,
    tension_box,
    tilt_over_workspace,
)
from pcr_ros.path_placement import SHELL_SHAPES, default_placement, unreachable_waypoints
from pcr_ros.robot_source import PLACEMENT_WORKSPACE
from pcr_ros.trajectories import orientation_error

ROOT = Path(__file__).resolve().parents[1]
ROBOT_FILES = sorted((ROOT / "config" / "robots").glob("*.yaml"))
FIXED = ROOT / "config" / "robots" / "fixed_joints_3x3.yaml"
#: trajectory_node's defaults (PARAMS): size, helix_turns, helix_height, line_direction unset = x
SIZE, TURNS, HEIGHT, DIRECTION = 0.01, 2, 0.01, (1.0, 0.0, 0.0)
#: phases checked per path: between the thin shell's 128 samples, so the spline is checked too
PHASES = (np.arange(10) + 0.37) / 10
REACH_M = 1e-6


def _placements(file: Path):
    """The robot and its default placement per shape, as trajectory_node computes them."""
    robot = ParallelRobot.from_file(file)
    model = InverseModel.load(None)
    if model.robot_fingerprint != robot.fingerprint():
        model, workspace, frame = None, cached_workspace(robot, **PLACEMENT_WORKSPACE), tangent_frame(robot)
    else:
        workspace = frame = None
    kw = dict(turns=TURNS, height=HEIGHT, direction=DIRECTION)
    places = {
        shape: default_placement(
            shape, SIZE, robot.rest_position, model=model, workspace=workspace, robot=robot, frame=frame, **kw
        )
        for shape in SHELL_SHAPES
    }
    return robot, frame, places


@pytest.mark.parametrize("file", ROBOT_FILES, ids=lambda p: p.stem)
def test_every_default_path_of_every_example_robot_is_reachable(file):
    robot, frame, places = _placements(file)
    thin = frame is not None and frame.thin
    for shape, place in places.items():
        assert (place.sampled is not None) == thin, (shape, place.notes)
        assert not [n for n in place.notes if "centring it" in n[1]], (shape, place.notes)
        pts = place.positions(shape, PHASES, turns=TURNS, direction=DIRECTION)
        assert np.ptp(pts, axis=0).max() > 1e-3, (shape, pts)  # a path, not a point
        for p in pts:
            res = robot.inverse(p)  # cold: every tension at the pretension
            off = np.linalg.norm(robot.solve(res.tensions).position - p)
            assert res.reachable and off <= REACH_M, (file.stem, shape, p, res.error, off, place.notes)
    if thin:  # Till's rod: the helix's climb points off the shell and is dropped, with a warning
        assert any("z offsets" in line for _, line in places["helix"].notes), places["helix"].notes
        assert not any("z offsets" in line for _, line in places["line"].notes)


def test_an_unreachable_waypoint_is_named_with_how_far_off_it_is():
    robot = ParallelRobot.from_file(FIXED)
    lo, hi = tension_box(robot, DEFAULT_MIN_TENSION)
    inside = robot.solve(0.5 * (lo + hi)).position  # a forward equilibrium: reachable
    top = robot.solve(lo).position  # every tension at the pretension: the top of the workspace
    above = top + np.array([0.0, 0.0, 0.005])  # 5 mm above it, on the axis of symmetry
    lines = unreachable_waypoints(robot, np.array([inside, above, inside, above]))
    assert len(lines) == 1 and lines[0].startswith("waypoint 2 "), lines
    off_mm = float(re.search(r"reaches is ([0-9.e+-]+) mm away", lines[0]).group(1))
    assert abs(off_mm - 5.0) <= 0.01, lines  # the closest reachable position is the top


def test_the_clamped_leg_robot_tilts_as_it_moves_and_takes_a_pose_inside_its_tilt_range():
    robot = ParallelRobot.from_file(FIXED)
    tilt = tilt_over_workspace(robot)
    assert tilt["converged"]
    for axis in ("about_x_deg", "about_y_deg"):
        lo_deg, hi_deg = tilt[axis]
        assert np.isfinite([lo_deg, hi_deg]).all() and lo_deg < -0.5 and hi_deg > 0.5 and hi_deg < 30, tilt
    lo, hi = tension_box(robot, DEFAULT_MIN_TENSION)
    mid = 0.5 * (lo + hi)
    tol = 1e-6 / robot.leg_length  # the inverse's orientation tolerance (reach_tol / leg length), rad
    for k, axis in enumerate((0, 0, 1, 1)):
        # halfway to the extreme's tensions: a pose strictly inside the range about that axis
        eq = robot.solve(0.5 * (mid + np.asarray(tilt["extreme_tensions_n"][k])))
        angle = np.degrees(normal_tilt(eq.rotation)[axis])
        limits = tilt[("about_x_deg", "about_y_deg")[axis]]
        assert limits[0] < angle < limits[1] and abs(angle) > 0.2, (angle, limits)
        res = robot.inverse(eq.position, orientation=eq.rotation)
        sim = robot.solve(res.tensions)
        assert res.reachable and np.linalg.norm(sim.position - eq.position) <= REACH_M, res.error
        assert float(orientation_error(eq.rotation, sim.rotation)) <= tol, res.rotation_error
        # its orientation follows its position: the same position tilted 0.05 deg more is out of reach
        nudged = robot.inverse(eq.position, orientation=_rot(axis, 0.05) @ eq.rotation)
        assert not nudged.reachable


def _rot(axis: int, deg: float) -> np.ndarray:
    from pcr_core.workspace import axis_rotation

    return axis_rotation("xy"[axis], np.radians(deg))
