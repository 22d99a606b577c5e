"""Ideal tendon actuation (SoRoSim's cable model): the internal wrench pulling tendons induce.

A tendon on a path ``d(s)`` in the cross-section (body frame; d' its derivative in arc length, m/m:
0 for straight routing), terminating at the tip, runs along the unit tangent ``t = tang / |tang|``,
``tang = kappa x d + nu + d'`` (the body-frame tangent of its path ``r = p + R d``). Cut at a section,
its tension ``T >= 0`` acts on the distal part (rod and tendon beyond the cut, whose tendon-rod
contact forces are internal) as the body-frame wrench ``-T [d x t; t]`` (moment first), whatever the
routing. Projected on the strain basis this is SoRoSim's ``B(q) u`` with ``u = -T``: it bends the
rod toward the tendon and shortens it.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def tendon_section(xi, offsets, tensions, F, dF, phi):
    """Tendon wrench at one section and its derivatives, written into the given arrays.

    xi : (6,) strain twist [kappa; nu], body frame.
    offsets : (nt, 6) tendon path at the section: offset d_j (m) and its arc-length derivative d_j'
        (body frame).
    tensions : (nt,) tensions T_j (N), >= 0 pull.
    F (6,) += -sum_j T_j phi_j;  dF (6, 6) += its derivative in xi;
    phi (nt, 6) = the unit-tension wrenches ``phi_j = [d_j x t_j; t_j]`` (so dF/dT_j = -phi_j).

    Scalar code (no allocation): with S = t t^T - I, column a of dt/dxi is S w_a / |tang|, w_a the
    column a of [skew(d), -I], and dphi = [d x dt; dt].
    """
    k0, k1, k2 = xi[0], xi[1], xi[2]
    for j in range(offsets.shape[0]):
        d0, d1, d2 = offsets[j, 0], offsets[j, 1], offsets[j, 2]
        # tang = kappa x d + nu + d'
        a0 = k1 * d2 - k2 * d1 + xi[3] + offsets[j, 3]
        a1 = k2 * d0 - k0 * d2 + xi[4] + offsets[j, 4]
        a2 = k0 * d1 - k1 * d0 + xi[5] + offsets[j, 5]
        inv = 1.0 / np.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
        t0, t1, t2 = a0 * inv, a1 * inv, a2 * inv
        phi[j, 0] = d1 * t2 - d2 * t1
        phi[j, 1] = d2 * t0 - d0 * t2
        phi[j, 2] = d0 * t1 - d1 * t0
        phi[j, 3], phi[j, 4], phi[j, 5] = t0, t1, t2
        T = tensions[j]
        if T == 0.0:
            continue
        for a in range(6):
            F[a] -= T * phi[j, a]
        for a in range(6):
            if a == 0:
                w0, w1, w2 = 0.0, d2, -d1
            elif a == 1:
                w0, w1, w2 = -d2, 0.0, d0
            elif a == 2:
                w0, w1, w2 = d1, -d0, 0.0
            elif a == 3:
                w0, w1, w2 = -1.0, 0.0, 0.0
            elif a == 4:
                w0, w1, w2 = 0.0, -1.0, 0.0
            else:
                w0, w1, w2 = 0.0, 0.0, -1.0
            tw = t0 * w0 + t1 * w1 + t2 * w2
            u0, u1, u2 = (t0 * tw - w0) * inv, (t1 * tw - w1) * inv, (t2 * tw - w2) * inv
            dF[3, a] -= T * u0
            dF[4, a] -= T * u1
            dF[5, a] -= T * u2
            dF[0, a] -= T * (d1 * u2 - d2 * u1)
            dF[1, a] -= T * (d2 * u0 - d0 * u2)
            dF[2, a] -= T * (d0 * u1 - d1 * u0)
