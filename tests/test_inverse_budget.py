"""The solve budget bounds one inverse solve (issue 20): with ``max_time`` the solve stops within the
budget plus one unit of work (one forward solve, one Hessian refresh, or one iteration of the compiled
tracking step, which reads the clock itself), for point and pose targets, cold and tracking, at 1, 5
and 100 ms.

Asserted on the order of events, not on how fast this machine is: every clock check of the Python
iteration and every forward solve of one budgeted solve is recorded (spies that call through), and the
compiled tracking step reports its own stop reason. The bound then follows: at most one unit of work
between two clock checks, none after the check that finds the budget spent, and a solve that ran out
says so. No assertion depends on how fast this machine is (a solve that finished is kept even when
preemption took it past its budget: wall time is not iteration time)."""

import math
import time

import numpy as np
import pytest

import pcr_core.inverse as inverse
from pcr_core import ParallelRobot
from pcr_core.inverse_tracking import CONVERGED, FALLBACK, TIMED_OUT, monotonic_s

REPEAT = 5
WORK = ("solve_state", "solve_states")  # the units of work: one forward solve, one batch (Hessian)


@pytest.fixture(scope="module")
def robot():
    return ParallelRobot.from_preset("accurate")


def _rx(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


CASES = {
    "point": (np.array([0.004, -0.002, -0.003]), None),
    "on-axis point": (np.array([0.0, 0.0, -0.003]), None),  # a saddle: the second-order descent
    "pose": (np.array([0.002, 0.0, -0.002]), _rx(0.1)),
    "far pose": (np.array([0.01, 0.0, -0.002]), _rx(0.3)),
}


class Trace:
    """The events of the solves run while it is installed, in order: 'check' / 'spent' (a clock check
    of the Python iteration and its outcome), a forward solve (WORK) and ('track', status, iterations)
    for each call of the compiled tracking step."""

    def __init__(self, robot, monkeypatch):
        self.events = []
        check = inverse._Problem.out_of_time

        def out_of_time(prob):
            spent = check(prob)
            self.events.append("spent" if spent else "check")
            return spent

        monkeypatch.setattr(inverse._Problem, "out_of_time", out_of_time)
        for name in WORK:
            method = getattr(robot, name)

            def spy(*args, _method=method, _name=name, **kwargs):
                self.events.append(_name)
                return _method(*args, **kwargs)

            monkeypatch.setattr(robot, name, spy)
        track = inverse.track

        def track_spy(*args):
            status = track(*args)
            self.events.append(("track", int(status), int(args[21][0])))  # out[0]: its iterations
            return status

        monkeypatch.setattr(inverse, "track", track_spy)

    def solve(self, robot, *args, **kwargs):
        self.events = []
        return robot.inverse(*args, **kwargs), list(self.events)


def _assert_bounded(events, res, label):
    """At most one unit of work before the first clock check and between two checks; none after the
    check that found the budget spent; timed out iff a check (or the compiled step) said so."""
    work_since_check = 0
    spent = False
    kernel_cut = any(e[0] == "track" and e[1] == TIMED_OUT for e in events if isinstance(e, tuple))
    for e in events:
        if e in ("check", "spent"):
            work_since_check = 0
            spent = spent or e == "spent"
        elif e in WORK:
            assert not spent, f"{label}: {e} after the budget was found spent: {events}"
            assert not kernel_cut, f"{label}: {e} after the compiled step ran out: {events}"
            work_since_check += 1
            assert work_since_check <= 1, f"{label}: two units of work between clock checks: {events}"
    assert bool(res.timed_out) == (spent or kernel_cut), (label, res.timed_out, events)
    if res.timed_out:
        assert not res.reachable and res.equilibrium.converged, label


@pytest.mark.parametrize("budget_ms", [1, 5, 100])
@pytest.mark.parametrize("case", list(CASES))
def test_a_solve_stops_within_its_budget_plus_one_unit_of_work(robot, case, budget_ms, monkeypatch):
    offset, R = CASES[case]
    target = robot.rest_position + offset
    free = robot.inverse(target, orientation=R)  # unbudgeted
    near = robot.inverse(target - [0.0005, 0.0, 0.0], orientation=R)  # a tracking start
    far = robot.inverse(target + [-0.004, 0.003, 0.001], orientation=_rx(-0.1))  # a jump
    starts = [("cold", None), ("tracking", near), ("jump", far)]
    wants = [free] + [robot.inverse(target, guess=g, orientation=R) for _, g in starts[1:]]  # unbudgeted
    trace = Trace(robot, monkeypatch)
    budget = budget_ms * 1e-3
    for (label, guess), want in zip(starts, wants):
        for k in range(REPEAT):
            res, events = trace.solve(robot, target, guess=guess, orientation=R, max_time=budget)
            _assert_bounded(events, res, f"{case} {label} {budget_ms} ms #{k}: ")
            if not res.timed_out:  # a solve the budget did not cut is the unbudgeted answer
                np.testing.assert_allclose(res.tensions, want.tensions, atol=1e-9)
            elif guess is not None and any(e == ("track", TIMED_OUT, 0) for e in events):
                np.testing.assert_array_equal(res.tensions, guess.tensions)  # the start, untouched
    # a spent budget always cuts a cold solve (its start, the slack robot, is no answer), after one
    # unit of work: the start's forward solve
    res, events = trace.solve(robot, target, orientation=R, max_time=1e-12)
    assert res.timed_out and not res.reachable, case
    assert events[:2] == ["solve_state", "spent"] and "check" not in events, events


@pytest.mark.parametrize("case", list(CASES))
def test_the_compiled_tracking_step_stops_itself_when_the_budget_is_spent(robot, case, monkeypatch):
    """A spent budget: the compiled step returns TIMED_OUT at its first clock check (iteration 0), the
    Python iteration does no work and checks no clock, and the answer is the warm start (timed out, its
    equilibrium: the next target continues from it). An ample one: the same answer as unbudgeted."""
    offset, R = CASES[case]
    target = robot.rest_position + offset
    prev = robot.inverse(target - [0.0003, 0.0001, 0.0], orientation=R)
    free = robot.inverse(target, guess=prev, orientation=R)
    trace = Trace(robot, monkeypatch)
    res, events = trace.solve(robot, target, guess=prev, orientation=R, max_time=1e-12)
    assert events == [("track", TIMED_OUT, 0)], events
    assert res.timed_out and not res.reachable and res.equilibrium.converged
    np.testing.assert_array_equal(res.tensions, prev.tensions)
    np.testing.assert_allclose(res.position, prev.position, atol=1e-12)
    res, events = trace.solve(robot, target, guess=prev, orientation=R, max_time=10.0)
    assert events[0][:2] in (("track", CONVERGED), ("track", FALLBACK)), events
    assert not res.timed_out and "spent" not in events
    np.testing.assert_allclose(res.tensions, free.tensions, atol=1e-9)
    # the kernel's stop reason, directly: a spent budget, a budget of a few iterations, none
    statuses = {}
    for budget in (0.0, math.inf):
        res = inverse._track_answer(
            robot,
            target,
            R,
            inverse._DEFAULT_COST.sized(robot.n_tensions),
            inverse._bounds(robot, inverse._DEFAULT_COST.sized(robot.n_tensions)),
            1e-9,
            1e-6,
            prev,
            time.perf_counter(),
            budget,
        )
        statuses[budget] = res
    assert statuses[0.0] is TIMED_OUT
    assert statuses[math.inf] is None or isinstance(statuses[math.inf], inverse.InverseResult)


def test_the_kernels_clock_is_the_monotonic_clock():
    """monotonic_s reads the clock of time.monotonic / time.perf_counter (the budget's deadline is
    computed on one and checked on the other)."""
    for _ in range(5):
        a = time.monotonic()
        b = monotonic_s()
        c = time.monotonic()
        assert a <= b <= c, (a, b, c)
