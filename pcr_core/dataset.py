"""Datasets of platform positions and tensions: the paper's, and a well-posed one.

Paper mode: ``n`` samples of the robot's tensions (nine for the paper robot) drawn uniformly in
``robot.tension_bounds`` and solved by ``robot.solve_batch`` (``accurate`` preset by default). Every
sample is kept; non-converged ones carry ``converged = False`` and are counted in the summary
(training uses converged rows only).

Inverse mode: ``n`` targets drawn uniformly inside the reachable workspace (its hull shrunk by
``INVERSE_INSET``; :mod:`pcr_core.workspace`), each labelled with the least-effort tensions of the
physics inverse (``robot.inverse``), so that every sample is the effort-optimal tension vector for
its position; ``converged`` is True where the inverse reached the target, ``residual_norm`` holds the
position error (m).

On disk: a directory of chunk files, a manifest and a metadata record (:mod:`pcr_core.dataset_file`,
which also reads it back: ``load_dataset``).

Reproducibility: chunk ``i`` (rows ``i*chunk_size ...``) draws its tensions from
``numpy.random.default_rng(SeedSequence(seed, spawn_key=(i,)))`` (= ``SeedSequence(seed).spawn(k)[i]``),
so the arrays depend on ``(n, seed, chunk_size, robot)`` only, never on the number of workers, the
executor, or the order in which chunks finish. Chunk files are written atomically with fixed zip
timestamps, so the same settings give byte-identical files. A killed run resumes: re-running the
same command reuses every chunk listed in the manifest whose checksum matches.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pcr_core.dataset_file import (  # noqa: F401 (re-exported: the reader's names, also from here)
    ARRAY_NAMES,
    DATASET_FORMAT,
    DATASET_FORMAT_VERSION,
    Dataset,
    chunk_filename,
    chunk_ranges,
    dataset_fingerprint,
    load_arrays,
    load_dataset,
)
from pcr_core.errors import PCRInputError
from pcr_core.executors import open_executor, results_as_completed
from pcr_core.io import code_version, file_sha256, read_json, read_npz, write_json, write_npz
from pcr_core.tension_vector import uniform_tensions

DEFAULT_N = 2000
DEFAULT_CHUNK_SIZE = 250
DEFAULT_PRESET = "accurate"
#: how the samples are made (``pcr generate --mode``)
DATASET_MODES = ("paper", "inverse")
#: inverse mode: targets are drawn this far (m) inside the reachable-workspace hull (the convex
#: hull overestimates the slightly non-convex set near its bottom faces by up to ~0.3 mm)
INVERSE_INSET = 5e-4


# ---------------------------------------------------------------------------------------- chunks
def chunk_seed(seed: int, index: int) -> np.random.SeedSequence:
    """Seed of chunk ``index``: ``SeedSequence(seed).spawn(k)[index]`` for any k > index."""
    return np.random.SeedSequence(int(seed), spawn_key=(int(index),))


def chunk_tensions(seed: int, index: int, size: int, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(size, M) tensions (N), uniform in [lo, hi] per tendon, for chunk ``index``."""
    return uniform_tensions(lo, hi, size, np.random.default_rng(chunk_seed(seed, index)))


def solve_chunk(robot, index: int, size: int, seed: int, lo, hi) -> dict:
    """Worker task: draw chunk ``index``'s tensions and solve them. Returns arrays + wall time (s).

    Module-level (picklable) so process pools and Dask workers can run it.
    """
    t0 = time.perf_counter()
    tensions = chunk_tensions(seed, index, size, lo, hi)
    batch = robot.solve_batch(tensions)
    arrays = {
        "tensions": tensions,
        "positions": np.asarray(batch.positions, dtype=np.float64).reshape(size, 3),
        "rotations": np.asarray(batch.rotations, dtype=np.float64).reshape(size, 3, 3),
        "converged": np.asarray(batch.converged, dtype=bool).reshape(size),
        "iterations": np.asarray(batch.iterations, dtype=np.int64).reshape(size),
        "residual_norm": np.asarray(batch.residual_norm, dtype=np.float64).reshape(size),
    }
    return {"index": int(index), "arrays": arrays, "time_s": time.perf_counter() - t0, "pid": os.getpid()}


