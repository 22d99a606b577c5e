"""On-disk format of an inverse model: one self-contained ``.npz`` (numpy only, no pickle).

Entries: ``W0..Wk`` (out, in) and ``b0..bk`` float64 layer parameters, ``workspace_normals`` (F, 3),
``workspace_offsets`` (F,), and ``metadata``: the UTF-8 JSON record (uint8 array) with
architecture, normalisation, tension bounds, robot config + fingerprint, dataset fingerprint,
split, training history, metrics, and ``arrays_sha256`` (checksum of every other entry).

Loading checks the zip structure, the JSON, the checksum, and the layer shapes against the
architecture; any failure is a ``PCRInputError`` naming the file. A ``model.json`` copy of the
metadata may sit beside the file for humans; it is not needed to load.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from pcr_core.errors import PCRInputError
from pcr_core.io import arrays_fingerprint, read_npz, write_json, write_npz
from pcr_core.learning.architecture import Architecture

MODEL_FORMAT = "pcr_inverse_model"
MODEL_FORMAT_VERSION = 1
MODEL_FILENAME = "model.npz"


def resolve_model_path(path) -> Path:
    """A model path may be the ``.npz`` itself or a directory holding ``model.npz`` (a folder named
    ``*.npz`` is taken for the file, and refused as one when read)."""
    p = Path(path)
    if p.is_dir() and p.suffix != ".npz":
        p = p / MODEL_FILENAME
    return p


def save_model_file(
    path, weights, biases, workspace_arrays: dict, metadata: dict, write_sidecar: bool = True
) -> Path:
    """Write the model (atomically). ``path``: ``.npz`` file or directory. Returns the file path."""
    p = Path(path)
    if p.suffix != ".npz":
        p.mkdir(parents=True, exist_ok=True)
        p = p / MODEL_FILENAME
    else:
        p.parent.mkdir(parents=True, exist_ok=True)
    arrays = {}
    for i, (w, b) in enumerate(zip(weights, biases)):
        arrays[f"W{i}"] = np.asarray(w, dtype=np.float64)
        arrays[f"b{i}"] = np.asarray(b, dtype=np.float64)
    for k, v in workspace_arrays.items():
        arrays[k] = np.asarray(v, dtype=np.float64)
    meta = dict(metadata)
    meta["format"] = MODEL_FORMAT
    meta["format_version"] = MODEL_FORMAT_VERSION
    meta["arrays_sha256"] = arrays_fingerprint(arrays)
    blob = json.dumps(meta, sort_keys=True).encode("utf-8")
    arrays["metadata"] = np.frombuffer(blob, dtype=np.uint8)
    write_npz(p, arrays)
    if write_sidecar:
        write_json(p.with_suffix(".json"), meta)
    return p


def load_model_file(path) -> tuple:
    """-> (weights, biases, arrays, metadata). Raises PCRInputError for anything unusable."""
    p = resolve_model_path(path)
    if not p.exists():
        raise PCRInputError(f"model file {p} does not exist")
    arrays = read_npz(p)
    if "metadata" not in arrays:
        raise PCRInputError(f"{p}: not a pcr inverse model (no metadata entry)")
    try:
        meta = json.loads(arrays.pop("metadata").astype(np.uint8).tobytes().decode("utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise PCRInputError(f"{p}: corrupt model metadata ({exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != MODEL_FORMAT:
        raise PCRInputError(
            f"{p}: not a pcr inverse model (format "
            f"{meta.get('format') if isinstance(meta, dict) else None!r})"
        )
    if int(meta.get("format_version", -1)) > MODEL_FORMAT_VERSION:
        raise PCRInputError(
            f"{p}: model format version {meta.get('format_version')} is newer than this pcr_core "
            f"supports ({MODEL_FORMAT_VERSION})"
        )
    if arrays_fingerprint(arrays) != meta.get("arrays_sha256"):
        raise PCRInputError(f"{p}: checksum mismatch, the model file is corrupt")
    arch = Architecture.from_dict(meta.get("architecture", {}))
    sizes = arch.layer_sizes
    weights, biases = [], []
    for i in range(len(sizes) - 1):
        w = arrays.get(f"W{i}")
        b = arrays.get(f"b{i}")
        if w is None or b is None or w.shape != (sizes[i + 1], sizes[i]) or b.shape != (sizes[i + 1],):
            raise PCRInputError(f"{p}: layer {i} parameters missing or not shaped for {arch.describe()}")
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(b))):
            raise PCRInputError(f"{p}: layer {i} parameters are not finite")
        weights.append(w)
        biases.append(b)
    return weights, biases, arrays, meta
