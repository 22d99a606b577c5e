"""`pcr generate`: seeded, chunked, resumable, parallel (process pool and Dask) dataset generation."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import pcr_core
from pcr_core import ParallelRobot, RobotConfig
from pcr_core.dataset import chunk_seed, chunk_tensions, generate_dataset
from pcr_core.dataset_file import ARRAY_NAMES, load_dataset
from pcr_core.errors import PCRInputError
from pcr_core.io import file_sha256


@pytest.fixture(scope="module")
def robot():
    return ParallelRobot.from_preset("accurate")


@pytest.fixture(scope="module")
def reference(tmp_path_factory, robot):
    """n=60 in chunks of 20, solved in this process: the reference for the other runs."""
    out = tmp_path_factory.mktemp("ref") / "d"
    s = generate_dataset(out, n=60, seed=7, robot=robot, chunk_size=20, workers=1, progress=False)
    return out, s


def _chunk_hashes(d):
    return {p.name: file_sha256(p) for p in sorted((Path(d) / "chunks").glob("chunk_*.npz"))}


def test_chunk_seeds_come_from_the_master_seed_sequence():
    kids = np.random.SeedSequence(7).spawn(5)
    for i, kid in enumerate(kids):
        assert chunk_seed(7, i).generate_state(4).tolist() == kid.generate_state(4).tolist()
    lo, hi = np.zeros(9), np.full(9, 20.0)
    t = chunk_tensions(7, 3, 1000, lo, hi)
    assert t.shape == (1000, 9) and t.min() >= 0 and t.max() <= 20 and t.std() > 5
    assert not np.array_equal(t[:5], chunk_tensions(7, 2, 5, lo, hi))


def test_dataset_contents_metadata_and_physics(reference, robot):
    out, s = reference
    assert (s.n, s.n_chunks, s.chunks_computed, s.chunks_reused) == (60, 3, 3, 0)
    ds = load_dataset(out)
    a = ds.arrays
    assert a["tensions"].shape == (60, 9) and a["positions"].shape == (60, 3)
    assert a["rotations"].shape == (60, 3, 3) and a["converged"].dtype == bool
    assert a["iterations"].dtype == np.int64 and set(ARRAY_NAMES) <= set(a)
    lo, hi = robot.tension_bounds
    assert np.all(a["tensions"] >= lo) and np.all(a["tensions"] <= hi)
    # rows are real physics: re-solve a few samples
    for i in (0, 31, 59):
        eq = robot.solve(a["tensions"][i])
        np.testing.assert_allclose(eq.position, a["positions"][i], atol=1e-9)
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["robot"]["fingerprint"] == robot.fingerprint()
    assert meta["robot"]["config"] == robot.config.to_dict()
    assert meta["spec"]["seed"] == 7 and meta["spec"]["preset"] == "accurate"
    assert meta["spec"]["tension_bounds"]["hi"] == hi.tolist()
    assert meta["summary"]["n_converged"] + meta["summary"]["n_nonconverged"] == 60
    assert {"solve_time_s_per_sample", "wall_time_s_this_run"} <= set(meta["timings"])
    assert "git_commit" in meta["code_version"]
    # a user can open a chunk with numpy alone
    with np.load(out / "chunks" / "chunk_00001.npz") as z:
        np.testing.assert_array_equal(z["positions"], a["positions"][20:40])


@pytest.mark.process
def test_rerun_is_byte_identical_and_independent_of_workers(tmp_path, reference, robot):
    ref_out, ref = reference
    s = generate_dataset(
        tmp_path / "pool", n=60, seed=7, robot=robot, chunk_size=20, workers=2, progress=False
    )
    assert s.executor == "process_pool" and s.fingerprint == ref.fingerprint
    assert _chunk_hashes(tmp_path / "pool") == _chunk_hashes(ref_out)
    other = generate_dataset(
        tmp_path / "seed8", n=60, seed=8, robot=robot, chunk_size=20, workers=1, progress=False
    )
    assert other.fingerprint != ref.fingerprint


def test_resume_reuses_finished_chunks_and_recomputes_missing_or_corrupt(tmp_path, reference, robot):
    ref_out, ref = reference
    out = tmp_path / "d"
    generate_dataset(out, n=60, seed=7, robot=robot, chunk_size=20, workers=1, progress=False)
    again = generate_dataset(out, n=60, seed=7, robot=robot, chunk_size=20, workers=1, progress=False)
    assert (again.chunks_computed, again.chunks_reused) == (0, 3)
    # a chunk lost (as if killed before it was written) and one corrupted on disk
    man = json.loads((out / "manifest.json").read_text())
    del man["chunks"]["1"]
    man["complete"] = False
    (out / "manifest.json").write_text(json.dumps(man))
    (out / "chunks" / "chunk_00001.npz").unlink()
    with pytest.raises(PCRInputError, match="incomplete"):
        load_dataset(out)
    with open(out / "chunks" / "chunk_00002.npz", "r+b") as fh:
        fh.seek(200)
        fh.write(b"\xff\xff\xff\xff")
    s = generate_dataset(out, n=60, seed=7, robot=robot, chunk_size=20, workers=1, progress=False)
    assert (s.chunks_computed, s.chunks_reused) == (2, 1)
    assert s.fingerprint == ref.fingerprint
    assert _chunk_hashes(out) == _chunk_hashes(ref_out)


def test_corrupt_chunk_is_detected_on_load_and_settings_mismatch_is_refused(tmp_path, robot):
    out = tmp_path / "d"
    generate_dataset(out, n=30, seed=1, robot=robot, chunk_size=10, workers=1, progress=False)
    with pytest.raises(PCRInputError, match="different settings"):
        generate_dataset(out, n=31, seed=1, robot=robot, chunk_size=10, workers=1, progress=False)
    with pytest.raises(PCRInputError, match="different settings"):
        generate_dataset(out, n=30, seed=2, robot=robot, chunk_size=10, workers=1, progress=False)
    data = (out / "chunks" / "chunk_00000.npz").read_bytes()
    (out / "chunks" / "chunk_00000.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(PCRInputError, match="checksum"):
        load_dataset(out)
    with pytest.raises(PCRInputError):
        load_dataset(tmp_path / "nothing")
    for bad in (dict(n=0), dict(chunk_size=0), dict(mode="bogus")):
        kw = dict(n=10, seed=0, robot=robot, chunk_size=5, workers=1, progress=False) | bad
        with pytest.raises(PCRInputError):
            generate_dataset(tmp_path / "bad", **kw)


def test_nonconverged_samples_are_kept_flagged_and_counted(tmp_path):
    # a robot whose tension range reaches far beyond the design range: some solves fail
    robot = ParallelRobot(RobotConfig(tension_max=1000.0))
    s = generate_dataset(tmp_path / "d", n=40, seed=0, robot=robot, chunk_size=20, workers=1, progress=False)
    ds = load_dataset(tmp_path / "d")
    conv = ds.arrays["converged"]
    assert ds.n == 40 and 0 < s.n_nonconverged < 40
    assert s.n_nonconverged == int((~conv).sum())
    assert ds.metadata["summary"]["n_nonconverged"] == s.n_nonconverged
    man = json.loads((tmp_path / "d" / "manifest.json").read_text())
    assert sum(c["n"] - c["n_converged"] for c in man["chunks"].values()) == s.n_nonconverged


@pytest.mark.process
def test_killed_cli_run_resumes_without_redoing_finished_chunks(tmp_path):
    """The run is killed once its manifest (rewritten every MANIFEST_INTERVAL_S = 1 s) lists 5
    chunks; it must last several such intervals (30 000 samples' solves)."""
    out = tmp_path / "big"
    n_chunks = 3000
    cmd = [
        sys.executable,
        "-m",
        "pcr_core.cli.main",
        "generate",
        "--n",
        str(10 * n_chunks),
        "--chunk-size",
        "10",
        "--seed",
        "3",
        "--workers",
        "1",
        "--out",
        str(out),
        "--no-progress",
    ]
    code = Path(pcr_core.__file__).absolute().parent.parent  # the copy under test (colcon: the install)
    env = dict(os.environ, PYTHONPATH=str(code) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    done_before = 0
    deadline = time.time() + 120
    try:
        while time.time() < deadline:
            try:
                man = json.loads((out / "manifest.json").read_text())
                done_before = len(man["chunks"])
            except (OSError, ValueError):
                done_before = 0
            if done_before >= 5:
                break
            assert proc.poll() is None, proc.stderr.read().decode()
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(30)
    man = json.loads((out / "manifest.json").read_text())
    assert not man["complete"] and 5 <= len(man["chunks"]) < n_chunks
    finished = set(man["chunks"])
    res = subprocess.run(cmd + ["--json"], env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert summary["chunks_reused"] >= len(finished)
    assert summary["chunks_computed"] + summary["chunks_reused"] == n_chunks
    ds = load_dataset(out)
    assert ds.n == 10 * n_chunks
    # identical to what an uninterrupted run produces (checked on a subset of chunks)
    robot = ParallelRobot.from_preset("accurate")
    from pcr_core.dataset import solve_chunk

    lo, hi = robot.tension_bounds
    for i in (0, 4, n_chunks - 1):
        fresh = solve_chunk(robot, i, 10, 3, lo, hi)["arrays"]
        for k in ARRAY_NAMES:
            np.testing.assert_array_equal(fresh[k], ds.arrays[k][10 * i : 10 * i + 10])


@pytest.mark.process
def test_dask_local_cluster_gives_the_same_dataset(tmp_path, reference, robot):
    distributed = pytest.importorskip("dask.distributed")
    ref_out, ref = reference
    with distributed.LocalCluster(
        processes=True, n_workers=2, threads_per_worker=1, dashboard_address=None
    ) as cluster:
        s = generate_dataset(
            tmp_path / "dask",
            n=60,
            seed=7,
            robot=robot,
            chunk_size=20,
            scheduler=cluster.scheduler_address,
            progress=False,
        )
    assert s.executor.startswith("dask:") and s.workers == 2
    assert s.fingerprint == ref.fingerprint
    assert _chunk_hashes(tmp_path / "dask") == _chunk_hashes(ref_out)


def test_chunk_files_missing_from_the_manifest_are_verified_then_adopted(tmp_path, reference, robot):
    ref_out, ref = reference
    out = tmp_path / "d"
    generate_dataset(out, n=60, seed=7, robot=robot, chunk_size=20, workers=1, progress=False)
    other = tmp_path / "o"
    generate_dataset(other, n=60, seed=99, robot=robot, chunk_size=20, workers=1, progress=False)
    # as if killed after writing chunks 0 and 1 but before the manifest listed them; chunk 1's file
    # is a well-formed chunk of another dataset, which must not be adopted
    man = json.loads((out / "manifest.json").read_text())
    del man["chunks"]["0"], man["chunks"]["1"]
    man["complete"] = False
    (out / "manifest.json").write_text(json.dumps(man))
    (out / "chunks" / "chunk_00001.npz").write_bytes((other / "chunks" / "chunk_00001.npz").read_bytes())
    s = generate_dataset(out, n=60, seed=7, robot=robot, chunk_size=20, workers=1, progress=False)
    assert (s.chunks_computed, s.chunks_reused) == (1, 2)
    assert s.fingerprint == ref.fingerprint
    assert _chunk_hashes(out) == _chunk_hashes(ref_out)
