"""Ideal tendon actuation (SoRoSim's cable model): the internal wrench pulling tendons induce.

A tendon at body-frame offset ``d`` in the cross-section (straight routing, d' = 0), terminating at
the tip, runs along the unit tangent ``t = tang / |tang|``, ``tang = kappa x d + nu``. Cut at a
section, its tension ``T >= 0`` acts on the distal part as the body-frame wrench ``-T [d x t; t]``
(moment first). Projected on the strain basis this is SoRoSim's ``B(q) u`` with ``u = -T``: it
bends the rod toward the tendon and shortens it.
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def tendon_section(xi, offsets, tensions, F, dF, phi):
    """Tendon wrench at one section and its derivatives, written into the given arrays.

    xi : (6,) strain twist [kappa; nu], body frame.
    offsets : (nt, 3) tendon offsets d_j (m), body frame.
    tensions : (nt,) tensions T_j (N), >= 0 pull.
    F (6,) += -sum_j T_j phi_j;  dF (6, 6) += its derivative in xi;
    phi (nt, 6) = the unit-tension wrenches ``phi_j = [d_j x t_j; t_j]`` (so dF/dT_j = -phi_j).
    """
    k0, k1, k2 = xi[0], xi[1], xi[2]
    for j in range(offsets.shape[0]):
        d0, d1, d2 = offsets[j, 0], offsets[j, 1], offsets[j, 2]
        # tang = kappa x d + nu
        a0 = k1 * d2 - k2 * d1 + xi[3]
        a1 = k2 * d0 - k0 * d2 + xi[4]
        a2 = k0 * d1 - k1 * d0 + xi[5]
        norm = np.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
        t = np.array([a0 / norm, a1 / norm, a2 / norm])
        phi[j, 0] = d1 * t[2] - d2 * t[1]
        phi[j, 1] = d2 * t[0] - d0 * t[2]
        phi[j, 2] = d0 * t[1] - d1 * t[0]
        phi[j, 3], phi[j, 4], phi[j, 5] = t[0], t[1], t[2]
        T = tensions[j]
        if T == 0.0:
            continue
        for a in range(6):
            F[a] -= T * phi[j, a]
        # dt = (S skew(d) dkappa - S dnu) / |tang|,  S = t t^T - I;  dphi = [skew(d) dt; dt]
        D = np.array([[0.0, -d2, d1], [d2, 0.0, -d0], [-d1, d0, 0.0]])
        dt = np.zeros((3, 6))
        for a in range(3):
            for b in range(3):
                S_ab = t[a] * t[b] - (1.0 if a == b else 0.0)
                dt[a, 3 + b] = -S_ab / norm
                for c in range(3):
                    dt[a, c] += S_ab * D[b, c] / norm
        for a in range(6):
            for b in range(3):
                dF[3 + b, a] -= T * dt[b, a]
                dF[b, a] -= T * (D[b, 0] * dt[0, a] + D[b, 1] * dt[1, a] + D[b, 2] * dt[2, a])
