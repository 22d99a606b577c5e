"""pcr_core.warmup.LateWork: after arm() a compiled kernel refuses a new specialisation at once, and
any compile or import that still happens is counted and named (what every node's /diagnostics
reports as late_compiles / late_imports)."""

import importlib
import sys

import numpy as np
import pytest
from numba import njit

from pcr_core.warmup import LateWork, dispatchers


@njit(cache=False)
def _twice(x):
    return 2 * x


@pytest.fixture
def watch():
    w = LateWork()
    yield w
    w.disarm()


def test_dispatchers_finds_the_kernels_of_a_module_only():
    import pcr_core.block_solve  # noqa: F401  (module-level kernels)

    mine = dispatchers(__name__)
    assert _twice in mine and all(d.py_func.__module__ == __name__ for d in mine)
    core = dispatchers("pcr_core")
    assert core and _twice not in core
    assert all(d.py_func.__module__.startswith("pcr_core") for d in core)


def test_dispatchers_finds_kernels_in_a_frozen_heap():
    """A node freezes its start-up heap (gc.freeze) before a lifecycle configure arms the kernels:
    gc.get_objects() alone does not list the permanent generation."""
    import gc

    gc.freeze()
    try:
        n = gc.get_freeze_count()
        assert n > 0 and _twice in dispatchers(__name__)
        assert gc.get_freeze_count() >= n  # frozen again
    finally:
        gc.unfreeze()


def test_an_armed_kernel_refuses_a_new_specialisation_and_keeps_its_own(watch):
    assert _twice(1.5) == 3.0  # float64 specialisation compiled before arm
    assert watch.arm(__name__) >= 1
    assert _twice(2.5) == 5.0  # the compiled specialisation still serves
    with pytest.raises(TypeError, match="No matching definition"):
        _twice(np.arange(3))  # an array would need a new one: refused at once, not compiled
    assert watch.stats()["late_compiles"] == 0
    watch.disarm()
    assert (_twice(np.arange(3)) == [0, 2, 4]).all()  # disarm allows compiling again


def test_a_late_compile_is_counted_and_named(watch):
    watch.arm(__name__)

    @njit(cache=False)
    def _late_kernel(x):  # not compiled at arm(): cannot be disabled, its compile is counted
        return x + 1

    assert _late_kernel(1) == 2
    stats = watch.stats()
    assert stats["late_compiles"] == 1
    assert "_late_kernel(int64)" in stats["late_first"] and stats["late_first"].startswith("compile of")


def test_a_late_import_is_counted_and_named(watch, tmp_path, monkeypatch):
    (tmp_path / "pcr_probe_late_module.py").write_text("X = 1\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    watch.arm(__name__)
    assert watch.stats() == {"late_compiles": 0, "late_imports": 0, "late_first": "none"}
    try:
        importlib.import_module("pcr_probe_late_module")
        stats = watch.stats()
        assert stats["late_imports"] == 1 and stats["late_first"] == "import of pcr_probe_late_module"
    finally:
        sys.modules.pop("pcr_probe_late_module", None)


def test_unarmed_counts_nothing():
    w = LateWork()
    assert w.stats() == {"late_compiles": 0, "late_imports": 0, "late_first": "none"}


@njit(cache=True)
def _cached_kernel(x):
    return x - 1


def test_a_late_cache_load_is_counted_too(watch):
    """A kernel never called before arm() and found in numba's cache fires no compile event: its new
    specialisation is counted all the same."""
    _cached_kernel.py_func(1)  # (plain Python: nothing compiled yet)
    watch.arm(__name__)
    assert _cached_kernel(3) == 2
    stats = watch.stats()
    assert stats["late_compiles"] == 1 and "_cached_kernel" in stats["late_first"]


def test_warmup_progress_counts_its_steps():
    """`pcr warmup`'s progress lines number every step out of the right total (a wrong total once
    ended a fresh compile with StopIteration)."""
    from pcr_core import warmup

    lines = []
    warmup.compile_kernels(lines.append)
    assert [line.split("]")[0] for line in lines] == [
        f"[{k}/{warmup._STEPS}, {line.split(', ')[1].split(' s]')[0]} s" for k, line in enumerate(lines, 1)
    ]
    assert len(lines) == warmup._STEPS
