"""Lie-group kinematics on SO(3) and SE(3).

Conventions (see docs/model.md): a twist or strain is ``xi = [omega; v]`` (angular part first);
``hat(xi) = [[skew(omega), v], [0, 0]]``; ``ad(xi) = [[skew(omega), 0], [skew(v), skew(omega)]]``.
The numpy functions accept arbitrary leading (batch) axes; the compiled kernels (numba) below work
on one element and write into caller-provided arrays.
"""

from __future__ import annotations

import numpy as np

# Constant tensors so that skew / ad are a single matrix product (no per-element assignment).
_SKEW = np.zeros((3, 3, 3))
_SKEW[0, 2, 1], _SKEW[0, 1, 2] = 1.0, -1.0
_SKEW[1, 0, 2], _SKEW[1, 2, 0] = 1.0, -1.0
_SKEW[2, 1, 0], _SKEW[2, 0, 1] = 1.0, -1.0
_SKEW_FLAT = _SKEW.reshape(3, 9)

#: below this rotation angle (rad) the closed forms switch to their Taylor limits
SMALL_ANGLE = 1e-2


def skew(v: np.ndarray) -> np.ndarray:
    """``skew(v) @ w == cross(v, w)``; ``v`` (..., 3) -> (..., 3, 3)."""
    v = np.asarray(v, dtype=float)
    return (v @ _SKEW_FLAT).reshape(v.shape[:-1] + (3, 3))


def _series_coefficients(theta: np.ndarray, exact, limits):
    """Evaluate closed-form coefficients with Taylor limits below SMALL_ANGLE (theta (...,))."""
    small = theta <= SMALL_ANGLE
    safe = np.where(small, 1.0, theta)
    s, c = np.sin(safe), np.cos(safe)
    return [np.where(small, lim, f(safe, s, c)) for f, lim in zip(exact, limits)]


_EXP_COEFFS = (
    lambda t, s, c: (1.0 - c) / t**2,
    lambda t, s, c: (t - s) / t**3,
)
_EXP_LIMITS = (0.5, 1.0 / 6.0)


def so3_exp(phi: np.ndarray) -> np.ndarray:
    """Rotation matrix exp(skew(phi)) (Rodrigues), ``phi`` (..., 3) -> (..., 3, 3)."""
    theta = np.linalg.norm(phi, axis=-1)
    a1, a2 = _series_coefficients(theta, _EXP_COEFFS, _EXP_LIMITS)
    S = skew(phi)
    # sin(t)/t = 1 - t^2 (t - sin t)/t^3
    sinc = 1.0 - theta**2 * a2
    return np.eye(3) + sinc[..., None, None] * S + a1[..., None, None] * (S @ S)


