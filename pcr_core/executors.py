"""Executors for chunked work: inline (one worker), a process pool, or a Dask distributed cluster,
all behind ``concurrent.futures.Executor``.

Tasks are module-level functions with picklable arguments; results come back as they finish
(inline: one at a time, so each is saved before the next starts). Worker processes run with one
BLAS/OpenMP thread each (the pool gives the parallelism).
"""

from __future__ import annotations

import concurrent.futures as cf
import os

from pcr_core.errors import PCRInputError


def _limit_threads_env():
    """Environment for worker processes: one BLAS/OpenMP thread each (the pool gives parallelism)."""
    keys = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
    saved = {k: os.environ.get(k) for k in keys}
    for k in keys:
        os.environ.setdefault(k, "1")
    return saved


def _restore_env(saved):
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


class _InlineExecutor(cf.Executor):
    """Runs tasks in the calling process (workers=1): no pickling, same results."""

    def submit(self, fn, /, *args, **kwargs):
        fut = cf.Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # noqa: BLE001 - delivered through the future
            fut.set_exception(exc)
        return fut


def results_as_completed(executor, tasks):
    """Yield task results as they finish; inline: one task at a time (each saved before the next)."""
    if isinstance(executor, _InlineExecutor):
        for fn, args in tasks:
            yield fn(*args)
        return
    futures = [executor.submit(fn, *args) for fn, args in tasks]
    for fut in cf.as_completed(futures):
        yield fut.result()


def open_executor(workers=None, scheduler=None):
    """-> (executor, close(), description, n_workers). ``scheduler``: Dask distributed address."""
    if scheduler:
        try:
            from dask.distributed import Client
        except ImportError as exc:  # pragma: no cover
            raise PCRInputError(f"--scheduler needs dask[distributed]: {exc}") from None
        try:  # connect timeout: dask's distributed.comm.timeouts.connect (30 s unless configured)
            client = Client(scheduler)
        except (OSError, TimeoutError, ValueError) as exc:
            raise PCRInputError(f"cannot connect to Dask scheduler {scheduler!r}: {exc}") from None
        executor = client.get_executor(pure=False)
        n = sum(w.get("nthreads", 1) for w in client.scheduler_info().get("workers", {}).values())

        def close():
            executor.shutdown(wait=True)
            client.close()

        return executor, close, f"dask:{scheduler}", n or None
    n = int(workers) if workers else (os.cpu_count() or 1)
    if n < 1:
        raise PCRInputError(f"--workers must be >= 1, got {workers}")
    if n == 1:
        ex = _InlineExecutor()
        return ex, lambda: None, "inline", 1
    import multiprocessing

    saved = _limit_threads_env()
    ex = cf.ProcessPoolExecutor(max_workers=n, mp_context=multiprocessing.get_context("spawn"))

    def close():
        ex.shutdown(wait=True, cancel_futures=True)
        _restore_env(saved)

    return ex, close, "process_pool", n
