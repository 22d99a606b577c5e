"""``InverseModel``: platform target (x, y, z) in m, base frame -> the robot's tendon tensions in N
(nine for the paper robot; the output size and the robot are recorded in the model file).

Runtime inference needs no torch: the stored weights, with the input and output normalisation
folded into the first and last layers, run in one compiled numba call for a single target
(``kernels``; a few microseconds) and in blocked numpy BLAS for batches. Behaviour, by design:

- ``predict((3,))`` -> (M,), ``predict((N, 3))`` -> (N, M); M tensions in the robot's tension order
  (the paper robot: [leg0 t0, leg0 t1, leg0 t2, leg1 t0, ..., leg2 t2]).
- The model file records its robot (``metadata["robot"]``: fingerprint, configuration and, for a robot
  file, the file's name, checksum and text); ``check_robot`` refuses any other robot.
- Outputs are clipped to the model's tension bounds (the robot's ``tension_bounds``), so a
  prediction is always a valid command.
- NaN/inf, wrong shape or non-numeric targets raise ``PCRInputError``.
- Targets outside the training domain (convex hull of the training positions + a 0.5 mm margin,
  ``InverseModel.domain``, :class:`~pcr_core.learning.workspace.TrainingDomain`) are *not* silently
  extrapolated: by default ``predict`` raises
  ``OutsideWorkspaceError`` (a ``PCRInputError``). With ``outside="allow"`` it predicts anyway and
  ``return_info=True`` reports the flag per target; ``in_workspace(target)`` tests without predicting.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.special import expit

from pcr_core.errors import PCRInputError
from pcr_core.learning.architecture import Architecture, forward_numpy
from pcr_core.learning.kernels import hull_distances, pack, predict_one
from pcr_core.learning.model_file import load_model_file, resolve_model_path
from pcr_core.learning.normalization import Normalization
from pcr_core.learning.workspace import TrainingDomain


class OutsideWorkspaceError(PCRInputError):
    """The target lies outside the training workspace; the ANN would extrapolate."""


class ModelMismatchError(PCRInputError):
    """The model was trained for a different robot (fingerprint differs)."""


def _relu_(h):
    return np.maximum(h, 0.0, out=h)


def _sigmoid_(h):
    return expit(h, out=h)


def _tanh_(h):
    return np.tanh(h, out=h)


def _identity_(h):
    return h


_INPLACE = {"relu": _relu_, "sigmoid": _sigmoid_, "tanh": _tanh_, "identity": _identity_}


_NDARRAY = np.ndarray
_SHAPE3 = (3,)
_F64 = np.dtype(np.float64)
_empty = np.empty

#: Rows per block in batch inference: the hidden activations stay in cache, and the GEMMs stay
#: below OpenBLAS's multithreading threshold, so a batch runs on the calling thread (on a loaded
#: 2-core machine, threaded small GEMMs spend more CPU time for the same work).
_BLOCK = 256


def default_model_path() -> Path:
    """The shipped default model: ``pcr_core/models/default/model.npz``."""
    from pcr_core.models import default_model_path as _p

    return _p()


class InverseModel:
    """Trained inverse statics ANN (see module docstring). Build with ``InverseModel.load``."""

    def __init__(
        self,
        weights,
        biases,
        architecture: Architecture,
        input_norm: Normalization,
        output_norm: Normalization,
        tension_lo,
        tension_hi,
        domain: TrainingDomain,
        metadata: dict | None = None,
        path=None,
    ):
        self.architecture = architecture
        self.input_norm = input_norm
        self.output_norm = output_norm
        self.tension_lo = np.asarray(tension_lo, float).copy()
        self.tension_hi = np.asarray(tension_hi, float).copy()
        #: the training domain: where the model has seen data (targets outside it are extrapolation)
        self.domain = domain
        self.metadata = dict(metadata or {})
        self.path = None if path is None else str(path)
        self.weights = [np.asarray(w, float) for w in weights]
        self.biases = [np.asarray(b, float) for b in biases]
        if architecture.n_inputs != 3:
            raise PCRInputError(
                f"an inverse model maps (x, y, z) targets: 3 inputs, not {architecture.n_inputs}"
            )
        if (
            self.tension_lo.shape != (architecture.n_outputs,)
            or self.tension_hi.shape != self.tension_lo.shape
        ):
            raise PCRInputError("tension bounds must have one entry per output")
        # Fold z_in = (x - o_in) / s_in into layer 0 and y = z_out * s_out + o_out into the last layer.
        ws = [w.copy() for w in self.weights]
        bs = [b.copy() for b in self.biases]
        ws[0] = ws[0] / input_norm.scale[None, :]
        bs[0] = bs[0] - ws[0] @ input_norm.offset
        bs[-1] = bs[-1] * output_norm.scale + output_norm.offset
        ws[-1] = ws[-1] * output_norm.scale[:, None]
        self._wt = [np.ascontiguousarray(w.T) for w in ws]  # (in, out): batch X @ W^T
        self._b = bs
        self._acts = [_INPLACE[a] for a in architecture.layer_activations]
        self._ws_n = domain.normals
        self._ws_d = domain.offsets
        # single-query path: one compiled call (hull test + forward + clip), see ``kernels``
        self._kp, self._kmeta = pack(
            ws, bs, architecture.layer_activations, self._ws_n, self._ws_d, self.tension_lo, self.tension_hi
        )
        self._n_out = architecture.n_outputs
        centre = np.ascontiguousarray(0.5 * (domain.lo + domain.hi))
        # compile / load the cached kernels now, not on the first query
        predict_one(centre, self._kp, self._kmeta, np.empty(self._n_out))
        hull_distances(np.ascontiguousarray(centre[:, None]), self._ws_n, self._ws_d, np.empty(1))

    # ------------------------------------------------------------------------------ construction
    @classmethod
    def load(cls, path=None, robot=None) -> "InverseModel":
        """Load a model file (``.npz`` or its directory); ``None`` = the shipped default.

        With ``robot``, its ``fingerprint()`` must equal the model's, else ``ModelMismatchError``.
        """
        p = resolve_model_path(default_model_path() if path is None else path)
        weights, biases, arrays, meta = load_model_file(p)
        try:
            arch = Architecture.from_dict(meta["architecture"])
            in_norm = Normalization.from_dict(meta["input_normalization"])
            out_norm = Normalization.from_dict(meta["output_normalization"])
            lo = np.asarray(meta["tension_bounds"]["lo"], float)
            hi = np.asarray(meta["tension_bounds"]["hi"], float)
            ws = TrainingDomain.from_record(meta["workspace"], arrays)
        except (KeyError, TypeError) as exc:
            raise PCRInputError(f"{p}: incomplete model metadata ({exc})") from None
        if in_norm.dim != arch.n_inputs or out_norm.dim != arch.n_outputs:
            raise PCRInputError(f"{p}: normalisation dimensions do not match {arch.describe()}")
        model = cls(weights, biases, arch, in_norm, out_norm, lo, hi, ws, meta, p)
        if robot is not None:
            model.check_robot(robot)
        return model

    # ---------------------------------------------------------------------------------- metadata
    @property
    def robot_fingerprint(self) -> str | None:
        return self.metadata.get("robot", {}).get("fingerprint")

    @property
    def tension_bounds(self):
        return self.tension_lo.copy(), self.tension_hi.copy()

    def robot_summary(self) -> str:
        """The model's robot in a few words: name, tensions, fingerprint (and its file, if recorded)."""
        rec = self.metadata.get("robot", {})
        name = rec.get("config", {}).get("name", "?")
        src = rec.get("source", {}).get("file_name")
        return (
            f"robot {name!r}{f' ({src})' if src else ''}, {self.architecture.n_outputs} tensions, "
            f"fingerprint {str(self.robot_fingerprint)[:12]}"
        )

    def check_robot(self, robot) -> None:
        """Raise ``ModelMismatchError`` (one line: which robot the model is for, which one is in use and
        how to train a model for it) unless ``robot`` is the robot this model was trained for."""
        fp = robot.fingerprint()
        if fp != self.robot_fingerprint:
            raise ModelMismatchError(
                f"inverse model {self.path or ''} was trained for {self.robot_summary()}, but the robot in "
                f"use is {robot.config.name!r}, {robot.n_tensions} tensions, fingerprint {fp[:12]}: train "
                "a model for it (pcr generate --robot FILE --out DIR, then pcr train DIR)"
            )
        lo, hi = (np.asarray(b, float) for b in robot.tension_bounds)
        if not (np.array_equal(lo, self.tension_lo) and np.array_equal(hi, self.tension_hi)):
            raise ModelMismatchError("model tension bounds differ from the robot's tension_bounds")

    def make_robot(self):
        """The ``ParallelRobot`` the model was trained for (rebuilt from the stored config)."""
        from pcr_core import ParallelRobot, RobotConfig

        rec = self.metadata.get("robot", {})
        if "config" not in rec:
            raise PCRInputError("model metadata has no robot config")
        robot = ParallelRobot(RobotConfig.from_dict(rec["config"]))
        self.check_robot(robot)
        return robot

    # --------------------------------------------------------------------------------- inference
    def _as_array(self, target) -> np.ndarray:
        if type(target) is np.ndarray and target.dtype.kind in "iuf":
            return target
        try:
            x = np.asarray(target, dtype=np.float64)
        except (TypeError, ValueError):
            raise PCRInputError(f"target must be numeric (x, y, z) in m, got {target!r}") from None
        return x

    def _validate(self, target) -> np.ndarray:
        x = self._as_array(target)
        if x.shape != (3,) and (x.ndim != 2 or x.shape[1] != 3):
            raise PCRInputError(f"target must have shape (3,) or (N, 3), got {x.shape}")
        if x.ndim == 1:
            if not np.all(np.isfinite(x)):
                raise PCRInputError(f"target contains NaN or inf: {x.tolist()}")
        elif not np.all(np.isfinite(x)):
            bad = int(np.flatnonzero(~np.all(np.isfinite(x), axis=1))[0])
            raise PCRInputError(f"target row {bad} contains NaN or inf: {x[bad].tolist()}")
        return x.astype(np.float64, copy=False)

    def in_workspace(self, target) -> bool | np.ndarray:
        """Inside the training workspace? (3,) -> bool, (N, 3) -> (N,) bool."""
        x = self._validate(target)
        if x.ndim == 1:
            return bool(self.domain.contains(x))
        return self._distance_many(x) <= 0.0

    def predict(self, target, return_info: bool = False, outside: str = "raise"):
        """Tensions (N) for target(s) in m. See the module docstring for shapes and policies.

        ``outside``: ``"raise"`` (default) or ``"allow"``. ``return_info=True`` returns
        ``(tensions, info)`` with ``info["in_workspace"]`` (bool or (N,) bool) and
        ``info["clipped"]`` (whether any output of a target was clipped to the bounds).
        The single-target call with default arguments is one compiled call (``kernels``, numba);
        batches use numpy BLAS in row blocks. Thread-safe.
        """
        if (
            type(target) is _NDARRAY
            and target.shape == _SHAPE3
            and target.dtype is _F64
            and return_info is False
            and outside == "raise"
        ):
            out = _empty(self._n_out)  # fast path: one compiled call
            try:
                d = predict_one(target, self._kp, self._kmeta, out)
            except TypeError:  # non-contiguous or read-only view: copy, see _predict_one
                return self._predict_one(target)
            if not d <= 0.0:  # outside, or NaN/inf in the target
                self._outside(self._validate(target), float(d))
            return out
        x = self._as_array(target)
        if x.shape == (3,) and not return_info and outside == "raise":
            return self._predict_one(x)
        if outside not in ("raise", "allow"):
            raise PCRInputError(f"outside must be 'raise' or 'allow', got {outside!r}")
        x = self._validate(x)
        single = x.ndim == 1
        x2 = np.ascontiguousarray(x.reshape(-1, 3))
        y, dist, clipped = self._predict_many(x2, need_clipped=return_info)
        inside = dist <= 0.0
        if outside == "raise" and not inside.all():
            bad = int(np.flatnonzero(~inside)[0])
            self._outside(x2[bad], dist[bad], n_bad=int((~inside).sum()), row=None if single else bad)
        if single:
            y, inside, clipped = y[0], bool(inside[0]), None if clipped is None else bool(clipped[0])
        if not return_info:
            return y
        return y, {"in_workspace": inside, "clipped": clipped}

    def _predict_one(self, x: np.ndarray) -> np.ndarray:
        if x.dtype != np.float64 or not x.flags.c_contiguous or not x.flags.writeable:
            x = np.array(x, dtype=np.float64, order="C")  # a fresh, writable, contiguous copy
        out = np.empty(self._n_out)
        d = predict_one(x, self._kp, self._kmeta, out)
        if not d <= 0.0:  # outside, or NaN/inf in the target
            self._outside(self._validate(x), float(d))
        return out

    def _distance_many(self, x2: np.ndarray) -> np.ndarray:
        out = np.empty(x2.shape[0])
        hull_distances(np.ascontiguousarray(np.asarray(x2, dtype=np.float64).T), self._ws_n, self._ws_d, out)
        return out

    def _predict_many(self, x2: np.ndarray, need_clipped: bool = False):
        """Clipped outputs (N, n_tensions), hull distances (N,) and (optionally) per-row clipped flags.

        Processed in row blocks so that the hidden activations stay in cache.
        """
        n = x2.shape[0]
        y = np.empty((n, self._n_out))
        dist = np.empty(n)
        clipped = np.zeros(n, dtype=bool) if need_clipped else None
        lo, hi = self.tension_lo, self.tension_hi
        for s in range(0, n, _BLOCK):
            blk = x2[s : s + _BLOCK]
            hull_distances(np.ascontiguousarray(blk.T), self._ws_n, self._ws_d, dist[s : s + _BLOCK])
            h = blk
            for wt, b, act in zip(self._wt, self._b, self._acts):
                h = h @ wt
                h += b
                act(h)
            if need_clipped:
                clipped[s : s + _BLOCK] = ((h < lo) | (h > hi)).any(axis=1)
            out = y[s : s + _BLOCK]
            np.maximum(h, lo, out=out)
            np.minimum(out, hi, out=out)
        return y, dist, clipped

    def _outside(self, x, dist, n_bad=1, row=None):
        where = "" if row is None else f"{n_bad} target(s) outside, first at row {row}: "
        raise OutsideWorkspaceError(
            f"{where}target ({x[0]:.6g}, {x[1]:.6g}, {x[2]:.6g}) m is outside the training workspace "
            f"(by {dist * 1e3:.3g} mm beyond the hull + {self.domain.margin * 1e3:g} mm margin; box "
            f"lo {np.round(self.domain.lo, 4).tolist()} hi {np.round(self.domain.hi, 4).tolist()} m); "
            "the ANN would extrapolate"
        )

    def predict_reference(self, target) -> np.ndarray:
        """Unfolded reference path (normalise -> forward -> denormalise -> clip); for tests."""
        x = np.atleast_2d(self._validate(target))
        z = forward_numpy(
            self.weights, self.biases, self.architecture.layer_activations, self.input_norm.normalize(x)
        )
        y = np.clip(self.output_norm.denormalize(z), self.tension_lo, self.tension_hi)
        return y[0] if np.ndim(target) == 1 else y

    def __repr__(self):
        return (
            f"InverseModel({self.architecture.describe()}, robot {str(self.robot_fingerprint)[:12]}, "
            f"path={self.path!r})"
        )
