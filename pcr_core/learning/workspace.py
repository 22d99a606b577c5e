"""The training domain: where the inverse model has seen data (the ANN's inputs).

A target is *inside* when it lies in the convex hull of the training-split platform positions,
grown by ``margin`` (m): every hull facet satisfies ``n . p + d <= margin`` (unit outward normals).
Same convention as the physics' :class:`pcr_core.workspace.ReachableWorkspace`: ``signed_distance``
is < 0 inside the hull, and a margin m accepts points whose signed distance is <= m.
The axis-aligned bounding box is kept too (reported, and a fast pre-check). The hull is the
cheapest honest test (one (F, 3) matrix-vector product); it may include a little volume that the
robot cannot reach if the true workspace is not convex, so "inside" means "not extrapolating",
not "reachable" (the physics inverse answers reachability).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pcr_core.errors import PCRInputError

#: Default tolerance around the hull, m.
DEFAULT_MARGIN_M = 5e-4


@dataclass(frozen=True)
class TrainingDomain:
    """Bounding box and convex hull (with its margin) of the training positions, m, base frame."""

    lo: np.ndarray  # (3,) m, bounding box of the training positions
    hi: np.ndarray  # (3,) m
    normals: np.ndarray  # (F, 3) unit outward facet normals
    offsets: np.ndarray  # (F,) m; inside iff normals @ p + offsets <= margin
    margin: float = DEFAULT_MARGIN_M

    def __post_init__(self):
        lo = np.asarray(self.lo, float).reshape(3)
        hi = np.asarray(self.hi, float).reshape(3)
        nrm = np.asarray(self.normals, float).reshape(-1, 3)
        off = np.asarray(self.offsets, float).reshape(-1)
        if nrm.shape[0] != off.shape[0] or nrm.shape[0] < 4:
            raise PCRInputError("workspace hull needs >= 4 facets with one offset each")
        for a in (lo, hi, nrm, off):
            if not np.all(np.isfinite(a)):
                raise PCRInputError("workspace record contains non-finite values")
        if not (np.isfinite(self.margin) and self.margin >= 0):
            raise PCRInputError("workspace margin must be finite and >= 0")
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)
        object.__setattr__(self, "normals", np.ascontiguousarray(nrm))
        object.__setattr__(self, "offsets", off - float(self.margin))  # fold the margin in
        object.__setattr__(self, "margin", float(self.margin))

    @classmethod
    def fit(cls, positions: np.ndarray, margin: float = DEFAULT_MARGIN_M) -> "TrainingDomain":
        from scipy.spatial import ConvexHull, QhullError

        p = np.asarray(positions, float)
        if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 4:
            raise PCRInputError(f"need >= 4 positions (N, 3) to fit a workspace, got {p.shape}")
        try:
            hull = ConvexHull(p)
        except QhullError as exc:
            raise PCRInputError(f"training positions are degenerate (no 3-D hull): {exc}") from None
        eq = hull.equations  # (F, 4), unit normals, inside: n.p + d <= 0
        return cls(p.min(axis=0), p.max(axis=0), eq[:, :3], eq[:, 3], margin)

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Max over facets of ``n . p + d`` (m): < 0 inside the hull (margin not included).
        (3,) or (N, 3) -> (N,)."""
        return self._beyond_margin(points) + self.margin

    def _beyond_margin(self, points) -> np.ndarray:
        """Max over facets of ``n . p + d - margin`` (m), as the inference kernels compute it."""
        p = np.asarray(points, float).reshape(-1, 3)
        return (p @ self.normals.T + self.offsets).max(axis=1)

    def contains(self, points: np.ndarray, *, margin: float | None = None) -> np.ndarray:
        """Inside the hull grown by ``margin`` (m; default: the domain's own margin)?
        (3,) -> bool; (N, 3) -> (N,) bool."""
        p = np.asarray(points, float)
        if margin is None:
            inside = self._beyond_margin(p) <= 0.0
        else:
            inside = self.signed_distance(p) <= float(margin)
        return bool(inside[0]) if p.ndim == 1 else inside

    def to_dict(self) -> dict:
        return {
            "lo": self.lo.tolist(),
            "hi": self.hi.tolist(),
            "margin_m": self.margin,
            "n_facets": int(self.normals.shape[0]),
        }

    def arrays(self) -> dict:
        """Arrays stored in the model file (offsets without the margin)."""
        return {"workspace_normals": self.normals, "workspace_offsets": self.offsets + self.margin}

    @classmethod
    def from_record(cls, d: dict, arrays: dict) -> "TrainingDomain":
        try:
            return cls(
                d["lo"],
                d["hi"],
                arrays["workspace_normals"],
                arrays["workspace_offsets"],
                float(d.get("margin_m", DEFAULT_MARGIN_M)),
            )
        except (KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, PCRInputError):
                raise
            raise PCRInputError(f"invalid workspace record: {exc}") from None