def inverse_chunk(robot, index: int, size: int, seed: int, lo, hi, workspace=None) -> dict:
    """Worker task of the inverse mode: targets uniform in the workspace hull, physics labels."""
    t0 = time.perf_counter()
    rng = np.random.default_rng(chunk_seed(seed, index))
    targets = workspace.sample(size, rng, margin=-INVERSE_INSET, batch=4 * size)
    rows = [robot.inverse(p) for p in targets]
    arrays = {
        "tensions": np.array([r.tensions for r in rows]).reshape(size, robot.n_tensions),
        "positions": np.array([r.position for r in rows]).reshape(size, 3),
        "rotations": np.array([r.rotation for r in rows]).reshape(size, 3, 3),
        "converged": np.array([r.reachable and r.converged for r in rows], dtype=bool).reshape(size),
        "iterations": np.array([r.iterations for r in rows], dtype=np.int64).reshape(size),
        "residual_norm": np.array([r.error for r in rows], dtype=np.float64).reshape(size),
    }
    return {"index": int(index), "arrays": arrays, "time_s": time.perf_counter() - t0, "pid": os.getpid()}


# ----------------------------------------------------------------------------------------- spec
def _robot_record(robot, preset, source=None):
    """The dataset's (and its models') robot record; ``source``: where a robot from a file came from
    (:meth:`pcr_core.config.RobotSpec.record`: the file's name, checksum and text)."""
    lo, hi = (np.asarray(b, float) for b in robot.tension_bounds)
    record = {
        "preset": preset,
        "fingerprint": robot.fingerprint(),
        "config": robot.config.to_dict(),
        "describe": robot.describe(),
    }
    if source is not None:
        record["source"] = dict(source)
    return record, lo, hi


def _spec(robot, preset, n, seed, chunk_size, mode, source=None):
    record, lo, hi = _robot_record(robot, preset, source)
    return {
        "format": DATASET_FORMAT,
        "format_version": DATASET_FORMAT_VERSION,
        "mode": mode,
        "n": int(n),
        "seed": int(seed),
        "chunk_size": int(chunk_size),
        "tension_bounds": {"lo": lo.tolist(), "hi": hi.tolist(), "unit": "N"},
        "robot_fingerprint": record["fingerprint"],
        "preset": preset,
        "arrays": list(ARRAY_NAMES),
    }, record


_SPEC_KEYS = (
    "format",
    "format_version",
    "mode",
    "n",
    "seed",
    "chunk_size",
    "tension_bounds",
    "robot_fingerprint",
)


@dataclass
class GenerationSummary:
    out: str
    n: int
    n_converged: int
    n_nonconverged: int
    n_chunks: int
    chunks_computed: int
    chunks_reused: int
    fingerprint: str
    wall_time_s: float
    executor: str
    workers: int | None
    metadata: dict = field(repr=False, default_factory=dict)

    def to_dict(self) -> dict:
        d = dict(self.__dict__)
        d.pop("metadata")
        return d


# ------------------------------------------------------------------------------------- generate
#: The manifest is rewritten at most this often (s) while chunks finish, and always at the end; a
#: chunk file written after the last rewrite is adopted on resume once verified (``_adopt_orphans``).
MANIFEST_INTERVAL_S = 1.0


def _write_manifest(path, manifest):
    manifest["chunks"] = dict(sorted(manifest["chunks"].items(), key=lambda kv: int(kv[0])))
    write_json(path, manifest)