def so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector of R (..., 3, 3) -> (..., 3), valid for angles < pi."""
    cos_t = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    theta = np.arccos(cos_t)
    w = np.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], axis=-1
    )
    small = theta < 1e-8
    factor = np.where(small, 0.5, theta / (2.0 * np.sin(np.where(small, 1.0, theta))))
    return factor[..., None] * w


# ---------------------------------------------------------------------- compiled single-element kernels
# Scalar (one element at a time) versions for the compiled statics kernels; same conventions.
# They write into caller-provided arrays so that the hot loops do not allocate.
from numba import njit  # noqa: E402


@njit(cache=True)
def mm_into(a, b, out):
    """out = a @ b for small dense matrices."""
    n, k = a.shape
    m = b.shape[1]
    for i in range(n):
        for j in range(m):
            out[i, j] = 0.0
        for l in range(k):
            ail = a[i, l]
            if ail != 0.0:
                for j in range(m):
                    out[i, j] += ail * b[l, j]


@njit(cache=True)
def cross_cols_add(v, M, out, sign):
    """out += sign * (v x each column of M), i.e. sign * skew(v) @ M, for M (3, n)."""
    for j in range(M.shape[1]):
        out[0, j] += sign * (v[1] * M[2, j] - v[2] * M[1, j])
        out[1, j] += sign * (v[2] * M[0, j] - v[0] * M[2, j])
        out[2, j] += sign * (v[0] * M[1, j] - v[1] * M[0, j])


@njit(cache=True)
def _skew_block(out, ro, co, x, y, z):
    out[ro + 0, co + 1], out[ro + 0, co + 2] = -z, y
    out[ro + 1, co + 0], out[ro + 1, co + 2] = z, -x
    out[ro + 2, co + 0], out[ro + 2, co + 1] = -y, x


@njit(cache=True)
def ad_into(xi, out):
    """out = ad(xi) = [[W, 0], [V, W]] (6, 6), W = skew(omega), V = skew(v), xi = [omega; v]."""
    out[:, :] = 0.0
    _skew_block(out, 0, 0, xi[0], xi[1], xi[2])
    _skew_block(out, 3, 3, xi[0], xi[1], xi[2])
    _skew_block(out, 3, 0, xi[3], xi[4], xi[5])


@njit(cache=True)
def exp_tangent_into(omega, E, T, work, tangent=True):
    """E = exp(hat(omega)) (4, 4) and (``tangent``) T = tangent operator (6, 6), closed form.

    With ad(omega) = [[W, 0], [V, W]], its powers are [[W^k, 0], [Q_k, W^k]] with Q_1 = V and
    Q_{k+1} = Q_k W + W^k V; W^2 = w w^T - theta^2 I, W^3 = -theta^2 W, W^4 = -theta^2 W^2, so
    T = I + f1 ad + f2 ad^2 + f3 ad^3 + f4 ad^4 is assembled from 3x3 blocks (no 6x6 products).
    ``work`` is a (4, 6, 6) scratch array (its 3x3 blocks hold W, W^2, V and Q2, Q3, Q4, W^3, indexed
    in place: a view per block would cost a reference count each call). Below 1e-2 rad the
    coefficients use their Taylor series to second order.
    """
    theta = np.sqrt(omega[0] ** 2 + omega[1] ** 2 + omega[2] ** 2)
    t2 = theta * theta
    if theta <= 1e-2:
        a1 = 0.5 - t2 / 24.0
        a2 = 1.0 / 6.0 - t2 / 120.0
        f1, f2 = 0.5, 1.0 / 6.0
        f3 = 1.0 / 24.0 - t2 / 360.0
        f4 = 1.0 / 120.0 - t2 / 2520.0
    else:
        s, c = np.sin(theta), np.cos(theta)
        a1 = (1.0 - c) / t2
        a2 = (theta - s) / (t2 * theta)
        f1 = (4.0 - 4.0 * c - theta * s) / (2.0 * t2)
        f2 = (4.0 * theta - 5.0 * s + theta * c) / (2.0 * t2 * theta)
        f3 = (2.0 - 2.0 * c - theta * s) / (2.0 * t2 * t2)
        f4 = (2.0 * theta - 3.0 * s + theta * c) / (2.0 * t2 * t2 * theta)
    # blocks of work: W = work[0, :3, :3], W^2 = work[0, :3, 3:], V = work[0, 3:, :3],
    # Q2 = work[1, :3, :3], Q3 = work[1, :3, 3:], Q4 = work[1, 3:, :3], W^3 = work[1, 3:, 3:]
    _skew_3x3(work, 0, 0, 0, omega[0], omega[1], omega[2])  # W
    for i in range(3):
        for j in range(3):
            work[0, i, 3 + j] = omega[i] * omega[j]
        work[0, i, 3 + i] -= t2
    # exp: rotation I + (1 - theta^2 a2) W + a1 W^2; translation (I + a1 W + a2 W^2) v
    b1 = 1.0 - t2 * a2
    for i in range(3):
        for j in range(3):
            E[i, j] = b1 * work[0, i, j] + a1 * work[0, i, 3 + j]
        E[i, i] += 1.0
    for i in range(3):
        acc = omega[3 + i]
        for j in range(3):
            acc += (a1 * work[0, i, j] + a2 * work[0, i, 3 + j]) * omega[3 + j]
        E[i, 3] = acc
    E[3, 0], E[3, 1], E[3, 2], E[3, 3] = 0.0, 0.0, 0.0, 1.0
    if not tangent:
        return
    _skew_3x3(work, 0, 3, 0, omega[3], omega[4], omega[5])  # V
    for i in range(3):
        for j in range(3):
            work[1, 3 + i, 3 + j] = -t2 * work[0, i, j]
    for i in range(3):  # Q2 = V W + W V
        for j in range(3):
            work[1, i, j] = (
                work[0, 3 + i, 0] * work[0, 0, j]
                + work[0, 3 + i, 1] * work[0, 1, j]
                + work[0, 3 + i, 2] * work[0, 2, j]
                + work[0, i, 0] * work[0, 3, j]
                + work[0, i, 1] * work[0, 4, j]
                + work[0, i, 2] * work[0, 5, j]
            )
    for i in range(3):  # Q3 = Q2 W + W^2 V
        for j in range(3):
            work[1, i, 3 + j] = (
                work[1, i, 0] * work[0, 0, j]
                + work[1, i, 1] * work[0, 1, j]
                + work[1, i, 2] * work[0, 2, j]
                + work[0, i, 3] * work[0, 3, j]
                + work[0, i, 4] * work[0, 4, j]
                + work[0, i, 5] * work[0, 5, j]
            )
    for i in range(3):  # Q4 = Q3 W + W^3 V
        for j in range(3):
            work[1, 3 + i, j] = (
                work[1, i, 3] * work[0, 0, j]
                + work[1, i, 4] * work[0, 1, j]
                + work[1, i, 5] * work[0, 2, j]
                + work[1, 3 + i, 3] * work[0, 3, j]
                + work[1, 3 + i, 4] * work[0, 4, j]
                + work[1, 3 + i, 5] * work[0, 5, j]
            )
    g1, g2 = f1 - t2 * f3, f2 - t2 * f4
    for i in range(3):
        for j in range(3):
            tw = g1 * work[0, i, j] + g2 * work[0, i, 3 + j]
            T[i, j] = tw
            T[3 + i, 3 + j] = tw
            T[i, 3 + j] = 0.0
            T[3 + i, j] = (
                f1 * work[0, 3 + i, j] + f2 * work[1, i, j] + f3 * work[1, i, 3 + j] + f4 * work[1, 3 + i, j]
            )
        T[i, i] += 1.0
        T[3 + i, 3 + i] += 1.0


@njit(cache=True)
def _skew_3x3(out, s, ro, co, x, y, z):
    """out[s, ro:ro + 3, co:co + 3] = skew((x, y, z)) (diagonal included)."""
    out[s, ro + 0, co + 0], out[s, ro + 1, co + 1], out[s, ro + 2, co + 2] = 0.0, 0.0, 0.0
    out[s, ro + 0, co + 1], out[s, ro + 0, co + 2] = -z, y
    out[s, ro + 1, co + 0], out[s, ro + 1, co + 2] = z, -x
    out[s, ro + 2, co + 0], out[s, ro + 2, co + 1] = -y, x


@njit(cache=True)
def so3_exp_into(phi, R):
    """Rodrigues: R = exp(skew(phi))."""
    th2 = phi[0] ** 2 + phi[1] ** 2 + phi[2] ** 2
    th = np.sqrt(th2)
    if th < 1e-6:
        a, b = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
    else:
        a, b = np.sin(th) / th, (1.0 - np.cos(th)) / th2
    x, y, z = phi[0], phi[1], phi[2]
    R[0, 0] = 1.0 - b * (y * y + z * z)
    R[1, 1] = 1.0 - b * (x * x + z * z)
    R[2, 2] = 1.0 - b * (x * x + y * y)
    R[0, 1], R[1, 0] = -a * z + b * x * y, a * z + b * x * y
    R[0, 2], R[2, 0] = a * y + b * x * z, -a * y + b * x * z
    R[1, 2], R[2, 1] = -a * x + b * y * z, a * x + b * y * z


@njit(cache=True)
def so3_exp_batch(phis, out):
    for i in range(phis.shape[0]):
        so3_exp_into(phis[i], out[i])


@njit(cache=True)
def so3_log_into(R, out):
    """Rotation vector of R (angle < pi)."""
    c = min(1.0, max(-1.0, 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)))
    th = np.arccos(c)
    f = 0.5 + th * th / 12.0 if th < 1e-6 else th / (2.0 * np.sin(th))
    out[0] = f * (R[2, 1] - R[1, 2])
    out[1] = f * (R[0, 2] - R[2, 0])
    out[2] = f * (R[1, 0] - R[0, 1])


@njit(cache=True)
def skew_into(v, out):
    out[0, 0], out[1, 1], out[2, 2] = 0.0, 0.0, 0.0
    out[0, 1], out[0, 2] = -v[2], v[1]
    out[1, 0], out[1, 2] = v[2], -v[0]
    out[2, 0], out[2, 1] = -v[1], v[0]


def rotation_from_orientation(orientation) -> np.ndarray:
    """A target orientation as a rotation matrix (3, 3) (base frame).

    ``orientation``: a rotation matrix (3, 3) (orthonormal to 1e-6, det +1) or a quaternion
    (x, y, z, w) (scalar last, the ROS / geometry_msgs order), normalised here. Non-finite values,
    a zero-norm quaternion, a non-orthonormal matrix or a wrong shape raise PCRInputError.
    """
    from pcr_core.errors import PCRInputError

    if np.iscomplexobj(orientation):
        raise PCRInputError("orientation must be real numbers")
    try:
        a = np.array(orientation, dtype=float)
    except (TypeError, ValueError) as exc:
        raise PCRInputError(
            f"orientation must be a 3x3 rotation or a quaternion (x, y, z, w): {exc}"
        ) from exc
    if not np.all(np.isfinite(a)):
        raise PCRInputError("orientation contains NaN or inf")
    if a.shape == (4,):
        n = float(np.linalg.norm(a))
        if not n > 1e-12:
            raise PCRInputError("orientation quaternion has zero norm")
        x, y, z, w = a / n
        return np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
    if a.shape != (3, 3):
        raise PCRInputError(
            f"orientation must be a 3x3 rotation or a quaternion (x, y, z, w), got shape {a.shape}"
        )
    if not np.allclose(a @ a.T, np.eye(3), atol=1e-6) or np.linalg.det(a) < 0:
        raise PCRInputError("orientation matrix is not a rotation (orthonormal, det +1)")
    return a
