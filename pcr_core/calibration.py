"""Model identification from recordings: fit robot-file parameters to measured platform poses.

The fit (:func:`fit`) minimises, with ``scipy.optimize.least_squares`` (trust-region reflective,
bounds, a robust loss), the measured minus model pose of every settled sample of the recordings:

- position rows: model - measured platform position, in mm (base frame);
- orientation rows (when the recordings carry quaternions): log(R_model R_measured^T) (rad, world
  frame) times ``rotation_length`` (m, default the mean platform radius), in mm: a rotation counts as
  the displacement it gives at that radius.

Parameters are fitted in scaled units u = (p - p_start) / scale (:mod:`pcr_core.calibration_params`:
its resolution, e.g. 0.05 N for a bias, 1 % of the start for E), with the exact Jacobian of
:mod:`pcr_core.calibration_sensitivity`. The first pass uses the linear loss; the robust pass then
down-weights outliers (``loss``; its scale ``f_scale`` (default 3) times the residuals' MAD scale).

What the data can tell (:func:`identifiability`): the singular values of the scaled sensitivity
matrix J (rows mm, columns per resolution of each parameter). A direction v is weak when its singular
value is below ``rcond`` x the largest (the pose does not change along v) or when the standard error
along it, sigma / s_k (sigma: the residual scale, mm; the MAD scale with a robust loss), exceeds one
resolution; checked at the start and at the solution. The parameters move along every direction
but the exact null ones (so the determined ones do not absorb what the weak ones explain). A
parameter whose standard error (weak directions included) exceeds its resolution is not
identifiable: no value, listed in ``not_identifiable``, with the weak directions it takes part in
(what is determined is the combination orthogonal to them). Standard errors and correlations:
sigma^2 (J^T J)^-1.

Validation: each recording's last ``holdout`` fraction (by time) is not fitted; the RMS of the 3D
position error there (mm) before (starting robot) and after (fitted robot).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from pcr_core.calibration_data import load_recording, merge_dropped
from pcr_core.calibration_params import Parameter, apply, values_of
from pcr_core.calibration_sensitivity import PoseModel, left_jacobian_inverse, rotation_error
from pcr_core.errors import PCRInputError

MM = 1e-3  # m per residual unit
LOSSES = ("linear", "huber", "soft_l1", "cauchy", "arctan")


# ---------------------------------------------------------------------- data
@dataclass
class Samples:
    """Settled samples of one or more recordings (tensions N, position m, quaternion xyzw or None),
    ``recording`` (n,) the file index of each, ``dropped`` {reason: count}."""

    stamp: np.ndarray
    tensions: np.ndarray
    position: np.ndarray
    quaternion: np.ndarray | None
    recording: np.ndarray
    dropped: dict = field(default_factory=dict)

    def __len__(self):
        return len(self.stamp)

    def subset(self, idx) -> "Samples":
        q = None if self.quaternion is None else self.quaternion[idx]
        return Samples(
            self.stamp[idx],
            self.tensions[idx],
            self.position[idx],
            q,
            self.recording[idx],
            dict(self.dropped),
        )


def load_samples(paths, n_tensions: int) -> Samples:
    """The settled samples of every recording (:func:`pcr_core.calibration_data.load_recording`);
    orientation is used only if every recording has it."""
    if not paths:
        raise PCRInputError("give at least one recording (rosbag2 folder / .mcap, .csv or .npz)")
    recs = [load_recording(p, n_tensions) for p in paths]
    with_q = all(r["quaternion"] is not None for r in recs)
    return Samples(
        np.concatenate([r["stamp"] for r in recs]),
        np.concatenate([r["tensions"] for r in recs]),
        np.concatenate([r["position"] for r in recs]),
        np.concatenate([r["quaternion"] for r in recs]) if with_q else None,
        np.concatenate([np.full(len(r["stamp"]), i) for i, r in enumerate(recs)]),
        merge_dropped(recs),
    )


def split_by_time(samples: Samples, holdout: float):
    """(fit indices, held-out indices): the last ``holdout`` fraction of each recording by stamp."""
    if not 0.0 <= holdout < 1.0:
        raise PCRInputError(f"--holdout must be in [0, 1), got {holdout}")
    fit_idx, test_idx = [], []
    for r in np.unique(samples.recording):
        idx = np.flatnonzero(samples.recording == r)
        idx = idx[np.argsort(samples.stamp[idx], kind="stable")]
        k = int(round(len(idx) * (1.0 - holdout)))
        fit_idx.append(idx[:k])
        test_idx.append(idx[k:])
    return np.concatenate(fit_idx), np.concatenate(test_idx)


# ---------------------------------------------------------------------- residuals
class PoseResiduals:
    """Residual vector (mm) and its Jacobian in the scaled units of ``params`` for one sample set."""

    def __init__(self, config, params, samples: Samples, rotation_length: float, progress=False):
        from scipy.spatial.transform import Rotation

        self.params = list(params)
        self.model = PoseModel(config, self.params, samples.tensions, progress=progress)
        self.measured = samples.position
        self.R_meas = (
            None if samples.quaternion is None else Rotation.from_quat(samples.quaternion).as_matrix()
        )
        self.rotation_length = float(rotation_length)
        self.start = np.array(values_of(config, self.params))
        self.scale = np.array([p.scale for p in self.params])
        self._cache: dict = {}
        self.n_solves = 0
        #: row weights (1 / the rows' residual scale, mm): position, orientation
        self.w_pos, self.w_rot = 1.0, 1.0

    @property
    def rows_per_sample(self) -> int:
        """Residual rows per sample: 3 (position) or 6 (position, orientation)."""
        return 3 if self.R_meas is None else 6

    def values(self, u) -> np.ndarray:
        return self.start + self.scale * np.asarray(u, dtype=float)

    def _solved(self, u):
        key = np.asarray(u, dtype=float).tobytes()
        hit = self._cache.get(key)
        if hit is None:
            v = self.values(u)
            states, conv = self.model.solve(v)
            self.n_solves += 1
            hit = self._cache[key] = (v, states, conv)
            if len(self._cache) > 4:
                self._cache.pop(next(iter(self._cache)))
        return hit

    def parts(self, u):
        """(position error (n, 3) mm, rotation error (n, 3) rad or None, converged (n,))."""
        v, states, conv = self._solved(u)
        P, R = self.model.poses(v, states)
        e_rot = None if self.R_meas is None else rotation_error(R, self.R_meas)
        return (P - self.measured) / MM, e_rot, conv

    def __call__(self, u) -> np.ndarray:
        e_p, e_r, _ = self.parts(u)
        if e_r is None:
            return (e_p * self.w_pos).reshape(-1)
        return np.hstack([e_p * self.w_pos, e_r * (self.w_rot * self.rotation_length / MM)]).reshape(-1)

    def jac(self, u) -> np.ndarray:
        v, states, _ = self._solved(u)
        dp, dr = self.model.pose_sensitivity(v, states)
        Jp = dp * self.scale[None, None, :] * (self.w_pos / MM)
        if self.R_meas is None:
            return Jp.reshape(-1, len(self.params))
        P, R = self.model.poses(v, states)
        Jl = left_jacobian_inverse(rotation_error(R, self.R_meas))
        Jr = (
            np.einsum("nab,nbp->nap", Jl, dr)
            * self.scale[None, None, :]
            * (self.w_rot * self.rotation_length / MM)
        )
        return np.concatenate([Jp, Jr], axis=1).reshape(-1, len(self.params))


# ---------------------------------------------------------------------- identifiability
def identifiability(J: np.ndarray, sigma: float, names, rcond: float = 1e-6) -> dict:
    """What the scaled sensitivity matrix J (rows mm, columns per resolution of each parameter) and
    the residual scale ``sigma`` (mm) determine: its singular values; the weak directions (singular
    value <= rcond x the largest, or a standard error along them sigma / s_k above one resolution),
    each with the parameters taking part (|v_j| >= 0.05); the standard error of every parameter in
    resolutions (sigma^2 (J^T J)^+ with the exact null directions infinite); ``strong`` (P, r) the
    orthonormal basis of the determined directions."""
    P = J.shape[1]
    if P == 0:
        empty = np.zeros((0, 0))
        return {
            "singular_values": [],
            "weak_directions": [],
            "std": np.zeros(0),
            "strong": empty,
            "weak_basis": empty,
        }
    _, s, Vt = np.linalg.svd(J, full_matrices=False)
    V = Vt.T
    smax = float(s[0])
    null = s <= rcond * smax
    with np.errstate(divide="ignore"):
        std_dir = np.where(s > 0, sigma / np.where(s > 0, s, 1.0), np.inf)
    weak_mask = null | (std_dir > 1.0)
    weak = []
    for k in np.flatnonzero(weak_mask):
        v = V[:, k] * np.sign(V[np.argmax(np.abs(V[:, k])), k])
        weak.append(
            {
                "singular_value": float(s[k]),
                "relative": float(s[k] / smax) if smax > 0 else 0.0,
                "std_along_resolutions": float(std_dir[k]) if np.isfinite(std_dir[k]) else None,
                "exact": bool(null[k]),
                "direction": {names[j]: float(v[j]) for j in np.argsort(-np.abs(v)) if abs(v[j]) >= 0.05},
            }
        )
    var = (V[:, ~null] ** 2) @ (std_dir[~null] ** 2)
    var[np.any(np.abs(V[:, null]) >= 1e-3, axis=1)] = np.inf
    return {
        "singular_values": s.tolist(),
        "weak_directions": weak,
        "std": np.sqrt(var),
        "strong": V[:, ~weak_mask],
        "weak_basis": V[:, weak_mask],
    }


def describe_direction(d: dict, params_by_name: dict) -> str:
    """One line: what the data cannot determine along a weak direction, and what they can."""
    names = list(d["direction"])
    how = (
        "leave the poses unchanged"
        if d["exact"]
        else f"change the poses less than the data resolve (standard error {d['std_along_resolutions']:.3g} "
        "resolutions along it)"
    )
    if len(names) == 1:
        return f"{names[0]}: changes of it {how}"
    terms = " ".join(f"{c:+.3g} d{n}/{params_by_name[n].scale:g}" for n, c in d["direction"].items())
    if len(names) == 2:
        (a, ca), (b, cb) = d["direction"].items()
        sa, sb = params_by_name[a].scale, params_by_name[b].scale
        return (
            f"{a} and {b}: moving them together as {terms} would {how}; determined: only "
            f"{cb:+.3g} {a}/{sa:g} {-ca:+.3g} {b}/{sb:g}"
        )
    return (
        f"{', '.join(names)}: moving them together as {terms} would {how}; determined: only the "
        "combinations orthogonal to it"
    )


# ---------------------------------------------------------------------- the fit
@dataclass
class CalibrationResult:
    """Everything :func:`fit` found (values in parameter units; errors in mm)."""

    config: object  # the fitted RobotConfig (not identifiable parameters at their start)
    start_config: object
    params: list
    values: dict  # name -> value (None: not identifiable)
    std: dict  # name -> standard error (None: not identifiable)
    start_values: dict
    fitted_values: dict  # name -> the value written to the robot file
    not_identifiable: list
    weak_directions: list
    singular_values: list
    correlation: list
    fitted_names: list
    samples_used: int
    samples_dropped: int
    dropped: dict
    n_fit: int
    n_holdout: int
    fit_rms_mm: tuple  # (before, after)
    validation_mm: tuple  # (before, after) held-out RMS 3D position error; None without hold-out
    residuals: dict  # "fit"/"holdout" -> {"before": (n, 3) mm, "after": (n, 3) mm}
    residual_scale_mm: float  # position rows (mm)
    orientation_scale_mm: float | None  # orientation rows (mm at the rotation length)
    fit_time_s: float
    solves: int
    orientation: bool

    def summary(self) -> dict:
        """The JSON of ``pcr calibrate fit --json`` (the issue's fields)."""
        return {
            "parameters": {
                n: {"value": self.values[n], "std": self.std[n]} for n in (p.name for p in self.params)
            },
            "not_identifiable": list(self.not_identifiable),
            "samples": {"used": int(self.samples_used), "dropped": int(self.samples_dropped)},
            "validation": {
                "before_mm": None if self.validation_mm is None else self.validation_mm[0],
                "after_mm": None if self.validation_mm is None else self.validation_mm[1],
            },
            "fit_time_s": float(self.fit_time_s),
        }

    def report(self) -> dict:
        """The full report (the JSON file of ``--report``)."""
        by_name = {p.name: p for p in self.params}
        return {
            **self.summary(),
            "start": self.start_values,
            "units": {p.name: p.unit for p in self.params},
            "bounds": {p.name: list(p.bounds) for p in self.params},
            "scales": {p.name: p.scale for p in self.params},
            "identifiability": {
                "singular_values": self.singular_values,
                "weak_directions": [
                    {**d, "meaning": describe_direction(d, by_name)} for d in self.weak_directions
                ],
            },
            "correlation": {"names": self.fitted_names, "matrix": self.correlation},
            "dropped_by_reason": self.dropped,
            "split": {"fit": self.n_fit, "holdout": self.n_holdout},
            "fit_rms_mm": {"before": self.fit_rms_mm[0], "after": self.fit_rms_mm[1]},
            "residual_scale_mm": {
                "position": self.residual_scale_mm,
                "orientation": self.orientation_scale_mm,
            },
            "orientation_used": self.orientation,
            "statics_solves": self.solves,
        }


def _rms3(e):
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1)))) if len(e) else None


