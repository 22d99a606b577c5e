"""Strain basis Phi(X) of the Geometric Variable-Strain (GVS) model and the quadrature along a rod.

The strain twist of a rod is ``xi(X) = Phi(X) q + xi*`` with ``xi = [kappa_x, kappa_y, kappa_z,
nu_x, nu_y, nu_z]`` in the body frame (body z along the rod), ``X`` in [0, 1] the normalised arc
length and ``xi* = [0, 0, 0, 0, 0, 1]`` the straight, unstretched reference. Each strain mode
carries Legendre polynomials ``P_0 .. P_n`` of ``x = 2X - 1`` (SoRoSim's default basis).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.polynomial import legendre

#: strain modes in the order of the strain twist components
STRAIN_MODES = ("bend_x", "bend_y", "torsion", "shear_x", "shear_y", "elongation")

#: reference strain: straight rod along body z, unstretched
XI_REF = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.0])


@dataclass(frozen=True)
class StrainBasis:
    """Legendre strain basis; ``orders[m]`` is the polynomial order of mode m, or -1 (off)."""

    orders: tuple

    def __post_init__(self):
        orders = tuple(int(o) for o in self.orders)
        if len(orders) != 6 or any(o < -1 for o in orders):
            raise ValueError(
                f"orders must be 6 integers >= -1 (one per mode {STRAIN_MODES}), got {self.orders}"
            )
        object.__setattr__(self, "orders", orders)

    @classmethod
    def from_mapping(cls, orders: dict) -> "StrainBasis":
        """Build from ``{"bend_x": 3, ...}``; missing modes are off."""
        unknown = set(orders) - set(STRAIN_MODES)
        if unknown:
            raise ValueError(f"unknown strain modes {sorted(unknown)}; known: {STRAIN_MODES}")
        return cls(tuple(int(orders.get(m, -1)) for m in STRAIN_MODES))

    def as_mapping(self) -> dict:
        return {m: o for m, o in zip(STRAIN_MODES, self.orders)}

    @property
    def dof(self) -> int:
        """Number of generalised strain coordinates."""
        return sum(o + 1 for o in self.orders)

    @property
    def max_order(self) -> int:
        return max(self.orders)

    def columns(self):
        """(component index, Legendre degree) of each column of Phi."""
        return [(m, k) for m, o in enumerate(self.orders) for k in range(o + 1)]

    def evaluate(self, X) -> np.ndarray:
        """Phi at normalised positions ``X`` (n,) -> (n, 6, dof)."""
        X = np.atleast_1d(np.asarray(X, dtype=float))
        x = 2.0 * X - 1.0
        cols = self.columns()
        phi = np.zeros((X.size, 6, len(cols)))
        for j, (m, k) in enumerate(cols):
            coeff = np.zeros(k + 1)
            coeff[k] = 1.0
            phi[:, m, j] = legendre.legval(x, coeff)
        return phi


def quadrature(n_gauss: int):
    """SoRoSim's quadrature on [0, 1]: points ``[0, Gauss-Legendre points, 1]`` and weights ``[0, w, 0]``.

    The end points carry no weight; they make the kinematics recursion start at the base and end
    exactly at the tip. Integral of f over the rod = ``L * sum(W * f(X))``.
    """
    if n_gauss < 1:
        raise ValueError("n_gauss must be >= 1")
    x, w = legendre.leggauss(int(n_gauss))
    X = np.concatenate([[0.0], 0.5 * (x + 1.0), [1.0]])
    W = np.concatenate([[0.0], 0.5 * w, [0.0]])
    return X, W
