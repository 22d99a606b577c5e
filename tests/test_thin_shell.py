"""A robot whose reachable set is a thin shell (Till's steel rod barely shortens: its tip positions
are nearly a surface): the detection (pcr_core.workspace.TangentFrame, from dp/dT's singular values),
the loop of tensions whose forward equilibria lie on the shell, and the periodic path through
sampled points (pcr_ros.trajectories.SampledPath) that trajectory_node streams on it."""

from pathlib import Path

import numpy as np
import pytest

from pcr_core import ParallelRobot
from pcr_core.workspace import THIN_RATIO, tangent_frame, tension_box
from pcr_ros.trajectories import SampledPath, path

ROOT = Path(__file__).resolve().parents[1]
ROBOT_FILES = sorted((ROOT / "config" / "robots").glob("*.yaml"))
TILL = ROOT / "config" / "robots" / "till_helical.yaml"
SINGLE = ROOT / "config" / "robots" / "single_four_tendon.yaml"


@pytest.mark.parametrize("file", ROBOT_FILES, ids=lambda p: p.stem)
def test_only_the_steel_rod_is_a_thin_shell(file):
    """Thin is a property of the physics, with a wide margin either side of THIN_RATIO."""
    frame = tangent_frame(ParallelRobot.from_file(file))
    s = frame.singular_values
    assert np.all(np.diff(s) <= 0) and s[2] >= 0
    if file.stem == "till_helical":
        assert frame.thin and frame.thinness < 0.1 * THIN_RATIO, frame.thinness
    else:
        assert not frame.thin and frame.thinness > 3 * THIN_RATIO, frame.thinness


@pytest.mark.parametrize("file", [TILL, SINGLE], ids=lambda p: p.stem)
def test_the_loop_of_tensions_moves_the_tip_along_the_tangent_plane(file):
    """Small offsets (0.1 mm) along the plane's axes: the forward equilibria of the loop's tensions
    are the offsets to second order; the axes are orthonormal and normal to the thinnest direction."""
    robot = ParallelRobot.from_file(file)
    frame = tangent_frame(robot)
    axes = frame.plane_axes()
    np.testing.assert_allclose(axes @ axes.T, np.eye(2), atol=1e-12)
    np.testing.assert_allclose(axes @ frame.directions[:, 2], 0.0, atol=1e-12)
    offsets = 1e-4 * path("circle", np.arange(16) / 16, np.zeros(3), 1.0)[:, :2]
    T = frame.loop_tensions(offsets)
    lo, hi = tension_box(robot)
    assert np.all((T >= lo) & (T <= hi))
    batch = robot.solve_batch(T)
    assert batch.converged.all()
    moved = batch.positions - frame.position
    np.testing.assert_allclose(moved, offsets @ axes, rtol=0, atol=2e-2 * 1e-4)


def test_sampled_path_is_a_periodic_spline_through_its_points():
    s = np.arange(128) / 128
    pts = path("circle", s, [0.01, -0.02, 0.3], 0.01)
    p = SampledPath(pts)
    np.testing.assert_allclose(p(s), pts, rtol=0, atol=1e-15)  # through every sample
    np.testing.assert_allclose(p(s + 3.0), pts, rtol=0, atol=1e-15)  # one cycle per unit phase
    u = np.random.default_rng(0).random(500)
    np.testing.assert_allclose(p(u), path("circle", u, [0.01, -0.02, 0.3], 0.01), rtol=0, atol=1e-9)
    assert p(0.25).shape == (3,)
    with pytest.raises(ValueError, match="at least 4 finite points"):
        SampledPath(pts[:3])
    with pytest.raises(ValueError, match="at least 4 finite points"):
        SampledPath(np.where(s[:, None] > 0.5, np.nan, pts))