def _adopt_orphans(out, spec, done, lo, hi) -> dict:
    """Chunk files missing from the manifest whose tensions are exactly the ones chunk ``i`` draws.

    Files are written atomically, so a present file is complete; the tension check proves it is
    this chunk of this dataset (same seed, size, bounds). Anything else is recomputed.
    """
    adopted = {}
    for i, s_, e in chunk_ranges(spec["n"], spec["chunk_size"]):
        f = out / chunk_filename(i)
        if i in done or not f.exists():
            continue
        try:
            arrs = read_npz(f, ARRAY_NAMES)
        except PCRInputError:
            continue
        if arrs["tensions"].shape != (e - s_, lo.shape[0]) or any(
            arrs[k].shape[0] != e - s_ for k in ARRAY_NAMES
        ):
            continue
        if not np.array_equal(arrs["tensions"], chunk_tensions(spec["seed"], i, e - s_, lo, hi)):
            continue
        adopted[i] = {
            "file": chunk_filename(i),
            "sha256": file_sha256(f),
            "n": e - s_,
            "n_converged": int(arrs["converged"].sum()),
            "time_s": None,
        }
    return adopted


def _check_request(n, chunk_size, mode):
    if mode not in DATASET_MODES:
        raise PCRInputError(f"dataset mode {mode!r} is not available; choose one of {DATASET_MODES}")
    n, chunk_size = int(n), int(chunk_size)
    if n < 1:
        raise PCRInputError(f"--n must be >= 1, got {n}")
    if chunk_size < 1:
        raise PCRInputError(f"--chunk-size must be >= 1, got {chunk_size}")
    return n, chunk_size


def _reusable_chunks(out, spec, lo, hi) -> dict:
    """Chunks of an earlier run of the same command in ``out`` that can be kept: listed in its
    manifest with a matching checksum, or (paper mode) verified orphans. A manifest with other
    settings is refused. Leftover temporary files are removed."""
    manifest_path = out / "manifest.json"
    done = {}
    if manifest_path.exists():
        old = read_json(manifest_path)
        diff = [k for k in _SPEC_KEYS if old.get("spec", {}).get(k) != spec[k]]
        if diff:
            raise PCRInputError(
                f"{out} already holds a dataset made with different settings ({', '.join(diff)}); "
                "use another --out or delete it"
            )
        for key, rec in old.get("chunks", {}).items():
            f = out / rec["file"]
            if f.exists() and file_sha256(f) == rec["sha256"]:
                done[int(key)] = rec
    (out / "chunks").mkdir(parents=True, exist_ok=True)
    if spec["mode"] == "paper":  # chunk files written after the last manifest update (kill in between)
        done.update(_adopt_orphans(out, spec, done, lo, hi))
    for stale in (out / "chunks").glob(".*.tmp"):
        stale.unlink(missing_ok=True)
    return done


def _chunk_tasks(robot, spec, todo, lo, hi) -> list:
    """(function, args) of every chunk still to compute."""
    if spec["mode"] == "inverse":
        from pcr_core.workspace import ReachableWorkspace

        ws = ReachableWorkspace.load_or_compute(robot)
        return [(inverse_chunk, (robot, i, e - s, spec["seed"], lo, hi, ws)) for i, s, e in todo]
    return [(solve_chunk, (robot, i, e - s, spec["seed"], lo, hi)) for i, s, e in todo]


def _compute_chunks(out, manifest, tasks, n, workers, scheduler, progress):
    """Run ``tasks`` on the executor, saving each chunk and its manifest record as it finishes.
    -> (executor description, number of workers)."""
    from tqdm import tqdm

    manifest_path = out / "manifest.json"
    executor, close, desc, n_workers = open_executor(workers, scheduler)
    done_n = sum(c["n"] for c in manifest["chunks"].values())
    bar = tqdm(
        total=n, initial=done_n, unit="sample", desc="pcr generate", disable=not progress, dynamic_ncols=True
    )
    try:
        n_bad = sum(c["n"] - c["n_converged"] for c in manifest["chunks"].values())
        last_write = time.perf_counter()
        for res in results_as_completed(executor, tasks):
            i = res["index"]
            arrays = res["arrays"]
            digest = write_npz(out / chunk_filename(i), arrays)
            rec = {
                "file": chunk_filename(i),
                "sha256": digest,
                "n": int(arrays["tensions"].shape[0]),
                "n_converged": int(arrays["converged"].sum()),
                "time_s": float(res["time_s"]),
            }
            manifest["chunks"][str(i)] = rec
            n_bad += rec["n"] - rec["n_converged"]
            if time.perf_counter() - last_write >= MANIFEST_INTERVAL_S:
                _write_manifest(manifest_path, manifest)
                last_write = time.perf_counter()
            bar.update(rec["n"])
            bar.set_postfix(nonconverged=n_bad)
    finally:
        bar.close()
        close()
        _write_manifest(manifest_path, manifest)
    return desc, n_workers


