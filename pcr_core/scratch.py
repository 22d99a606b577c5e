"""Scratch storage of the compiled kernels: a workspace's small arrays as views of one buffer.

A solve's workspaces (:func:`pcr_core.rod.rod_workspace`, :func:`pcr_core.rod.rod_outputs`,
:func:`pcr_core.chain_kernels.chain_workspace`, :func:`pcr_core.block_solve.block_workspace`) hold
some sixty small arrays (poses, Jacobians, 3-vectors). Each is carved from one float64 buffer
(``np.empty(size)``; a workspace zeroes the arrays that must start at zero) in turn: one allocation
per workspace instead of one per array. A view is
C-contiguous like a separately allocated array, so the kernels that take it compile to the same code.
The helpers return the view and the next free offset; a workspace checks at the end that it used
its buffer exactly (a wrong size formula fails at once instead of overlapping two arrays).
"""

from __future__ import annotations

from numba import njit


@njit(cache=True)
def vector(buf, o, a):
    """(buf[o : o + a], o + a)."""
    return buf[o : o + a], o + a


@njit(cache=True)
def matrix(buf, o, a, b):
    """(buf[o : o + a b] as an (a, b) array, o + a b)."""
    return buf[o : o + a * b].reshape((a, b)), o + a * b


@njit(cache=True)
def cube(buf, o, a, b, c):
    """(buf[o : o + a b c] as an (a, b, c) array, o + a b c)."""
    return buf[o : o + a * b * c].reshape((a, b, c)), o + a * b * c


@njit(cache=True)
def block4(buf, o, a, b, c, d):
    """(buf[o : o + a b c d] as an (a, b, c, d) array, o + a b c d)."""
    return buf[o : o + a * b * c * d].reshape((a, b, c, d)), o + a * b * c * d
