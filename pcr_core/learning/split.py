"""Seeded train / validation / test split (paper: 70 / 15 / 15)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pcr_core.errors import PCRInputError

PAPER_FRACTIONS = (0.70, 0.15, 0.15)


@dataclass(frozen=True)
class Split:
    train: np.ndarray  # indices into the dataset rows used (int64, sorted)
    val: np.ndarray
    test: np.ndarray

    def sizes(self) -> dict:
        return {"train": int(self.train.size), "val": int(self.val.size), "test": int(self.test.size)}


def split_indices(n: int, seed: int, fractions=PAPER_FRACTIONS) -> Split:
    """Shuffle ``range(n)`` with ``numpy.random.default_rng(seed)`` and cut it by ``fractions``.

    Sizes: ``n_train = round(f_train n)``, ``n_val = round(f_val n)``, test = the rest; each subset
    has at least one sample. Indices within each subset are sorted (stable row order). The same
    ``(n, seed, fractions)`` always gives the same split.
    """
    fr = np.asarray(fractions, dtype=float)
    if fr.shape != (3,) or np.any(fr <= 0) or not np.all(np.isfinite(fr)) or abs(fr.sum() - 1) > 1e-9:
        raise PCRInputError(f"split fractions must be three positive numbers summing to 1, got {fractions}")
    n = int(n)
    if n < 3:
        raise PCRInputError(f"need at least 3 samples to split into train/val/test, got {n}")
    n_train = max(1, int(round(fr[0] * n)))
    n_val = max(1, int(round(fr[1] * n)))
    if n_train + n_val >= n:
        n_train = n - n_val - 1
    perm = np.random.default_rng(int(seed)).permutation(n)
    return Split(
        np.sort(perm[:n_train]).astype(np.int64),
        np.sort(perm[n_train : n_train + n_val]).astype(np.int64),
        np.sort(perm[n_train + n_val :]).astype(np.int64),
    )


def parse_fractions(text: str) -> tuple:
    try:
        vals = tuple(float(v) for v in str(text).split(","))
    except ValueError:
        raise PCRInputError(f"--split must be three comma-separated fractions, got {text!r}") from None
    split_indices(10, 0, vals)  # validates
    return vals