def _metadata(spec, robot_record, data, chunk_recs, n, wall, computed, reused, desc, n_workers) -> dict:
    """The ``metadata.json`` record of a complete dataset."""
    n_conv = int(data["converged"].sum())
    solve_total = float(sum(c.get("time_s") or 0.0 for c in chunk_recs))
    return {
        "spec": spec,
        "robot": robot_record,
        "summary": {
            "n": n,
            "n_converged": n_conv,
            "n_nonconverged": n - n_conv,
            "fingerprint": dataset_fingerprint(data),
            "iterations_mean": float(data["iterations"].mean()),
            "iterations_max": int(data["iterations"].max()),
        },
        "timings": {
            "wall_time_s_this_run": wall,
            "chunks_computed_this_run": computed,
            "chunks_reused_this_run": reused,
            "solve_time_s_total": solve_total,
            "solve_time_s_per_sample": solve_total / n,
            "executor": desc,
            "workers": n_workers,
        },
        "code_version": code_version(),
        "created_unix": time.time(),
    }


def generate_dataset(
    out,
    n: int = DEFAULT_N,
    seed: int = 0,
    robot=None,
    preset: str = DEFAULT_PRESET,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
    workers=None,
    scheduler=None,
    mode: str = "paper",
    progress: bool = True,
    source: dict | None = None,
) -> GenerationSummary:
    """Generate (or resume) a dataset in directory ``out``. See the module docstring. ``source``:
    the robot file's record (:meth:`pcr_core.config.RobotSpec.record`), kept in the metadata."""
    n, chunk_size = _check_request(n, chunk_size, mode)
    if robot is None:
        from pcr_core import ParallelRobot

        robot = ParallelRobot.from_preset(preset)
    out = Path(out)
    spec, robot_record = _spec(robot, preset, n, seed, chunk_size, mode, source)
    lo = np.asarray(spec["tension_bounds"]["lo"])
    hi = np.asarray(spec["tension_bounds"]["hi"])
    done = _reusable_chunks(out, spec, lo, hi)
    manifest_path = out / "manifest.json"
    manifest = {"spec": spec, "chunks": {str(k): v for k, v in sorted(done.items())}, "complete": False}
    write_json(manifest_path, manifest)

    ranges = chunk_ranges(n, chunk_size)
    todo = [(i, s, e) for i, s, e in ranges if i not in done]
    t0 = time.perf_counter()
    desc, n_workers = "none", None
    if todo:
        desc, n_workers = _compute_chunks(
            out, manifest, _chunk_tasks(robot, spec, todo, lo, hi), n, workers, scheduler, progress
        )
    wall = time.perf_counter() - t0

    data = load_arrays(out, manifest)
    metadata = _metadata(
        spec,
        robot_record,
        data,
        manifest["chunks"].values(),
        n,
        wall,
        len(todo),
        len(ranges) - len(todo),
        desc,
        n_workers,
    )
    write_json(out / "metadata.json", metadata)
    manifest["complete"] = True
    manifest["fingerprint"] = metadata["summary"]["fingerprint"]
    write_json(manifest_path, manifest)
    summary = metadata["summary"]
    return GenerationSummary(
        out=str(out),
        n=n,
        n_converged=summary["n_converged"],
        n_nonconverged=summary["n_nonconverged"],
        n_chunks=len(ranges),
        chunks_computed=len(todo),
        chunks_reused=len(ranges) - len(todo),
        fingerprint=summary["fingerprint"],
        wall_time_s=wall,
        executor=desc,
        workers=n_workers,
        metadata=metadata,
    )
