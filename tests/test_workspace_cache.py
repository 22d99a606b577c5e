"""Computing a reachable workspace, and the on-disk cache of computed ones (pcr_core.workspace).

compute_workspace solves each support direction again only while its tensions change, and a support
row solved at its final tensions is not solved again among the samples: the result is the one of
iterating every direction and solving every sample (the reference below).

A robot without a shipped workspace has its workspace computed once per robot, options and pcr_core
version, then loaded: the loaded one is the computed one (every sample, the same hull). A corrupt file,
one of another robot or other options, is ignored with one warning and replaced; an unwritable cache
is one warning and the computed workspace is still returned; the shipped workspace is never cached.
"""

from __future__ import annotations

import logging

import numpy as np
import pytest

from pcr_core import ParallelRobot
from pcr_core import workspace as wsmod
from pcr_core.workspace import (
    ReachableWorkspace,
    cache_key,
    cache_path,
    cached_workspace,
    compute_workspace,
    default_workspace_path,
)

SMALL = {"n_directions": 24, "n_random": 150, "seed": 3}


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv(wsmod.CACHE_ENV, str(tmp_path / "cache"))
    return tmp_path / "cache" / "workspaces"


@pytest.fixture(scope="module")
def paper():
    return ParallelRobot.from_preset("paper")


def _lines(caplog, level):
    return [r.getMessage() for r in caplog.records if r.name == wsmod.__name__ and r.levelno == level]


def _reference(robot, n_directions, n_random, seed, min_tension=wsmod.DEFAULT_MIN_TENSION, max_iter=8):
    """(T, positions, converged) of the plain algorithm: every direction every iteration, every
    sample solved."""
    rng = np.random.default_rng(seed)
    lo, hi = wsmod.tension_box(robot, min_tension)
    u = wsmod.fibonacci_sphere(n_directions)
    T = np.tile(0.5 * (lo + hi), (n_directions, 1))
    for _ in range(max_iter):
        b = robot.solve_batch(T)
        _, jac, dT = robot.residual(b.states, T)
        grad = np.einsum("dk,dkj->dj", u, robot.state_sensitivity(jac, dT)[:, robot.layout.p])
        T_new = np.where(grad > 0, hi, lo)
        if np.array_equal(T_new, T):
            break
        T = T_new
    T_random = lo + (hi - lo) * rng.beta(0.3, 0.3, size=(n_random, robot.n_tensions))
    T = np.vstack([T, T_random, 0.5 * (lo + hi)])
    b = robot.solve_batch(T)
    return T, b.positions, b.converged


@pytest.mark.parametrize("spec", ["paper", "four_leg_two_tendon"])
def test_compute_workspace_is_the_plain_algorithm(spec):
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    robot = (
        ParallelRobot.from_preset(spec)
        if spec == "paper"
        else ParallelRobot.from_file(root / "config" / "robots" / f"{spec}.yaml")
    )
    ws = compute_workspace(robot, **SMALL)
    T, pos, ok = _reference(robot, **SMALL)
    assert ok.sum() == len(ws.points) and ws.metadata["non_converged"] == int((~ok).sum())
    np.testing.assert_array_equal(ws.tensions, T[ok])
    np.testing.assert_allclose(ws.points, pos[ok], rtol=0, atol=1e-12)


def _same(a: ReachableWorkspace, b: ReachableWorkspace) -> None:
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.tensions, b.tensions)
    np.testing.assert_array_equal(a.hull.equations, b.hull.equations)
    assert a.fingerprint == b.fingerprint and a.volume == b.volume


def test_computed_once_then_loaded_equal_to_a_fresh_computation(cache, paper, caplog):
    caplog.set_level(logging.INFO, logger=wsmod.__name__)
    first = cached_workspace(paper, **SMALL)
    path = cache_path(paper, **SMALL)
    assert path.parent == cache and path.is_file()
    assert [p.name for p in cache.iterdir()] == [path.name]  # no temporary file left
    assert len(_lines(caplog, logging.INFO)) == 1 and "computed in" in _lines(caplog, logging.INFO)[0]
    caplog.clear()
    again = cached_workspace(paper, **SMALL)
    assert _lines(caplog, logging.INFO) == [
        f"reachable workspace of robot {paper.fingerprint()[:12]} loaded from {path}"
    ]
    assert not _lines(caplog, logging.WARNING)
    fresh = compute_workspace(paper, **SMALL)
    _same(first, fresh)  # every sample kept, not only the hull's vertices
    _same(again, fresh)
    assert (
        again.metadata["n_random"] == SMALL["n_random"]
        and again.metadata["cache_key"] == first.metadata["cache_key"]
    )


