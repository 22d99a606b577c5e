"""How the compiled entry points receive the robot (pcr_core.chain_kernels): the fields of its named
``ChainModel`` as a plain tuple (``ParallelRobot.kernel_arrays``, numba types it in C on every call),
the named tuple rebuilt inside. The same arrays, the same numbers as the named model's evaluation,
no entry point specialised for a named tuple on any path of the statics and the tracking inverse, and
a fresh process loads them from numba's disk cache (compiles nothing)."""

import json
import subprocess
import sys

import numpy as np
import pytest
from numba.core import types

from pcr_core import ParallelRobot
from pcr_core import chain_kernels as ck
from pcr_core import closed_chain as cc
from pcr_core import inverse_tracking as it
from pcr_core.rod import PARALLEL_MIN_RODS

#: the compiled functions called from Python with the robot's model
ENTRY_POINTS = (
    ck.solve_one,
    ck._solve_serial,
    ck._solve_parallel,
    ck._chain_serial,
    ck._chain_parallel,
    cc._sensitivities,
    cc._linearise_kernel,
    it.track,
)


@pytest.fixture(scope="module", params=("paper", "accurate"))
def robot(request):
    return ParallelRobot.from_preset(request.param)


def test_kernel_arrays_are_the_named_models_fields_and_rebuild_it(robot):
    model, arrays = robot.kernel_model, robot.kernel_arrays
    assert type(model) is ck.ChainModel and type(arrays) is tuple
    assert len(arrays) == len(ck.ChainModel._fields)
    assert all(a is b for a, b in zip(arrays, model))  # the same arrays, not copies
    rebuilt = ck.chain_model(arrays)  # the compiled rebuild, boxed back
    assert type(rebuilt) is ck.ChainModel
    for name in ck.ChainModel._fields:
        a, b = getattr(rebuilt, name), getattr(model, name)
        assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b), name


def test_entry_point_gives_the_named_models_numbers_bit_for_bit(robot):
    """robot.residual (the plain-tuple entry point) against chain_eval called with the named model."""
    rng = np.random.default_rng(3)
    lo, hi = robot.tension_bounds
    T = rng.uniform(lo, hi)
    x = robot.solve(T).state + 1e-3 * rng.standard_normal(robot.nx)  # off the equilibrium: r != 0
    r, jac, dT = robot.residual(x[None], T[None])
    n_legs, n, nt, P, m = ck.model_sizes(robot.kernel_model)
    ri, ji, di = np.empty(robot.nx), np.empty((robot.nx, robot.nx)), np.empty((robot.nx, m))
    ck.chain_eval(x, T, robot.kernel_model, ri, ji, di, True, ck.chain_workspace(n, nt, P))
    assert np.abs(ri).max() > 1e-6
    assert np.array_equal(ri, r[0]) and np.array_equal(ji, jac[0]) and np.array_equal(di, dT[0])


def test_no_entry_point_is_specialised_for_a_named_tuple(robot):
    """Every path of the statics and the tracking inverse, then each entry point's specialisations:
    called at least once, and the robot argument a plain tuple every time."""
    rng = np.random.default_rng(5)
    lo, hi = robot.tension_bounds
    T = rng.uniform(lo, hi, (PARALLEL_MIN_RODS // robot.n_legs + 1, robot.n_tensions))
    eq = robot.solve(T[0])
    robot.solve(T[1], guess=eq)
    robot.solve_state(T[1], eq)
    robot.solve_batch(T[:2])  # serial
    batch = robot.solve_batch(T)  # parallel
    robot.residual(batch.states[:1], T[:1])  # serial
    robot.residual(batch.states, T)  # parallel
    robot.sensitivity(eq)
    robot.linearise(eq.state, eq.tensions)
    res = robot.inverse(robot.rest_position - np.array([0.0, 0.0, 0.003]))
    res = robot.inverse(res.target + np.array([1e-4, 0.0, 0.0]), guess=res)  # the compiled tracking step
    assert res.reachable
    for d in ENTRY_POINTS:
        name = d.py_func.__qualname__
        assert d.signatures, f"{name} was not called"
        for sig in d.signatures:
            named = [t for t in sig if isinstance(t, types.BaseNamedTuple)]
            assert not named, f"{name} specialised for a named tuple: {named}"
            assert any(isinstance(t, types.BaseTuple) and len(t) == len(ck.ChainModel._fields) for t in sig)


_FRESH = """
import json
import numpy as np
from numba.core import event

compiled = []


class OnCompile(event.Listener):
    def on_start(self, ev):
        d = (ev.data or {}).get("dispatcher")
        compiled.append(d.py_func.__qualname__ if d is not None else "?")

    def on_end(self, ev):
        pass


event.register("numba:compile", OnCompile())
from pcr_core import ParallelRobot

robot = ParallelRobot.from_preset("paper")
eq = robot.solve(np.full(9, 2.0))
eq = robot.solve(np.full(9, 2.1), guess=eq)
res = robot.inverse(robot.rest_position - np.array([0.0, 0.0, 0.003]))
res = robot.inverse(res.target + np.array([1e-4, 0.0, 0.0]), guess=res)
print(json.dumps({"compiled": compiled, "reachable": bool(res.reachable)}))
"""


@pytest.mark.process
def test_a_fresh_process_loads_the_entry_points_from_the_disk_cache():
    """The first process may compile (a cold cache); the next one, from the same sources, must not."""
    runs = []
    for _ in range(2):
        proc = subprocess.run([sys.executable, "-c", _FRESH], capture_output=True, text=True, timeout=1800)
        assert proc.returncode == 0, proc.stderr[-2000:]
        runs.append(json.loads(proc.stdout.strip().splitlines()[-1]))
    assert all(r["reachable"] for r in runs)
    assert runs[1]["compiled"] == []
