"""File helpers shared by datasets, models and reports: deterministic atomic ``.npz`` and JSON,
checksums, and the code version recorded in every file we write.

Every reader turns a missing, unreadable or corrupt file into a ``PCRInputError`` naming it.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import zipfile
from pathlib import Path

import numpy as np

from pcr_core.errors import PCRInputError


def write_npz(path, arrays: dict) -> str:
    """Write ``arrays`` as an uncompressed ``.npz`` deterministically and atomically.

    Fixed zip timestamps and entry order make equal arrays give byte-identical files. Written to a
    temporary name then ``os.replace``d, so a kill never leaves a half file under ``path``.
    Returns the sha256 of the file.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
        for name, arr in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.external_attr = 0o644 << 16
            with zf.open(info, "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, np.ascontiguousarray(arr), allow_pickle=False)
    digest = file_sha256(tmp)
    os.replace(tmp, path)
    return digest


def read_npz(path, names=None) -> dict:
    """Read a ``.npz`` without pickles; any unreadable/corrupt/truncated file -> PCRInputError."""
    path = Path(path)
    _check_readable(path, ".npz file")
    if not zipfile.is_zipfile(path):  # numpy would suggest allow_pickle=True
        raise PCRInputError(f"{path}: not a .npz file (no zip archive)")
    try:
        with np.load(path, allow_pickle=False) as data:
            keys = list(data.files) if names is None else list(names)
            missing = [k for k in keys if k not in data.files]
            if missing:
                raise PCRInputError(f"{path}: missing arrays {missing}")
            return {k: np.asarray(data[k]) for k in keys}
    except PCRInputError:
        raise
    except FileNotFoundError:
        raise PCRInputError(f"{path}: no such file") from None
    except ValueError as exc:
        if "allow_pickle" in str(exc):
            raise PCRInputError(f"{path}: holds pickled objects, which are never loaded") from None
        raise PCRInputError(f"{path}: corrupt or truncated .npz file ({exc})") from None
    except (OSError, EOFError, zipfile.BadZipFile, KeyError) as exc:
        raise PCRInputError(f"{path}: corrupt or truncated .npz file ({type(exc).__name__}: {exc})") from None


def _check_readable(path: Path, what: str) -> None:
    """PCRInputError naming ``path`` unless it is a file we can open for reading (before any
    parser gets to misreport a permission or a folder as a corrupt file)."""
    try:
        with open(path, "rb") as fh:
            fh.read(1)
    except FileNotFoundError:
        raise PCRInputError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise PCRInputError(f"{path}: a folder, not a {what}") from None
    except OSError as exc:
        raise PCRInputError(f"{path}: cannot read the {what} ({exc.strerror or exc})") from None


def write_json(path, obj) -> None:
    """Atomic JSON write (sorted keys, indented)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(obj, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)


def read_json(path) -> dict:
    path = Path(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise PCRInputError(f"{path}: no such file") from None
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise PCRInputError(f"{path}: unreadable JSON ({exc})") from None


def read_mapping_file(path, what: str):
    """Parsed content of a YAML (.yaml/.yml) or JSON file (None if empty). Unreadable file:
    ``PCRInputError("cannot read {what} {path}: ...")``; parse error: ``"{what} {path} is not valid:
    ..."``."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise PCRInputError(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise PCRInputError(
            f"{what} {path} is not valid: not a YAML/JSON text file (binary content)"
        ) from None
    try:
        if path.suffix.lower() in (".yaml", ".yml"):
            import yaml

            return yaml.safe_load(text)
        return json.loads(text)
    except Exception as exc:  # parse errors of either format
        raise PCRInputError(f"{what} {path} is not valid: {exc}") from exc


def file_sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def arrays_fingerprint(arrays: dict, names=None) -> str:
    """sha256 over name, dtype, shape and bytes of each array, in the order ``names`` (default: sorted
    names). Independent of how the arrays were chunked or stored."""
    h = hashlib.sha256()
    for name in sorted(arrays) if names is None else names:
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def code_version() -> dict:
    """Package version and, when run from a git checkout, the commit (+ dirty flag)."""
    from pcr_core import __version__

    out = {"package": __version__, "git_commit": None, "git_dirty": None}
    root = Path(__file__).resolve().parent.parent
    if (root / ".git").exists():
        try:
            commit = subprocess.run(
                ["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5
            )
            if commit.returncode == 0:
                out["git_commit"] = commit.stdout.strip()
                dirty = subprocess.run(
                    ["git", "-C", str(root), "status", "--porcelain", "--", "pcr_core"],
                    capture_output=True,
                    text=True,
                    timeout=5,
                )
                out["git_dirty"] = bool(dirty.stdout.strip()) if dirty.returncode == 0 else None
        except (OSError, subprocess.SubprocessError):
            pass
    return out
