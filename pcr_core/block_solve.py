"""Linear solves with the closed chain's Jacobian, exploiting its block structure (compiled).

The legs are coupled only through the platform. With the state ordered as in
:class:`pcr_core.closed_chain.StateLayout` (leg strains q_i, platform y = (p, theta), joint forces
lambda_i, nj each: 3 for spherical joints, the tip force; 6 for fixed ones, force and moment), the
Jacobian's non-zero blocks are::

    leg rows i:       A_i dq_i + B_i dlambda_i                 (A_i n x n, B_i n x nj)
    joint rows i:     C_i dq_i + P_i dy                        (C_i nj x n, P_i nj x 6)
    platform rows:    sum_i G_i dlambda_i + H dy               (G_i 6 x nj, H 6 x 6)

Condensation: dq_i = A_i^-1 (b_qi - B_i dlambda_i); with V_i = A_i^-1 B_i and M_i = C_i V_i (the
leg tip's compliance, nj x nj), dlambda_i = M_i^-1 (C_i A_i^-1 b_qi + P_i dy - b_ci), and the
platform rows become a 6 x 6 system (H + sum_i G_i M_i^-1 P_i) dy = b_y - sum_i G_i M_i^-1 (C_i
A_i^-1 b_qi - b_ci). N n x n LU factorisations (partial pivoting) replace one (N (n + nj) + 6)^2
dense LU. Every block is read from the dense Jacobian, so only the zero pattern above is assumed;
nj is read from the workspace (:func:`block_workspace`), and each entry point runs a kernel compiled
for that joint size (nj a compile-time constant: the nj x nj and 6 x 6 loops have fixed trip counts;
one source, two specialisations). ``block_factor`` returns False (and the
caller falls back to a dense solve) on a zero or non-finite pivot, and on a pivot of M_i at most
``SINGULAR_PIVOT`` of its largest entry (a leg whose strain basis cannot move its tip in every joint
direction: M_i singular to rounding).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from pcr_core.scratch import cube, matrix, vector

#: a pivot of a leg's tip compliance M_i at most this fraction of its largest entry counts as zero
SINGULAR_PIVOT = 1e-12
#: the joint sizes nj (unknowns per platform joint) the kernels are specialised for: a spherical
#: joint's tip force, a fixed joint's tip force and moment
SPHERICAL_JOINT, FIXED_JOINT = 3, 6
#: the platform's unknowns (position and rotation)
PLATFORM = 6


@njit(cache=True)
def block_workspace(n, n_legs, nj=SPHERICAL_JOINT):
    """Factorisation storage for legs of n strain coordinates and joints of nj unknowns: per leg the
    LU of A_i (n, n) and its pivots, V_i = A_i^-1 B_i (n, nj), the LU of M_i (nj, nj) and its pivots,
    N_i = M_i^-1 P_i (nj, 6); the reduced 6 x 6 LU and pivots; scratch vectors (the float arrays
    views of one buffer, the pivots of another: :mod:`pcr_core.scratch`)."""
    buf = np.empty(n_legs * (n * n + n * nj + nj * nj + 7 * nj) + n + nj + 42)
    LA, o = cube(buf, 0, n_legs, n, n)
    V, o = cube(buf, o, n_legs, n, nj)
    LM, o = cube(buf, o, n_legs, nj, nj)
    N, o = cube(buf, o, n_legs, nj, 6)
    LH, o = matrix(buf, o, 6, 6)
    bq, o = vector(buf, o, n)
    b3, o = vector(buf, o, nj)
    b6, o = vector(buf, o, 6)
    s, o = matrix(buf, o, n_legs, nj)
    assert o == buf.size
    piv = np.empty(n_legs * (n + nj) + 6, np.int64)
    pA, o = matrix(piv, 0, n_legs, n)
    pM, o = matrix(piv, o, n_legs, nj)
    pH, o = vector(piv, o, 6)
    return LA, pA, V, LM, pM, N, LH, pH, bq, b3, b6, s


@njit(cache=True)
def lu_factor(A, piv, tiny=0.0):
    """In-place LU with partial pivoting of a small square A; False on a non-finite pivot or one of
    magnitude <= ``tiny`` (default: zero)."""
    return _lu_factor(A, piv, tiny, A.shape[0])


@njit(cache=True)
def _lu_factor(A, piv, tiny, m):
    """:func:`lu_factor` of the leading m x m block of A (m, a literal in the callers that know it,
    is a compile-time constant there)."""
    for k in range(m):
        p, big = k, abs(A[k, k])
        for i in range(k + 1, m):
            v = abs(A[i, k])
            if v > big:
                p, big = i, v
        if not (big > tiny) or not np.isfinite(big):
            return False
        piv[k] = p
        if p != k:
            for j in range(m):
                A[k, j], A[p, j] = A[p, j], A[k, j]
        inv = 1.0 / A[k, k]
        for i in range(k + 1, m):
            f = A[i, k] * inv
            A[i, k] = f
            if f != 0.0:
                for j in range(k + 1, m):
                    A[i, j] -= f * A[k, j]
    return True


@njit(cache=True)
def lu_solve(LU, piv, b):
    """Solve in place (b (m,) -> x) with the factors of :func:`lu_factor`."""
    _lu_solve(LU, piv, b, LU.shape[0])


@njit(cache=True)
def _lu_solve(LU, piv, b, m):
    """:func:`lu_solve` with the factors of :func:`_lu_factor` of size m."""
    for k in range(m):
        p = piv[k]
        if p != k:
            b[k], b[p] = b[p], b[k]
    for i in range(m):
        acc = b[i]
        for j in range(i):
            acc -= LU[i, j] * b[j]
        b[i] = acc
    for i in range(m - 1, -1, -1):
        acc = b[i]
        for j in range(i + 1, m):
            acc -= LU[i, j] * b[j]
        b[i] = acc / LU[i, i]


@njit(cache=True)
def block_factor(J, n, n_legs, ws):
    """Factor the chain Jacobian J (nx, nx) (see the module docstring) into ``ws``."""
    if ws[3].shape[1] == SPHERICAL_JOINT:
        return _block_factor(J, n, n_legs, ws, SPHERICAL_JOINT)
    return _block_factor(J, n, n_legs, ws, FIXED_JOINT)


@njit(cache=True)
def _block_factor(J, n, n_legs, ws, nj):
    """:func:`block_factor` for joints of nj unknowns (the workspace's; a literal: a constant here)."""
    LA, pA, V, LM, pM, N, LH, pH, bq, b3, b6, _ = ws
    p0 = n_legs * n
    l0 = p0 + 6
    for i in range(6):
        for j in range(6):
            LH[i, j] = J[p0 + i, p0 + j]
    for leg in range(n_legs):
        q0, c0 = leg * n, l0 + nj * leg
        A = LA[leg]
        for i in range(n):
            for j in range(n):
                A[i, j] = J[q0 + i, q0 + j]
        if not lu_factor(A, pA[leg]):
            return False
        for c in range(nj):  # V = A^-1 B
            for i in range(n):
                bq[i] = J[q0 + i, c0 + c]
            lu_solve(A, pA[leg], bq)
            for i in range(n):
                V[leg, i, c] = bq[i]
        M = LM[leg]
        for a in range(nj):  # M = C V
            for c in range(nj):
                acc = 0.0
                for i in range(n):
                    acc += J[c0 + a, q0 + i] * V[leg, i, c]
                M[a, c] = acc
        # a tip compliance singular to rounding (a basis that cannot move the tip in every joint
        # direction, e.g. a single robot of three strain modes): the caller's dense solve instead
        mmax = 0.0
        for a in range(nj):
            for c in range(nj):
                mmax = max(mmax, abs(M[a, c]))
        if not _lu_factor(M, pM[leg], SINGULAR_PIVOT * mmax, nj):
            return False
        for c in range(6):  # N = M^-1 P
            for a in range(nj):
                b3[a] = J[c0 + a, p0 + c]
            _lu_solve(M, pM[leg], b3, nj)
            for a in range(nj):
                N[leg, a, c] = b3[a]
        for i in range(6):  # H += G N
            for c in range(6):
                acc = 0.0
                for a in range(nj):
                    acc += J[p0 + i, c0 + a] * N[leg, a, c]
                LH[i, c] += acc
    return _lu_factor(LH, pH, 0.0, PLATFORM)


@njit(cache=True)
def block_solve(J, n, n_legs, ws, b, x):
    """Solve J x = b (b, x (nx,)) with the factors of :func:`block_factor` (b is left unchanged)."""
    if ws[3].shape[1] == SPHERICAL_JOINT:
        _block_solve(J, n, n_legs, ws, b, x, SPHERICAL_JOINT)
    else:
        _block_solve(J, n, n_legs, ws, b, x, FIXED_JOINT)


@njit(cache=True)
def _block_solve(J, n, n_legs, ws, b, x, nj):
    """:func:`block_solve` for joints of nj unknowns (a literal)."""
    LA, pA, V, LM, pM, N, LH, pH, bq, b3, b6, s = ws
    p0 = n_legs * n
    l0 = p0 + 6
    for i in range(6):
        b6[i] = b[p0 + i]
    for leg in range(n_legs):
        q0, c0 = leg * n, l0 + nj * leg
        for i in range(n):  # u = A^-1 b_q  (kept in x's leg rows)
            bq[i] = b[q0 + i]
        lu_solve(LA[leg], pA[leg], bq)
        for i in range(n):
            x[q0 + i] = bq[i]
        for a in range(nj):  # s = M^-1 (C u - b_c)
            acc = -b[c0 + a]
            for i in range(n):
                acc += J[c0 + a, q0 + i] * bq[i]
            b3[a] = acc
        _lu_solve(LM[leg], pM[leg], b3, nj)
        for a in range(nj):
            s[leg, a] = b3[a]
        for i in range(6):  # b_y -= G s
            acc = 0.0
            for a in range(nj):
                acc += J[p0 + i, c0 + a] * b3[a]
            b6[i] -= acc
    _lu_solve(LH, pH, b6, PLATFORM)
    for i in range(6):
        x[p0 + i] = b6[i]
    for leg in range(n_legs):
        q0, c0 = leg * n, l0 + nj * leg
        for a in range(nj):  # dlambda = s + N dy
            acc = s[leg, a]
            for c in range(6):
                acc += N[leg, a, c] * b6[c]
            x[c0 + a] = acc
        for i in range(n):  # dq = u - V dlambda
            acc = x[q0 + i]
            for c in range(nj):
                acc -= V[leg, i, c] * x[c0 + c]
            x[q0 + i] = acc


@njit(cache=True)
def block_solve_tensions(J, n, n_legs, tension_start, ws, D, X):
    """X = -J^-1 D (nx, M) for the tension derivative D = dr/dT, with the factors of
    :func:`block_factor`. Column j belongs to the leg i with tension_start[i] <= j <
    tension_start[i + 1], and D is zero outside that leg's strain rows (tendons load only their own
    leg), so the other legs' strain solves and every joint/platform right-hand side vanish: one leg
    solve per column instead of one per leg (D is left unchanged)."""
    if ws[3].shape[1] == SPHERICAL_JOINT:
        _block_solve_tensions(J, n, n_legs, tension_start, ws, D, X, SPHERICAL_JOINT)
    else:
        _block_solve_tensions(J, n, n_legs, tension_start, ws, D, X, FIXED_JOINT)


@njit(cache=True)
def _block_solve_tensions(J, n, n_legs, tension_start, ws, D, X, nj):
    """:func:`block_solve_tensions` for joints of nj unknowns (a literal)."""
    LA, pA, V, LM, pM, N, LH, pH, bq, b3, b6, s = ws
    p0 = n_legs * n
    l0 = p0 + 6
    leg = 0
    for j in range(tension_start[n_legs]):
        while j >= tension_start[leg + 1]:
            leg += 1
        q0, c0 = leg * n, l0 + nj * leg
        for i in range(n):  # u = A^-1 b_q, b = -D
            bq[i] = -D[q0 + i, j]
        lu_solve(LA[leg], pA[leg], bq)
        for a in range(nj):  # s = M^-1 C u  (b_c = 0)
            acc = 0.0
            for i in range(n):
                acc += J[c0 + a, q0 + i] * bq[i]
            b3[a] = acc
        _lu_solve(LM[leg], pM[leg], b3, nj)
        for i in range(6):  # dy = LH^-1 (0 - G s)
            acc = 0.0
            for a in range(nj):
                acc += J[p0 + i, c0 + a] * b3[a]
            b6[i] = -acc
        _lu_solve(LH, pH, b6, PLATFORM)
        for i in range(6):
            X[p0 + i, j] = b6[i]
        for k in range(n_legs):
            qk, ck = k * n, l0 + nj * k
            for a in range(nj):  # dlambda = s (own leg only) + N dy
                acc = b3[a] if k == leg else 0.0
                for c in range(6):
                    acc += N[k, a, c] * b6[c]
                X[ck + a, j] = acc
            for i in range(n):  # dq = u (own leg only) - V dlambda
                acc = bq[i] if k == leg else 0.0
                for c in range(nj):
                    acc -= V[k, i, c] * X[ck + c, j]
                X[qk + i, j] = acc
