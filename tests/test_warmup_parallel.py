"""pcr warmup's parallel compile: while its cache lock is active, numba's index saves of two
processes never interleave (an interleaved save drops an index entry or names another
specialisation's code file), and the parts it runs in parallel leave the whole warmup to the
serial pass."""

from __future__ import annotations

import fcntl
import threading

from numba.core.caching import IndexDataCacheFile

from pcr_core import warmup


def _cache_file(folder, stamp=("stamp", 1)):
    return IndexDataCacheFile(cache_path=str(folder), filename_base="kernel-1.py311", source_stamp=stamp)


def test_a_save_waits_for_the_lock_and_keeps_every_entry(tmp_path):
    """A save under the lock waits while another holder has it, then extends the index read at that
    moment: both specialisations stay indexed, each with its own code file."""
    lock = tmp_path / "numba_cache.lock"
    _cache_file(tmp_path).save(("int64",), b"code of the int64 version")
    done = threading.Event()
    with open(lock, "a") as held:
        fcntl.flock(held, fcntl.LOCK_EX)  # another process's save in progress

        def save():
            with warmup._CacheLock(str(lock)):
                _cache_file(tmp_path).save(("float64",), b"code of the float64 version")
            done.set()

        saver = threading.Thread(target=save, daemon=True)
        saver.start()
        assert not done.wait(1.0), "the save did not wait for the lock"
        fcntl.flock(held, fcntl.LOCK_UN)
    assert done.wait(60.0)
    saver.join(60.0)
    index = _cache_file(tmp_path)
    assert index.load(("int64",)) == b"code of the int64 version"
    assert index.load(("float64",)) == b"code of the float64 version"
    assert len(list(tmp_path.glob("kernel-1.py311.*.nbc"))) == 2


def test_the_lock_is_undone_on_exit(tmp_path):
    save, load = IndexDataCacheFile.save, IndexDataCacheFile.load
    with warmup._CacheLock(str(tmp_path / "lock")):
        assert IndexDataCacheFile.save is not save and IndexDataCacheFile.load is not load
    assert IndexDataCacheFile.save is save and IndexDataCacheFile.load is load


def test_the_parallel_parts_are_importable_functions_and_workers_are_bounded():
    """The spawned processes run module-level functions (a spawn pickles them by name); at most one
    process per part, at least one."""
    assert all(getattr(warmup, f.__name__) is f for f in warmup._PREFILL)
    assert 1 <= warmup.default_workers() <= len(warmup._PREFILL)