def fit(
    config,
    params: list[Parameter],
    samples: Samples,
    *,
    holdout: float = 0.2,
    loss: str = "huber",
    f_scale: float | None = None,
    rcond: float = 1e-6,
    rotation_length: float | None = None,
    max_nfev: int = 50,
    progress: bool = False,
) -> CalibrationResult:
    """Fit ``params`` of the starting robot ``config`` to ``samples`` (module docstring).

    The parameters move along every direction but the exact null ones (found at the start and again
    at each solution until it holds): along those the robot keeps its starting values. A parameter
    whose standard error exceeds its resolution, at the start or at the solution, is reported not
    identifiable (no value)."""
    if loss not in LOSSES:
        raise PCRInputError(f"--loss must be one of {list(LOSSES)}, got {loss!r}")
    t0 = time.perf_counter()
    if rotation_length is None:
        rotation_length = (
            float(np.mean([leg.platform_radius for leg in config.leg_specs()])) or config.leg_length
        )
    fit_idx, test_idx = split_by_time(samples, holdout)
    if len(fit_idx) < 2:
        raise PCRInputError(f"need at least 2 samples to fit, got {len(fit_idx)}")
    data_fit = samples.subset(fit_idx)
    res = PoseResiduals(config, params, data_fit, rotation_length, progress=progress)
    n_par = len(params)
    names = [p.name for p in params]
    u0 = np.zeros(n_par)
    # samples whose statics do not converge for the starting robot are dropped
    _, _, conv0 = res.parts(u0)
    dropped = dict(samples.dropped)
    if not conv0.all():
        keep = np.flatnonzero(conv0)
        dropped["model did not converge"] = dropped.get("model did not converge", 0) + int((~conv0).sum())
        data_fit = data_fit.subset(keep)
        res = PoseResiduals(config, params, data_fit, rotation_length, progress=progress)
    rows = len(res(u0))
    if rows <= n_par:
        raise PCRInputError(f"{rows} residual rows cannot determine {n_par} parameters: record more samples")
    lo = (np.array([p.bounds[0] for p in params]) - res.start) / res.scale
    hi = (np.array([p.bounds[1] for p in params]) - res.start) / res.scale
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(desc="calibrate", unit="solve", leave=False)
    # the exact null directions at the start are never moved along
    J0 = res.jac(u0)
    basis = identifiability(J0, 0.0, names, rcond)["strong"]
    u = u0.copy()
    sigma = 0.0
    scales = None
    for _round in range(n_par + 2):
        if basis.shape[1]:
            u = _solve(res, u, basis, lo, hi, loss, f_scale, max_nfev, bar)
        if scales is None:  # weigh each kind of row by its own residual scale, then fit again
            scales = _row_scales(res, u, basis.shape[1], loss)
            res.w_pos, res.w_rot = 1.0 / scales[0], 1.0 / (scales[1] or 1.0)
            if res.R_meas is not None and basis.shape[1]:
                continue
        J0 = res.jac(u0)
        sigma = _pooled_scale(res(u), res.rows_per_sample, basis.shape[1], loss)
        # reported: weak at the solution or at the start (a parameter the poses depend on only to
        # second order at the start, e.g. by symmetry, has two mirrored minima the solution cannot
        # tell); the fit leaves out only the exact null directions (the others it fits, so that the
        # determined parameters do not absorb what the weak ones would explain)
        J = res.jac(u)
        info = identifiability(J, sigma, names, rcond)
        info0 = identifiability(J0, sigma, names, rcond)
        weak = [V for V in (_weak_vectors(identifiability(M, 0.0, names, rcond)) for M in (J, J0)) if V.size]
        new = _complement(np.hstack(weak), n_par) if weak else np.eye(n_par)
        if new.shape[1] >= basis.shape[1]:
            break
        basis = new  # fewer determined directions: fit again in those
        u = basis @ (basis.T @ u)
    if bar is not None:
        bar.close()
    std0 = info0["std"]
    values = res.values(u)
    fitted = apply(config, params, values)
    std_res = info["std"]
    not_ident = [names[j] for j in range(n_par) if not (std_res[j] <= 1.0 and std0[j] <= 1.0)]
    std = {n: (None if n in not_ident else float(std_res[j] * res.scale[j])) for j, n in enumerate(names)}
    known = [j for j in range(n_par) if names[j] not in not_ident]
    corr = []
    if known:
        J = res.jac(u)[:, known]
        cov = np.linalg.pinv(J.T @ J)
        sd = np.sqrt(np.clip(np.diag(cov), 1e-300, None))
        corr = (cov / np.outer(sd, sd)).tolist()
    e_fit_before = res.parts(u0)[0]
    e_fit_after = res.parts(u)[0]
    residuals = {"fit": {"before": e_fit_before, "after": e_fit_after}}
    validation = None
    n_test = len(test_idx)
    if n_test:
        test = PoseResiduals(config, params, samples.subset(test_idx), rotation_length)
        before, _, c_b = test.parts(np.zeros(n_par))
        after, _, c_a = test.parts(u)
        ok = c_b & c_a
        if (~ok).any():
            dropped["held-out: model did not converge"] = int((~ok).sum())
        residuals["holdout"] = {"before": before[ok], "after": after[ok]}
        n_test = int(ok.sum())
        validation = (_rms3(before[ok]), _rms3(after[ok]))
    return CalibrationResult(
        config=fitted,
        start_config=config,
        params=list(params),
        values={n: (None if n in not_ident else float(values[j])) for j, n in enumerate(names)},
        std=std,
        start_values={n: float(v) for n, v in zip(names, res.start)},
        fitted_values={n: float(v) for n, v in zip(names, values)},
        not_identifiable=not_ident,
        weak_directions=_merge_weak(info["weak_directions"], info0["weak_directions"]),
        singular_values=info["singular_values"],
        correlation=corr,
        fitted_names=[names[j] for j in known],
        samples_used=len(data_fit) + n_test,
        samples_dropped=int(sum(dropped.values())),
        dropped=dropped,
        n_fit=len(data_fit),
        n_holdout=n_test,
        fit_rms_mm=(_rms3(e_fit_before), _rms3(e_fit_after)),
        validation_mm=validation,
        residuals=residuals,
        residual_scale_mm=scales[0],
        orientation_scale_mm=scales[1],
        fit_time_s=time.perf_counter() - t0,
        solves=res.n_solves,
        orientation=data_fit.quaternion is not None,
    )


