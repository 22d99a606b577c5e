"""The compiled forward-statics kernel (allocation-free evaluation, block-condensed linear solve,
first-order predictor) against references: the equilibria recorded by the previous solver
(tests/data/statics_reference.npz, see its generator for the commit and the tension set), the
dense Newton of pcr_core.newton on the same residual, and dense linear algebra."""

import json
from pathlib import Path

import numpy as np
import pytest

from pcr_core import ParallelRobot
from pcr_core.block_solve import block_factor, block_solve, block_workspace
from pcr_core.newton import newton_solve

REFERENCE = Path(__file__).parent / "data" / "statics_reference.npz"
PRESETS = ("accurate", "paper")


@pytest.fixture(scope="module", params=PRESETS)
def case(request):
    with np.load(REFERENCE) as z:
        meta = json.loads(str(z["metadata"]))
        ref = {k[len(request.param) + 1 :]: z[k] for k in z.files if k.startswith(request.param + "_")}
    assert meta["commit"] and ref["converged"].all()
    return ParallelRobot.from_preset(request.param), ref


def _rot_diff(R1, R2):
    return np.abs(R1 - R2).max()


def test_cold_solves_equal_previous_solver(case):
    robot, ref = case
    eqs = [robot.solve(T) for T in ref["tensions"]]
    assert all(e.converged for e in eqs)
    assert np.abs(np.array([e.position for e in eqs]) - ref["positions"]).max() < 1e-9
    assert _rot_diff(np.array([e.rotation for e in eqs]), ref["rotations"]) < 1e-9
    batch = robot.solve_batch(ref["tensions"])
    assert np.abs(batch.positions - ref["positions"]).max() < 1e-9


def test_predicted_warm_path_equals_previous_solver_in_one_iteration(case):
    """Warm steps of <= 0.2 N along the recorded path: the predictor start converges in one
    Newton iteration, to the recorded equilibria."""
    robot, ref = case
    path, P = ref["tensions"][26:], ref["positions"][26:]
    prev = robot.solve(path[0])
    iters, err = [], []
    for T, p in zip(path[1:], P[1:]):
        prev = robot.solve(T, guess=prev)
        assert prev.converged
        iters.append(prev.iterations)
        err.append(np.abs(prev.position - p).max())
    assert max(err) < 1e-9
    assert max(iters) == 1


def test_kernel_equals_dense_python_newton(case):
    """pcr_core.newton (numpy, dense np.linalg.solve) on robot.residual / robot.retract."""
    robot, ref = case
    T = ref["tensions"][:6]
    scale = robot.row_scale

    def fun(x, rows):
        r, jac, _ = robot.residual(x, T[rows])
        return r * scale, jac * scale[:, None]

    x0 = np.zeros((T.shape[0], robot.nx))
    x0[:, robot.layout.p] = robot.rest_position
    dense = newton_solve(fun, robot.retract, x0, tol=robot.tol, max_iter=robot.max_iter)
    assert dense.converged.all()
    kernel = robot.solve_batch(T)
    assert np.abs(dense.x[:, robot.layout.p] - kernel.positions).max() < 1e-9


def test_block_solve_equals_dense_solve(case):
    robot, ref = case
    rng = np.random.default_rng(3)
    states = np.array([robot.solve(T).state for T in ref["tensions"][:4]])
    states += 1e-3 * rng.standard_normal(states.shape) * np.abs(states).max(axis=0)  # off-equilibrium too
    _, J, D = robot.residual(states, ref["tensions"][:4])
    ws = block_workspace(robot.n_dof, 3)
    for i in range(J.shape[0]):
        b = rng.standard_normal(robot.nx)
        x = np.empty(robot.nx)
        assert block_factor(J[i], robot.n_dof, 3, ws)
        block_solve(J[i], robot.n_dof, 3, ws, b, x)
        dense = np.linalg.solve(J[i], b)
        assert np.abs(x - dense).max() <= 1e-9 * np.abs(dense).max()
        sens = robot.state_sensitivity(J[i], D[i])
        assert np.abs(sens + np.linalg.solve(J[i], D[i])).max() <= 1e-9 * np.abs(sens).max()


def test_singular_block_falls_back_to_dense():
    """block_factor reports a singular leg block instead of dividing by zero."""
    robot = ParallelRobot.from_preset("paper")
    _, J, _ = robot.residual(robot.solve(np.full(9, 3.0)).state[None], np.full((1, 9), 3.0))
    Js = J[0].copy()
    Js[0, :] = 0.0
    assert not block_factor(Js, robot.n_dof, 3, block_workspace(robot.n_dof, 3))