def test_the_key_separates_robots_options_and_code(cache, paper, monkeypatch):
    accurate = ParallelRobot.from_preset("accurate")
    keys = {
        cache_key(paper, **SMALL),
        cache_key(paper, **{**SMALL, "seed": 4}),
        cache_key(paper, **{**SMALL, "min_tension": None}),
        cache_key(accurate, **SMALL),
    }
    assert len(keys) == 4
    # defaults filled in: naming an option at its default is the same workspace; progress is no option
    assert cache_key(paper) == cache_key(paper, n_directions=400, progress=True)
    before = cache_key(paper, **SMALL)
    monkeypatch.setattr(wsmod, "_code_fingerprint", lambda: "another pcr_core")
    assert cache_key(paper, **SMALL) != before


@pytest.mark.parametrize("damage", ["garbage", "truncated", "other_robot", "other_options"])
def test_a_bad_cache_file_is_ignored_with_one_warning_and_replaced(cache, paper, caplog, damage):
    path = cache_path(paper, **SMALL)
    path.parent.mkdir(parents=True)
    if damage == "garbage":
        path.write_bytes(b"not a workspace")
    elif damage == "truncated":
        cached_workspace(paper, **SMALL)
        path.write_bytes(path.read_bytes()[:200])
    elif damage == "other_robot":
        other = ParallelRobot.from_preset("accurate")
        cached_workspace(other, **SMALL)
        cache_path(other, **SMALL).replace(path)
    else:
        cached_workspace(paper, **{**SMALL, "seed": 9})
        cache_path(paper, **{**SMALL, "seed": 9}).replace(path)
    caplog.clear()
    caplog.set_level(logging.INFO, logger=wsmod.__name__)
    ws = cached_workspace(paper, **SMALL)
    warnings = _lines(caplog, logging.WARNING)
    assert len(warnings) == 1 and warnings[0].startswith("ignoring the cached workspace"), warnings
    assert "\n" not in warnings[0] and "computing it again" in warnings[0]
    _same(ws, compute_workspace(paper, **SMALL))
    caplog.clear()
    _same(cached_workspace(paper, **SMALL), ws)  # the replaced file loads
    assert not _lines(caplog, logging.WARNING)
    assert [p.name for p in cache.iterdir()] == [path.name]  # replaced in place, no temporary file


def test_an_unwritable_cache_is_one_warning_and_the_computed_workspace(tmp_path, paper, caplog, monkeypatch):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    monkeypatch.setenv(wsmod.CACHE_ENV, str(blocker))  # its "workspaces" folder cannot be made
    caplog.set_level(logging.INFO, logger=wsmod.__name__)
    ws = cached_workspace(paper, **SMALL)
    warnings = _lines(caplog, logging.WARNING)
    assert len(warnings) == 1 and warnings[0].startswith("cannot cache the computed workspace"), warnings
    _same(ws, compute_workspace(paper, **SMALL))
    assert list(tmp_path.iterdir()) == [blocker]


def test_the_cache_folder_defaults_to_xdg(monkeypatch, tmp_path):
    monkeypatch.delenv(wsmod.CACHE_ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert wsmod.cache_dir() == tmp_path / "pcr_ros" / "workspaces"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert wsmod.cache_dir() == tmp_path / "home" / ".cache" / "pcr_ros" / "workspaces"


def test_the_shipped_workspace_is_loaded_as_shipped_and_never_cached(cache):
    from pcr_core import InverseModel

    robot = InverseModel.load(None).make_robot()
    shipped = ReachableWorkspace.load(default_workspace_path(), robot)
    _same(ReachableWorkspace.load_or_compute(robot), shipped)
    assert not cache.exists()


def test_load_or_compute_goes_through_the_cache(cache, paper):
    ws = ReachableWorkspace.load_or_compute(paper, **SMALL)
    assert cache_path(paper, **SMALL).is_file()
    _same(ReachableWorkspace.load_or_compute(paper, **SMALL), ws)
    other = tuple(cache.iterdir())
    _same(ReachableWorkspace.load_or_compute(paper, cache=False, **SMALL), ws)  # uncached: computed
    assert tuple(cache.iterdir()) == other
