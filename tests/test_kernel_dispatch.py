"""How the compiled entry points receive the robot (pcr_core.chain_kernels): its named ``ChainModel``
packed into a plain pair of arrays (``ParallelRobot.kernel_arrays``: the float fields in one array,
the sizes and tension_start in another), the named tuple rebuilt inside as views of the pair. The
robot's ``kernel_model`` views the same memory, the same numbers as the named model's evaluation, no
entry point specialised for a named tuple on any path of the statics and the tracking inverse, and a
fresh process loads them from numba's disk cache (compiles nothing)."""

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


def test_kernel_arrays_pack_the_named_model_and_rebuild_it(robot):
    model, arrays = robot.kernel_model, robot.kernel_arrays
    assert type(model) is ck.ChainModel and type(arrays) is tuple and len(arrays) == 2
    values, dims = arrays
    assert values.dtype == np.float64 and dims.dtype == np.int64 and values.flags.c_contiguous
    for name in ck.ChainModel._fields:  # the robot's model views the packed arrays (no copies)
        field = getattr(model, name)
        assert np.shares_memory(field, dims if name in ck.INT_FIELDS else values) or field.size == 0, name
    sizes = sum(getattr(model, name).size for name in ck.PACKED_FIELDS)
    assert sizes == values.size  # every value belongs to exactly one field
    rebuilt = ck.chain_model(arrays)  # the compiled rebuild, boxed back
    assert type(rebuilt) is ck.ChainModel
    for name in ck.ChainModel._fields:
        a, b = getattr(rebuilt, name), getattr(model, name)
        assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b), name
    # the Python-side loads and frames are the kernel's arrays
    assert robot.platform_force is model.f_ext and robot.base_frames is model.base_frames


def test_packing_keeps_every_field_of_a_fixed_joint_robot():
    """Field by field through the pack and the compiled rebuild: a robot with fixed joints (rotations
    present), unequal tendon counts per leg and a tendon gain and bias."""
    from pcr_core.config import RobotConfig

    legs = [
        {"tendons": [{"angle_deg": 90, "tension_gain": 0.9, "tension_bias": 0.1}, {"angle_deg": 270}]},
        {"tendons": [{"angle_deg": 0}, {"angle_deg": 120}, {"angle_deg": 240}]},
        {},
        {"tendons": [{"angle_deg": 45}]},
    ]
    spec = {"preset": "accurate", "legs": legs, "platform_joint": "fixed"}
    robot = ParallelRobot(RobotConfig.from_dict(spec))
    model = robot.kernel_model
    assert model.joint_rotations.shape == (4, 3, 3)
    assert list(model.tension_start) == [0, 2, 5, 8, 9]
    rebuilt = ck.chain_model(robot.kernel_arrays)
    for name in ck.ChainModel._fields:
        a, b = getattr(rebuilt, name), getattr(model, name)
        assert a.shape == b.shape and np.array_equal(a, b), name


def test_strain_rows_are_the_modes_of_the_basis_columns(robot):
    """Each strain coordinate belongs to one strain mode (a Legendre polynomial of one row of xi)."""
    cols = robot.basis.columns()
    assert list(robot.kernel_model.strain_rows) == [m for m, _ in cols]


def test_entry_point_gives_the_named_models_numbers_bit_for_bit(robot):
    """robot.residual (the packed entry point, the strain sums one product per column) against
    chain_eval called with the named model and a plain workspace (no strain rows: full sums)."""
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
            assert any(isinstance(t, types.BaseTuple) and len(t) == 2 for t in sig)  # the packed pair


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