def _row_scales(res: PoseResiduals, u, n_free: int, loss: str):
    """(position, orientation or None) residual scales in mm (orientation: at the rotation length),
    floored at 1 nm and at 1e-3 of the other (noise-free rows would get unbounded weight)."""
    e_p, e_r, _ = res.parts(u)
    n = e_p.size + (0 if e_r is None else e_r.size)
    share = n_free * e_p.size / n
    s_p = max(_residual_scale(e_p.reshape(-1), share, loss), 1e-6)
    if e_r is None:
        return s_p, None
    s_r = max(_residual_scale((e_r * res.rotation_length / MM).reshape(-1), n_free - share, loss), 1e-6)
    return max(s_p, 1e-3 * s_r), max(s_r, 1e-3 * s_p)


def _pooled_scale(e: np.ndarray, rows_per_sample: int, n_free: float, loss: str) -> float:
    """The scale of weighted residuals e (samples x [3 position, 3 orientation] rows): each kind's
    scale (:func:`_residual_scale`), combined as the root mean square over the rows (a median over
    both kinds at once would mix two distributions)."""
    E = e.reshape(-1, rows_per_sample)
    kinds = [E[:, :3]] + ([E[:, 3:]] if rows_per_sample > 3 else [])
    n = E.size
    sq = [_residual_scale(k.reshape(-1), n_free * k.size / n, loss) ** 2 * k.size for k in kinds]
    return float(np.sqrt(sum(sq) / n))


