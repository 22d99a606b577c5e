"""Checks of the closed-chain residual shared by the robot tests (not a test module)."""

import numpy as np


def assert_jacobians_match_finite_differences(robot, x, T, h=1e-6, rel=1e-6):
    """dr/dx (through the state retraction) and dr/dT of ``robot.residual`` at (x, T) equal central
    finite differences to ``rel`` of their largest entry; returns (J, D)."""
    _, J, D = robot.residual(x[None], T[None])
    Jfd = np.empty_like(J[0])
    for j in range(robot.nx):
        dx = np.zeros(robot.nx)
        dx[j] = h
        rp = robot.residual(robot.retract(x[None], dx[None], np.ones(1)), T[None], jacobian=False)[0][0]
        rm = robot.residual(robot.retract(x[None], -dx[None], np.ones(1)), T[None], jacobian=False)[0][0]
        Jfd[:, j] = (rp - rm) / (2 * h)
    assert np.abs(Jfd - J[0]).max() <= rel * np.abs(J[0]).max()
    Dfd = np.empty_like(D[0])
    for j in range(robot.n_tensions):
        dT = np.zeros(robot.n_tensions)
        dT[j] = h
        rp = robot.residual(x[None], (T + dT)[None], jacobian=False)[0][0]
        rm = robot.residual(x[None], (T - dT)[None], jacobian=False)[0][0]
        Dfd[:, j] = (rp - rm) / (2 * h)
    assert np.abs(Dfd - D[0]).max() <= rel * np.abs(D[0]).max()
    return J, D


def assert_derivatives_near_an_equilibrium(robot, T, rng):
    """At a state 1e-3 off the equilibrium of tensions ``T``: the Jacobians equal finite differences
    (:func:`assert_jacobians_match_finite_differences`); at the equilibrium the block-condensed
    sensitivity dx/dT equals the dense solve. Returns the equilibrium."""
    eq = robot.solve(T)
    assert eq.converged
    x = eq.state + 1e-3 * rng.standard_normal(robot.nx)
    assert_jacobians_match_finite_differences(robot, x, T)
    _, J, D = robot.residual(eq.state[None], T[None])
    X = robot.state_sensitivity(J[0], D[0])
    np.testing.assert_allclose(X, -np.linalg.solve(J[0], D[0]), atol=1e-10 * np.abs(X).max())
    return eq


def assert_exact_inverse(robot, target):
    """``robot.inverse(target)``: converged, reachable, within the per-tendon bounds, and its tensions
    re-simulated put the platform within 1e-6 m of the target. Returns the result."""
    res = robot.inverse(target)
    assert res.converged and res.reachable
    lo, hi = robot.tension_bounds
    assert np.all(res.tensions >= lo) and np.all(res.tensions <= hi)
    assert np.linalg.norm(robot.solve(res.tensions).position - res.target) <= 1e-6
    return res
