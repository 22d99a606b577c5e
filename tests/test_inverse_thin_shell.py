"""The exact inverse on a thin shell (issue 19): Till's steel rod (config/robots/till_helical.yaml),
whose reachable set is a shell (dp/dT's smallest singular value 2.6e-4 of its largest; about 60 um
thick: the rod barely shortens).

- Cold starts (every tension at the pretension) at forward equilibria of random tension vectors in
  the tension box, and at the targets where the solver used to stop short (ending microns off, at
  the upper bounds), are re-simulated <= 1e-6 m.
- Tracking with irregular jumps along trajectory_node's default circle and figure8 on the shell:
  every answer re-simulated <= 1e-6 m.
- A target 1 mm off the shell along its normal stays unreachable: the closest point, not timed out.
- The restart that a short end on a thin shell gets keeps tests/test_inverse_budget.py's rules: at
  most one unit of work between clock checks, none after the check that finds the budget spent, and
  a solve that ran out says so.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_inverse_budget import Trace, _assert_bounded

import pcr_core.inverse as inverse
from pcr_core import ParallelRobot
from pcr_core.workspace import DEFAULT_MIN_TENSION, cached_workspace, tangent_frame, tension_box
from pcr_ros.path_placement import default_placement
from pcr_ros.robot_source import PLACEMENT_WORKSPACE

TILL = Path(__file__).resolve().parents[1] / "config" / "robots" / "till_helical.yaml"
REACH_M = 1e-6
#: tensions (N) whose equilibria the cold start used to miss by 2-9 um (it ended at the upper bounds)
MISSED = (
    [7.44, 4.68, 3.92, 1.88],
    [13.24, 4.98, 10.23, 2.18],
    [3.16, 12.15, 0.83, 16.45],
    [11.95, 1.28, 7.21, 1.62],
)
#: phase steps (cycles) of the tracking test: irregular, up to a fifth of the path in one jump
JUMPS = (0.002, 0.01, 0.03, 0.08, 0.2)


@pytest.fixture(scope="module")
def robot():
    return ParallelRobot.from_file(TILL)


def _off(robot, res, p) -> float:
    """How far the answer's tensions put the tip from ``p``, re-simulated from scratch (m)."""
    return float(np.linalg.norm(robot.solve(res.tensions).position - p))


def test_the_shell_is_thin(robot):
    assert tangent_frame(robot).thin


def test_a_cold_start_reaches_every_sampled_target_on_the_shell(robot):
    lo, hi = tension_box(robot, DEFAULT_MIN_TENSION)
    rng = np.random.default_rng(19)
    tensions = np.vstack([lo + (hi - lo) * rng.random((40, robot.n_tensions)), MISSED])
    misses = []
    for T in tensions:
        p = robot.solve(T).position
        res = robot.inverse(p)
        off = _off(robot, res, p)
        if not (res.reachable and off <= REACH_M and not res.timed_out):
            misses.append((np.round(T, 2).tolist(), res.error, off))
        assert np.all(res.tensions >= lo) and np.all(res.tensions <= hi)
    assert not misses, misses


@pytest.mark.parametrize("shape", ["circle", "figure8"])
def test_tracking_with_irregular_jumps_along_the_default_path_reaches_every_point(robot, shape):
    frame = tangent_frame(robot)
    workspace = cached_workspace(robot, **PLACEMENT_WORKSPACE)
    place = default_placement(
        shape, 0.01, robot.rest_position, workspace=workspace, robot=robot, frame=frame, turns=2, height=0.01
    )
    phases = np.cumsum(np.random.default_rng(17).choice(JUMPS, size=120))
    prev, misses = None, []
    for k, p in enumerate(place.positions(shape, phases, turns=2)):
        res = robot.inverse(p, guess=prev)
        off = _off(robot, res, p)
        if not (res.reachable and off <= REACH_M):
            misses.append((k, res.error, off))
        prev = res
    assert not misses, misses


def test_a_target_off_the_shell_stays_unreachable(robot):
    frame = tangent_frame(robot)
    p = frame.position + 1e-3 * frame.directions[:, 2]  # 1 mm along the shell's normal
    res = robot.inverse(p)
    assert not res.reachable and not res.timed_out and res.converged
    assert 0.9e-3 < res.error < 1.1e-3, res.error
    assert res.error <= np.linalg.norm(frame.position - p) + 1e-9  # no farther than a known equilibrium


@pytest.mark.parametrize("budget_ms", [1, 5, 30, 100])
def test_the_restart_keeps_the_budget_rules(robot, budget_ms, monkeypatch):
    p = robot.solve(np.array(MISSED[0])).position  # the cold start ends short here: the restart runs
    free = robot.inverse(p)
    assert free.reachable
    trace = Trace(robot, monkeypatch)
    for k in range(3):
        res, events = trace.solve(robot, p, max_time=budget_ms * 1e-3)
        _assert_bounded(events, res, f"{budget_ms} ms #{k}")
        if not res.timed_out:
            np.testing.assert_allclose(res.tensions, free.tensions, atol=1e-9)
    assert _off(robot, free, p) <= REACH_M
    # the restart is what reaches it: without it the cold start ends microns short, at the upper bounds
    monkeypatch.setattr(inverse, "_restarted", lambda robot, prob, run, *args: run)
    short = robot.inverse(p)
    assert not short.reachable and 1e-6 < short.error < 2e-5 and short.active_upper.any(), short.error
