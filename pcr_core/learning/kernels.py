"""Compiled (numba) single-query forward pass of the inverse ANN (batches use numpy BLAS).

The whole model lives in two flat arrays so a call passes few arguments:

- ``params`` float64: for each layer ``W^T (in, out)`` row-major then ``b (out,)``; then the hull
  ``[n | d]`` rows (F, 4) with the margin folded into ``d``; then the tension bounds lo, hi (one per output).
- ``meta`` int64: ``[n_layers, n_facets, hull_offset, lo_offset, hi_offset, max_width,
  (n_in, n_out, activation code, param offset) per layer]``.

Activation codes: 0 identity, 1 relu, 2 sigmoid, 3 tanh. The kernels return the largest hull
distance (m): ``<= 0`` means inside the training workspace; otherwise (or NaN, for a non-finite
target) the outputs are not computed and the caller raises. Same maths as ``architecture``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

ACT_CODES = {"identity": 0, "relu": 1, "sigmoid": 2, "tanh": 3}
_HEAD = 6


def pack(weights, biases, activations, hull_normals, hull_offsets, lo, hi):
    """-> (params float64, meta int64) for the kernels. ``hull_offsets`` include the margin."""
    parts, layer_meta = [], []
    offset = 0
    for w, b, act in zip(weights, biases, activations):
        w = np.ascontiguousarray(w, dtype=np.float64)
        b = np.ascontiguousarray(b, dtype=np.float64)
        layer_meta += [w.shape[1], w.shape[0], ACT_CODES[act], offset]
        parts += [np.ascontiguousarray(w.T).ravel(), b]
        offset += w.size + b.size
    hull = np.hstack([np.asarray(hull_normals, float), np.asarray(hull_offsets, float)[:, None]])
    hull_off = offset
    parts.append(hull.ravel())
    offset += hull.size
    lo_off = offset
    parts.append(np.asarray(lo, float))
    offset += len(lo)
    hi_off = offset
    parts.append(np.asarray(hi, float))
    max_width = max(max(w.shape) for w in weights)
    meta = np.array(
        [len(weights), hull.shape[0], hull_off, lo_off, hi_off, max_width] + layer_meta, dtype=np.int64
    )
    return np.ascontiguousarray(np.concatenate(parts)), meta


@njit(cache=True, inline="always")
def _hull_distance(p, meta, x0, x1, x2):
    n_f = meta[1]
    h = meta[2]
    best = -np.inf
    for k in range(n_f):
        d = p[h + 4 * k] * x0 + p[h + 4 * k + 1] * x1 + p[h + 4 * k + 2] * x2 + p[h + 4 * k + 3]
        if not d <= best:  # NaN propagates
            best = d
    return best


@njit(cache=True, inline="always", fastmath={"reassoc", "contract"})
def _forward(p, meta, x0, x1, x2, a, b, out):
    a[0] = x0
    a[1] = x1
    a[2] = x2
    n_layers = meta[0]
    for li in range(n_layers):
        m = _HEAD + 4 * li
        n_in = meta[m]
        n_out = meta[m + 1]
        act = meta[m + 2]
        off = meta[m + 3]
        boff = off + n_in * n_out
        for j in range(n_out):  # b = W a + bias as axpy updates over W^T rows (vectorises)
            b[j] = p[boff + j]
        for i in range(n_in):
            ai = a[i]
            row = off + i * n_out
            for j in range(n_out):
                b[j] += p[row + j] * ai
        if act == 1:  # ReLU
            for j in range(n_out):
                v = b[j]
                a[j] = v if v > 0.0 else 0.0
        elif act == 2:  # Sigmoid, overflow-safe on both sides
            for j in range(n_out):
                v = b[j]
                a[j] = 1.0 / (1.0 + math.exp(-v)) if v >= 0.0 else math.exp(v) / (1.0 + math.exp(v))
        elif act == 3:
            for j in range(n_out):
                a[j] = math.tanh(b[j])
        else:
            for j in range(n_out):
                a[j] = b[j]
    n_last = meta[_HEAD + 4 * (n_layers - 1) + 1]
    lo = meta[3]
    hi = meta[4]
    for j in range(n_last):
        v = a[j]
        if v < p[lo + j]:
            v = p[lo + j]
        if v > p[hi + j]:
            v = p[hi + j]
        out[j] = v


@njit(
    "float64(float64[::1], float64[::1], int64[::1], float64[::1])",
    cache=True,
    fastmath={"reassoc", "contract"},
)
def predict_one(x, p, meta, out):
    """x (3,) m -> out (n_out,) N, clipped. Returns the hull distance (outputs valid iff <= 0).

    Compiled eagerly for C-contiguous writable float64 arrays only (other layouts raise
    TypeError; ``InverseModel`` copies them first), so no call ever triggers a compilation.
    """
    d = _hull_distance(p, meta, x[0], x[1], x[2])
    if not d <= 0.0:
        return d
    w = meta[5]
    a = np.empty(w)
    b = np.empty(w)
    _forward(p, meta, x[0], x[1], x[2], a, b, out)
    return d


@njit(cache=True)
def hull_distances(xt, normals, offsets, out):
    """xt (3, N) (targets as columns) -> out (N,): largest hull distance per target (m).

    Facet-outer, target-inner loop: the inner loop is a SIMD-friendly multiply-add + select. A NaN
    coordinate gives a NaN distance (never <= 0, so the target counts as outside).
    """
    n = xt.shape[1]
    x0 = xt[0]
    x1 = xt[1]
    x2 = xt[2]
    for r in range(n):
        out[r] = -np.inf
    for k in range(normals.shape[0]):
        a = normals[k, 0]
        b = normals[k, 1]
        c = normals[k, 2]
        e = offsets[k]
        for r in range(n):
            d = a * x0[r] + b * x1[r] + c * x2[r] + e
            if not d <= out[r]:
                out[r] = d
