"""Per-feature affine normalisation, stored with the model.

``z = (x - offset) / scale``. Fitted on the training split only (mean and standard deviation per
column); a column with (near) zero spread keeps ``scale = 1`` so it is never divided by ~0.
Inputs are positions in m (base frame), outputs tensions in N.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pcr_core.errors import PCRInputError


@dataclass(frozen=True)
class Normalization:
    offset: np.ndarray  # (d,) same unit as the data
    scale: np.ndarray  # (d,) same unit as the data, > 0

    def __post_init__(self):
        off = np.asarray(self.offset, dtype=np.float64).reshape(-1)
        sc = np.asarray(self.scale, dtype=np.float64).reshape(-1)
        if off.shape != sc.shape:
            raise PCRInputError(f"normalisation offset {off.shape} and scale {sc.shape} differ")
        if not (np.all(np.isfinite(off)) and np.all(np.isfinite(sc)) and np.all(sc > 0)):
            raise PCRInputError("normalisation offset/scale must be finite with scale > 0")
        object.__setattr__(self, "offset", off)
        object.__setattr__(self, "scale", sc)

    @classmethod
    def fit(cls, data: np.ndarray, min_scale: float = 1e-12) -> "Normalization":
        data = np.asarray(data, dtype=np.float64)
        if data.ndim != 2 or data.shape[0] < 1:
            raise PCRInputError(f"cannot fit a normalisation to data of shape {data.shape}")
        offset = data.mean(axis=0)
        scale = data.std(axis=0)
        scale = np.where(scale > min_scale, scale, 1.0)
        return cls(offset, scale)

    @property
    def dim(self) -> int:
        return int(self.offset.shape[0])

    def normalize(self, x: np.ndarray) -> np.ndarray:
        return (np.asarray(x, dtype=np.float64) - self.offset) / self.scale

    def denormalize(self, z: np.ndarray) -> np.ndarray:
        return np.asarray(z, dtype=np.float64) * self.scale + self.offset

    def to_dict(self) -> dict:
        return {"offset": self.offset.tolist(), "scale": self.scale.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "Normalization":
        try:
            return cls(np.asarray(d["offset"], float), np.asarray(d["scale"], float))
        except (KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, PCRInputError):
                raise
            raise PCRInputError(f"invalid normalisation record: {exc}") from None
