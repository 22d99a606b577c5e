"""Compile the numba kernels ahead of the first real run (``pcr warmup``), and tell when a process has to.

numba compiles each ``@njit(cache=True)`` kernel on its first call and caches the machine code in the
``__pycache__`` beside the source; the first process after an install or a source change therefore
spends minutes compiling. ``pcr warmup`` (run by ``./run.sh setup`` and after a colcon build) does it
once; :func:`ensure_compiled` lets a node log a line and compile *before* it starts ROS, so that
Ctrl-C is honoured meanwhile.
"""
from __future__ import annotations

import importlib
import time
from typing import Callable

#: modules holding ``@njit(cache=True)`` kernels
KERNEL_MODULES = ("pcr_core.tendons", "pcr_core.rod", "pcr_core.closed_chain", "pcr_core.learning.kernels")


def _dispatchers():
    from numba.core.registry import CPUDispatcher

    for name in KERNEL_MODULES:
        module = importlib.import_module(name)
        for obj in vars(module).values():
            # inline="always" kernels are compiled into their callers, never on their own
            if isinstance(obj, CPUDispatcher) and obj.targetoptions.get("inline") != "always":
                yield obj


def uncached_kernels() -> list[str]:
    """Names of kernels without a valid on-disk cache entry (they compile on first use).

    Reads numba's cache index (private API, stable for years); a kernel whose cache cannot be
    inspected counts as uncached.
    """
    missing = []
    for disp in _dispatchers():
        try:
            cached = bool(disp._cache._cache_file._load_index())
        except Exception:  # noqa: BLE001 - an unreadable cache is a cache miss
            cached = False
        if not cached:
            missing.append(disp.py_func.__qualname__)
    return missing


def compile_kernels(progress: Callable[[str], None] | None = None) -> dict:
    """Run every kernel once (single and batched solves of both presets, the physics inverse, the
    ANN's inference) so that numba compiles and caches them. Returns timings, s."""
    import numpy as np

    from pcr_core.closed_chain import ParallelRobot
    from pcr_core.rod import PARALLEL_MIN_RODS

    say = progress or (lambda _msg: None)
    times = {}
    t0 = time.perf_counter()
    for preset in ("accurate", "paper"):
        t = time.perf_counter()
        say(f"statics kernels ({preset})")
        robot = ParallelRobot.from_preset(preset)
        T = np.full(9, 2.0)
        eq = robot.solve(T)
        robot.sensitivity(eq)                                              # serial residual kernel
        robot.retract(eq.state[None], np.zeros((1, robot.nx)), np.ones(1))
        robot.solve_batch(np.tile(T, (2, 1)))                              # serial batch kernel
        many = np.tile(T, (PARALLEL_MIN_RODS // 3 + 1, 1))
        batch = robot.solve_batch(many)                                    # parallel batch kernel
        robot.residual(batch.states, many)                                 # parallel residual kernel
        times[f"statics_{preset}_s"] = time.perf_counter() - t
    say("single rod")
    from pcr_core.rod import Rod

    rod = Rod()
    rod.solve(np.ones(rod.model.offsets.shape[0]))
    t = time.perf_counter()
    say("physics inverse")
    robot = ParallelRobot.from_preset("accurate")
    robot.inverse(robot.rest_position - np.array([0.0, 0.0, 0.003]))
    times["inverse_s"] = time.perf_counter() - t
    t = time.perf_counter()
    say("ANN inference")
    from pcr_core.learning.model import InverseModel

    model = InverseModel.load()
    centre = 0.5 * (model.workspace.lo + model.workspace.hi)
    model.predict(centre)
    model.predict(np.tile(centre, (4, 1)))
    times["ann_s"] = time.perf_counter() - t
    times["total_s"] = time.perf_counter() - t0
    return times


def ensure_compiled(log: Callable[[str], None]) -> bool:
    """Compile the kernels now if any is uncached, saying so through ``log``; True if it compiled.

    Call it before ``rclpy.init`` (rclpy's signal handler would swallow Ctrl-C during the compile).
    """
    missing = uncached_kernels()
    if not missing:
        return False
    log(f"compiling {len(missing)} numba kernels (first start after an install or a source change; "
        "takes minutes on 2 cores, cached afterwards; `pcr warmup` does it ahead) ...")
    t = time.perf_counter()
    compile_kernels()
    log(f"kernels compiled in {time.perf_counter() - t:.0f} s")
    return True