def _residual_scale(e: np.ndarray, n_free: float, loss: str) -> float:
    """sigma (mm): the RMS residual over the degrees of freedom; with a robust loss the MAD scale
    (1.4826 x the median absolute deviation), which outliers do not inflate."""
    if loss == "linear":
        return float(np.sqrt(np.sum(e**2) / max(len(e) - n_free, 1)))
    return float(1.4826 * np.median(np.abs(e - np.median(e))) * np.sqrt(len(e) / max(len(e) - n_free, 1)))


def _weak_vectors(info) -> np.ndarray:
    """The weak directions of an identifiability result as columns (P, k), parameter order."""
    return info["weak_basis"]


def _complement(W: np.ndarray, n: int) -> np.ndarray:
    """An orthonormal basis (n, r) of the directions orthogonal to the columns of W (n, k) (unit
    vectors; nearly parallel ones, within about 10 degrees, count once)."""
    u, s, _ = np.linalg.svd(W, full_matrices=True)
    rank = int(np.sum(s > 0.2))
    return u[:, rank:]


def _merge_weak(at_solution: list, at_start: list) -> list:
    """Weak directions at the solution, then those at the start not already among them."""
    out = list(at_solution)
    for d in at_start:
        if all(set(d["direction"]) != set(o["direction"]) for o in out):
            out.append({**d, "at": "start"})
    return out


