"""The solve budget bounds one inverse solve (issue 20): with ``max_time`` the solve stops within the
budget plus one iteration, for point and pose targets, at 1, 5 and 100 ms. One iteration's cost is
measured here, at the same target on the same machine (the most an iteration of the exact-Hessian
SQP does between two clock checks: the Lagrangian Hessian with its positive model, one forward solve,
the constraints and the QP), so no absolute time is assumed. Each figure is the fastest of a few
repetitions: a solve preempted by another process runs longer in wall time, not in iterations."""

import time

import numpy as np
import pytest

from pcr_core import ParallelRobot
from pcr_core.inverse import (
    _DEFAULT_COST,
    _bounds,
    _constraints,
    _lagrangian_hessian,
    _positive_model,
    _Problem,
    _qp_step,
    _Run,
)

REPEAT = 5


@pytest.fixture(scope="module")
def robot():
    return ParallelRobot.from_preset("accurate")


def _rx(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


CASES = {
    "point": (np.array([0.004, -0.002, -0.003]), None),
    "pose": (np.array([0.002, 0.0, -0.002]), _rx(0.1)),
    "far pose": (np.array([0.01, 0.0, -0.002]), _rx(0.3)),
}


def _iteration_cost(robot, target, R, res) -> float:
    """Fastest of REPEAT timings of one exact-Hessian SQP iteration at ``res``, s."""
    cost = _DEFAULT_COST.sized(robot.n_tensions)
    lo, hi = _bounds(robot, cost)[:2]
    prob = _Problem(target, R, cost, lo, hi, 1e-9)
    sol = robot.solve_state(res.tensions, res.equilibrium.state)
    run = _Run(res.tensions.copy(), sol, res.hessian, np.zeros(3 if R is None else 6))
    best = np.inf
    for _ in range(REPEAT):
        t = time.perf_counter()
        S, e, twist, g = _constraints(robot, prob, run.sol)
        B = _positive_model(_lagrangian_hessian(robot, prob, run), S)
        grad = prob.cost.weights * (run.T - prob.cost.pretension)
        step = _qp_step(B, grad, S, e, run.T, prob.lo, prob.hi)[0]
        new = robot.solve_state(np.clip(run.T + 0.5 * step, prob.lo, prob.hi), run.sol)
        _constraints(robot, prob, new)
        best = min(best, time.perf_counter() - t)
    return best


@pytest.mark.parametrize("budget_ms", [1, 5, 100])
@pytest.mark.parametrize("case", list(CASES))
def test_a_solve_stops_within_its_budget_plus_one_iteration(robot, case, budget_ms):
    offset, R = CASES[case]
    target = robot.rest_position + offset
    frees = [robot.inverse(target, orientation=R) for _ in range(REPEAT)]  # unbudgeted (kernels loaded)
    free = frees[0]
    fastest_free = min(f.solve_time_s for f in frees)
    one = _iteration_cost(robot, target, R, free)
    budget = budget_ms * 1e-3
    results = [robot.inverse(target, orientation=R, max_time=budget) for _ in range(REPEAT)]  # cold
    times = [r.solve_time_s for r in results]
    assert min(times) <= budget + one, (
        f"{case}: fastest solve {min(times) * 1e3:.3g} ms > budget {budget_ms} ms + one iteration "
        f"{one * 1e3:.3g} ms (all: {np.round(np.array(times) * 1e3, 2).tolist()} ms)"
    )
    if fastest_free > 2.0 * (budget + one):  # clearly too short a budget: every run says it was cut
        assert all(r.timed_out and not r.reachable for r in results)
    for r in results:  # a solve the budget did not cut is the unbudgeted answer
        if not r.timed_out:
            np.testing.assert_allclose(r.tensions, free.tensions, atol=1e-9)
