"""On-disk format of a dataset and its reader (numpy + json only; no generation code).

A dataset is a directory::

    DIR/manifest.json          spec (n, seed, chunk size, robot fingerprint, bounds) + finished chunks
    DIR/chunks/chunk_00000.npz tensions (m, 9) N, positions (m, 3) m, rotations (m, 3, 3),
                               converged (m,) bool, iterations (m,) int64, residual_norm (m,)
    DIR/metadata.json          written when complete: robot description + config, preset, seed,
                               bounds, code version, timings, counts, dataset fingerprint

Chunk ``i`` holds rows ``i*chunk_size ...``; every chunk file's sha256 is in the manifest and the
fingerprint of the concatenated arrays (:func:`pcr_core.io.arrays_fingerprint` over
``ARRAY_NAMES``) in the metadata. Written by :func:`pcr_core.dataset.generate_dataset`.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pcr_core.errors import PCRInputError
from pcr_core.io import arrays_fingerprint, file_sha256, read_json, read_npz

DATASET_FORMAT = "pcr_dataset"
DATASET_FORMAT_VERSION = 1
#: Arrays of a chunk, in file order (and in the order of the dataset fingerprint).
ARRAY_NAMES = ("tensions", "positions", "rotations", "converged", "iterations", "residual_norm")


def dataset_fingerprint(arrays: dict) -> str:
    """The fingerprint recorded in ``metadata.json``: sha256 over ``ARRAY_NAMES`` (independent of
    chunking)."""
    return arrays_fingerprint(arrays, ARRAY_NAMES)


#: :func:`content_differences` tolerances: platform positions (m) and tensions (N), on the
#: per-coordinate mean and root-mean-square over the converged rows
CONTENT_ATOL = {"positions": 1e-9, "tensions": 1e-6}


def content_summary(arrays: dict) -> dict:
    """What a dataset holds, in a form that survives last-bit changes of the solver: row count,
    the exact converged mask (its sha256), and per-coordinate mean and RMS of the converged rows'
    tensions (N) and positions (m). Recorded by training beside the bit-exact fingerprint."""
    conv = np.asarray(arrays["converged"], bool)
    out = {
        "n": int(conv.size),
        "n_converged": int(conv.sum()),
        "converged_sha256": hashlib.sha256(np.packbits(conv).tobytes()).hexdigest(),
    }
    for name in CONTENT_ATOL:
        x = np.asarray(arrays[name], float)[conv]
        out[f"{name}_mean"] = x.mean(axis=0).tolist()
        out[f"{name}_rms"] = np.sqrt(np.mean(x**2, axis=0)).tolist()
    return out


def content_differences(recorded: dict, actual: dict) -> list:
    """Readable differences between two :func:`content_summary` records ([] = the same data up to
    ``CONTENT_ATOL``)."""
    diffs = [
        f"{k}: {recorded.get(k)} != {actual.get(k)}"
        for k in ("n", "n_converged", "converged_sha256")
        if recorded.get(k) != actual.get(k)
    ]
    if diffs:
        return diffs
    for name, atol in CONTENT_ATOL.items():
        for stat in ("mean", "rms"):
            key = f"{name}_{stat}"
            d = float(np.max(np.abs(np.subtract(recorded[key], actual[key]))))
            if not d <= atol:
                diffs.append(f"{key} differs by {d:.3g} (tolerance {atol:g})")
    return diffs


def chunk_ranges(n: int, chunk_size: int) -> list:
    """[(index, start, stop)] covering range(n)."""
    return [(i, s, min(n, s + chunk_size)) for i, s in enumerate(range(0, n, chunk_size))]


def chunk_filename(index: int) -> str:
    return f"chunks/chunk_{index:05d}.npz"


def load_arrays(out, manifest=None) -> dict:
    """Concatenate all chunks of a dataset directory (checksums verified)."""
    out = Path(out)
    manifest = manifest or read_json(out / "manifest.json")
    spec = manifest.get("spec", {})
    if spec.get("format") != DATASET_FORMAT:
        raise PCRInputError(f"{out}: not a pcr dataset (manifest format {spec.get('format')!r})")
    ranges = chunk_ranges(int(spec["n"]), int(spec["chunk_size"]))
    missing = [i for i, _, _ in ranges if str(i) not in manifest.get("chunks", {})]
    if missing:
        raise PCRInputError(
            f"{out}: dataset incomplete ({len(ranges) - len(missing)} of {len(ranges)} chunks); "
            "re-run the same `pcr generate` command to resume"
        )
    parts = {k: [] for k in ARRAY_NAMES}
    for i, s, e in ranges:
        rec = manifest["chunks"][str(i)]
        f = out / rec["file"]
        if not f.exists():
            raise PCRInputError(f"{f}: chunk file missing; re-run `pcr generate` to recompute it")
        if file_sha256(f) != rec["sha256"]:
            raise PCRInputError(
                f"{f}: checksum mismatch (corrupt chunk); delete it and re-run `pcr generate`"
            )
        arrs = read_npz(f, ARRAY_NAMES)
        if arrs["tensions"].shape[0] != e - s:
            raise PCRInputError(f"{f}: expected {e - s} rows, found {arrs['tensions'].shape[0]}")
        for k in ARRAY_NAMES:
            parts[k].append(arrs[k])
    return {k: np.concatenate(v, axis=0) for k, v in parts.items()}


@dataclass
class Dataset:
    """A loaded dataset: arrays (see ``ARRAY_NAMES``) + its metadata record."""

    path: str
    arrays: dict
    metadata: dict

    @property
    def n(self) -> int:
        return int(self.arrays["tensions"].shape[0])

    @property
    def fingerprint(self) -> str:
        return self.metadata["summary"]["fingerprint"]

    @property
    def robot_fingerprint(self) -> str:
        return self.metadata["spec"]["robot_fingerprint"]

    @property
    def tension_bounds(self):
        tb = self.metadata["spec"]["tension_bounds"]
        return np.asarray(tb["lo"], float), np.asarray(tb["hi"], float)

    def __getattr__(self, name):
        arrays = self.__dict__.get("arrays", {})
        if name in arrays:
            return arrays[name]
        raise AttributeError(name)


def load_dataset(path) -> Dataset:
    """Load a complete dataset directory written by ``generate_dataset`` (``pcr generate``)."""
    path = Path(path)
    if not path.is_dir():
        raise PCRInputError(f"{path}: not a dataset directory (expected manifest.json + chunks/)")
    if not (path / "manifest.json").is_file():
        raise PCRInputError(f"{path}: not a dataset directory (no manifest.json; `pcr generate` makes one)")
    manifest = read_json(path / "manifest.json")
    if not manifest.get("complete"):
        raise PCRInputError(f"{path}: dataset incomplete; re-run the same `pcr generate` command to resume")
    arrays = load_arrays(path, manifest)
    metadata = read_json(path / "metadata.json")
    fp = dataset_fingerprint(arrays)
    if fp != metadata.get("summary", {}).get("fingerprint"):
        raise PCRInputError(f"{path}: arrays do not match the fingerprint in metadata.json")
    return Dataset(str(path), arrays, metadata)