def _solve(res: PoseResiduals, u, basis, lo, hi, loss, f_scale, max_nfev, bar):
    """least_squares for u = u_base + basis z (z over the determined directions): a linear-loss
    pass, then the robust pass. With every direction determined the box bounds hold exactly; in
    a subspace the parameters are clipped to them."""
    from scipy.optimize import least_squares

    full_space = basis.shape[1] == len(u) and np.allclose(basis @ basis.T, np.eye(len(u)))
    base = u - basis @ (basis.T @ u)
    if full_space:
        basis, base = np.eye(len(u)), np.zeros(len(u))
        bounds = (lo, hi)
    else:
        bounds = (-np.inf, np.inf)

    def full(z):
        return np.clip(base + basis @ z, lo, hi)

    def fun(z):
        if bar is not None:
            bar.update(1)
        return res(full(z))

    def jac(z):
        return res.jac(full(z)) @ basis

    z0 = basis.T @ u
    if full_space:
        z0 = np.clip(z0, lo, hi)
    opts = dict(
        jac=jac,
        bounds=bounds,
        method="trf",
        x_scale=1.0,
        max_nfev=max_nfev,
        ftol=1e-12,
        xtol=1e-12,
        gtol=1e-12,
    )
    out = least_squares(fun, z0, **opts)
    z = out.x
    if loss != "linear":
        e = out.fun
        scale = (f_scale or 3.0) * _pooled_scale(e, res.rows_per_sample, 0, "huber")
        if scale > 1e-6:  # mm: below, the data are exact and the linear pass is the answer
            z = least_squares(fun, z, loss=loss, f_scale=scale, **opts).x
    return np.clip(full(z), lo, hi)
