"""Closed-chain statics of the parallel robot: N GVS legs, spherical or fixed joints, one rigid
platform; or a single continuum robot (one leg, free tip).

Unknowns (the solver state, one row per configuration)::

    x = [q_0 .. q_{N-1} (leg strain coordinates), p (platform position, m),
         phi (platform rotation vector), lambda_0 .. lambda_{N-1} (joint i's wrench on leg tip i)]

lambda_i is the force f_i (N, base frame) the platform applies on tip i for a spherical joint
(3 unknowns), and (f_i, m_i) (N, N m, base frame) for a fixed joint (6 unknowns).

Residual rows (all in the base frame):

- leg i:       K q_i - L sum_k W_k Phi_k^T (F_tendon + F_tip(f_i, m_i) + F_weight) = 0
- platform:    -sum_i f_i + f_ext = 0,   -sum_i ((R a_i) x f_i + m_i) + m_ext = 0
- joint i:     p_tip,i - (p + R a_i) = 0   (spherical joint: position only, rotations free, m_i = 0)
- fixed joint: also vee(E_i - E_i^T) / 2 = 0, E_i = (R R0_i)^T R_tip,i: the tip frame is clamped to
  the platform in the leg's rest orientation R0_i (the base frame's rotation: tip frame = R R0_i)

A single robot (``platform: false``) is one fixed-joint leg with the attachment at the platform
centre and R0 = I: the "platform" pose (p, R) is the tip frame, and its rows say f = f_ext,
m = m_ext (the platform mass and the external wrench are a dead load on the tip).

Rows are scaled to be dimensionless for the convergence test; Newton uses the exact Jacobian, with
the platform rotation updated on SO(3) (``R <- exp(skew(dtheta)) R``).
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass

import numba
import numpy as np
from numba import njit

from pcr_core.block_solve import block_factor, block_solve, block_solve_tensions, block_workspace
from pcr_core.chain_kernels import (
    ChainModel,
    _chain_parallel,
    _chain_serial,
    _retract_kernel,
    _solve_parallel,
    _solve_serial,
    chain_eval,
    chain_model,
    joint_size,
    model_arrays,
    model_sizes,
    model_workspace,
    packed_arrays,
    solve_one,
    solve_one_parts,
)
from pcr_core.config import RobotConfig
from pcr_core.errors import ConvergenceError, PCRInputError
from pcr_core.lie import so3_exp, so3_exp_batch
from pcr_core.newton import max_abs_scaled
from pcr_core.rod import PARALLEL_MIN_RODS, Material, RodModel, basis_rows, tendon_paths
from pcr_core.strain_basis import StrainBasis

#: the dtype of float64 arrays (an identity test is cheaper than ``==``)
_F64 = np.dtype(np.float64)
#: configurations solved together in one vectorised Newton run by ``solve_batch``
BATCH_CHUNK = 512


@dataclass(frozen=True)
class StateLayout:
    """Where each unknown sits in the solver state x (nx,) (see the module docstring).

    q : all leg strain coordinates, leg i at ``leg(i)`` (n_dof each); p : platform position (m);
    r : platform rotation vector (rad, base frame; Newton steps on it are world-frame increments);
    l : the joint wrenches, ``joint_size`` each, leg i's at ``tip_wrench(i)``: the force the platform
    applies on its tip (N) at ``tip_force(i)``, for fixed joints then the moment (N m) at
    ``tip_moment(i)`` (an empty slice for spherical joints).
    """

    n_legs: int
    n_dof: int  # strain coordinates per leg
    q: slice
    p: slice
    r: slice
    l: slice
    nx: int
    joint_size: int = 3  # unknowns per joint: 3 (spherical) or 6 (fixed)

    @classmethod
    def for_legs(cls, n_legs: int, n_dof: int, joint_size: int = 3) -> "StateLayout":
        nq = n_legs * n_dof
        nl = joint_size * n_legs
        return cls(
            n_legs,
            n_dof,
            slice(0, nq),
            slice(nq, nq + 3),
            slice(nq + 3, nq + 6),
            slice(nq + 6, nq + 6 + nl),
            nq + 6 + nl,
            joint_size,
        )

    def leg(self, i: int) -> slice:
        return slice(i * self.n_dof, (i + 1) * self.n_dof)

    def tip_wrench(self, i: int) -> slice:
        c = self.l.start + self.joint_size * i
        return slice(c, c + self.joint_size)

    def tip_force(self, i: int) -> slice:
        c = self.l.start + self.joint_size * i
        return slice(c, c + 3)

    def tip_moment(self, i: int) -> slice:
        c = self.l.start + self.joint_size * i + 3
        return slice(c, c + self.joint_size - 3)

    def tip_loads(self, x: np.ndarray):
        """Tip forces (..., legs, 3) and tip moments (..., legs, 3) (zeros for spherical joints) of
        states x (..., nx) (copies)."""
        if x.ndim == 1:  # one state (robot.solve): plain slicing is cheaper
            if self.joint_size == 3:
                w = x[self.l].reshape(self.n_legs, 3)
                return w.copy(), np.zeros(w.shape)
            w = x[self.l].reshape(self.n_legs, self.joint_size)
        else:
            w = x[..., self.l].reshape(x.shape[:-1] + (self.n_legs, self.joint_size))
        if self.joint_size == 6:
            return w[..., :3].copy(), w[..., 3:].copy()
        return w.copy(), np.zeros(w.shape)


@dataclass
class Equilibrium:
    """Static equilibrium of the robot for one tension vector (SI units, base frame)."""

    tensions: np.ndarray  # (M,) N, M = robot.n_tensions
    position: np.ndarray  # (3,) platform centre, m
    rotation: np.ndarray  # (3, 3) platform orientation
    tip_forces: np.ndarray  # (legs, 3) row i: force the platform applies on leg i's tip, N
    converged: bool
    iterations: int
    residual_norm: float  # max |scaled residual|
    state: np.ndarray  # (nx,) solver state; pass the Equilibrium as ``guess`` to warm-start
    solve_time_s: float = 0.0
    # dr/dx (nx, nx) and dr/dT (nx, M) of the solve's last linearisation (the start of its final,
    # converged Newton step: within that step of the solution; robot.sensitivity(eq) and
    # solve_state give them at the solution): a warm start from this Equilibrium uses them for the
    # first-order predictor state + dx/dT (T - tensions)
    jacobian: np.ndarray = None
    tension_jacobian: np.ndarray = None
    # (legs, 3) row i: moment the platform applies on leg i's tip (fixed joints), N m; zeros for
    # spherical joints (None on construction: zeros)
    tip_moments: np.ndarray = None

    def __post_init__(self):
        if self.tip_moments is None:
            self.tip_moments = np.zeros(np.shape(self.tip_forces))

    def to_dict(self) -> dict:
        return {
            "position": self.position.tolist(),
            "rotation": self.rotation.tolist(),
            "converged": self.converged,
            "iterations": self.iterations,
            "residual_norm": self.residual_norm,
            "tip_forces": self.tip_forces.tolist(),
            "tip_moments": self.tip_moments.tolist(),
            "solve_time_s": self.solve_time_s,
        }


@dataclass
class BatchEquilibrium:
    """Equilibria of N tension vectors (row i belongs to ``tensions[i]``)."""

    tensions: np.ndarray  # (N, M)
    positions: np.ndarray  # (N, 3)
    rotations: np.ndarray  # (N, 3, 3)
    tip_forces: np.ndarray  # (N, legs, 3)
    converged: np.ndarray  # (N,) bool
    iterations: np.ndarray  # (N,)
    residual_norm: np.ndarray  # (N,)
    states: np.ndarray  # (N, nx)
    solve_time_s: float = 0.0
    tip_moments: np.ndarray = None  # (N, legs, 3) N m (zeros for spherical joints)

    def __post_init__(self):
        if self.tip_moments is None:
            self.tip_moments = np.zeros(np.shape(self.tip_forces))

    def __len__(self):
        return self.positions.shape[0]

    def __getitem__(self, i) -> Equilibrium:
        return Equilibrium(
            self.tensions[i],
            self.positions[i],
            self.rotations[i],
            self.tip_forces[i],
            bool(self.converged[i]),
            int(self.iterations[i]),
            float(self.residual_norm[i]),
            self.states[i],
            tip_moments=self.tip_moments[i],
        )


class ParallelRobot:
    """A tendon-driven parallel continuum robot (GVS legs, rigid platform), or a single continuum
    robot (``single``: one leg, its tip frame the "platform"), sized from its robot file
    (:class:`pcr_core.config.RobotConfig`): ``n_legs`` legs, ``n_tensions`` tensions named
    ``tension_names``, per-tendon ``tension_bounds``; ``platform_joint`` "spherical" or "fixed" (a
    single robot: "fixed"), ``joint_size`` 3 or 6 unknowns per joint (see the module docstring).

    The entry points, each kept for the callers named:

    - users (CLI, nodes, plant, learning, benchmarks): :meth:`solve` (one tension vector, an
      :class:`Equilibrium`), :meth:`solve_batch` (many, a :class:`BatchEquilibrium`),
      :meth:`inverse` (tensions for a target), :meth:`sensitivity` (platform d/dT at an
      equilibrium), :meth:`backbones` (leg centrelines for plots and RViz);
    - the inverse (:mod:`pcr_core.inverse`), on the raw :class:`StateSolution` with its
      derivatives: :meth:`solve_state` (one solve from a state), :meth:`solve_states` (a batch, the
      second-order check), :meth:`linearise` (the residual at a state without solving, the tracking
      step), :meth:`retract` (a step on the state), :meth:`equilibrium` (a row as an Equilibrium),
      :meth:`state_sensitivity` (dx/dT from the Jacobians; also the workspace's sensitivities);
    - the residual itself, :meth:`residual` (the workspace map, benchmarks and the derivative tests).
    """

    def __init__(self, config: RobotConfig | None = None, tol: float = 1e-10, max_iter: int = 50):
        self.config = config if config is not None else RobotConfig()
        self.config.validate()
        c = self.config
        legs = c.leg_specs()
        #: platform joints: "spherical" or "fixed"; a single robot (platform: false) is one fixed joint
        #: at the platform centre (its "platform" pose is the tip frame)
        self.single = not c.platform
        self.platform_joint = "fixed" if self.single else c.platform_joint
        #: legs, tensions and their names (tension order: leg-major, each leg's tendon list)
        self.n_legs = len(legs)
        self.tension_names = c.tension_names
        self.n_tensions = len(self.tension_names)
        self.tendons_per_leg = tuple(len(leg.tendons) for leg in legs)
        self._tension_layout = " + ".join(f"{k}" for k in self.tendons_per_leg) + " tendons by leg"
        lo, hi = self.tension_bounds
        uniform = bool(np.all(lo == lo[0]) and np.all(hi == hi[0]))
        self._uniform_bounds = (float(lo[0]), float(hi[0])) if uniform else None
        self.tol, self.max_iter = float(tol), int(max_iter)
        leg0 = legs[0]
        self.basis = StrainBasis.from_mapping(c.orders)
        #: each leg's rod (its own length, section, material and tendons; one basis and quadrature)
        self.rods = tuple(
            RodModel(
                leg.length,
                Material(leg.rod_radius, leg.youngs_modulus, leg.poisson_ratio, leg.density),
                self.basis,
                int(c.n_gauss),
                _straight_offsets(leg.tendons),
                c.gravity,
                paths=_routing(leg),
            )
            for leg in legs
        )
        self.rod = self.rods[0]
        self.material = self.rod.material
        phi = np.deg2rad([leg.base_angle_deg for leg in legs])
        radial = np.stack([np.cos(phi), np.sin(phi), np.zeros(phi.size)], axis=-1)
        self.base_frames = np.tile(np.eye(4), (phi.size, 1, 1))  # (n_legs, 4, 4)
        self.base_frames[:, :3, 0] = radial
        self.base_frames[:, :3, 1] = np.cross([0.0, 0.0, 1.0], radial)
        self.base_frames[:, :3, 3] = np.array([leg.base_radius for leg in legs])[:, None] * radial
        psi = np.deg2rad([leg.platform_angle_deg for leg in legs])
        self.attachments = np.array([leg.platform_radius for leg in legs])[:, None] * np.stack(
            [np.cos(psi), np.sin(psi), np.zeros(psi.size)], axis=-1
        )  # (n_legs, 3) platform frame
        # fixed joints: tip frame i = R R0_i with R0_i the leg's rest orientation (its base frame's
        # rotation); the platform's rest rotation is I, a single robot's its base frame's (R0 = I)
        self.rest_rotation = np.eye(3)
        fixed = self.platform_joint == "fixed"
        if self.single:
            self.attachments = np.zeros((1, 3))
            self.rest_rotation = self.base_frames[0, :3, :3].copy()
            joint_rotations = np.eye(3)[None]
        elif fixed:
            joint_rotations = np.ascontiguousarray(self.base_frames[:, :3, :3])
        else:
            joint_rotations = np.zeros((0, 3, 3))
        self.joint_size = 6 if fixed else 3
        self.gravity = np.asarray(c.gravity, dtype=float)
        self.platform_force = np.asarray(c.external_force, dtype=float) + c.platform_mass * self.gravity
        self.platform_moment = np.asarray(c.external_moment, dtype=float)
        n = self.rod.dof
        self.n_dof = n
        #: the solver state's named slices (see StateLayout)
        self.layout = StateLayout.for_legs(self.n_legs, n, self.joint_size)
        self.nx = self.layout.nx
        EI = self.material.youngs_modulus * self.material.second_moment
        L = self._leg_length = leg0.length
        lengths = np.array([leg.length for leg in legs])
        # joint rows: positions in units of the leg's length, rotation rows (fixed joints) in rad
        joint_scale = np.repeat(1.0 / lengths, 3)
        if fixed:
            joint_scale = np.stack([joint_scale.reshape(-1, 3), np.ones((self.n_legs, 3))], axis=1).ravel()
        self.row_scale = np.concatenate(
            [
                *(1.0 / np.diag(rod.K) for rod in self.rods),
                np.full(3, L**2 / EI),
                np.full(3, L / EI),
                joint_scale,
            ]
        )
        # the platform of straight legs (exact for equal legs with matching base and platform circles:
        # the unloaded equilibrium; else the start of the solves); a single robot's: its straight tip
        rest = np.mean(self.base_frames[:, :3, 3] - self.attachments, axis=0)
        rest[2] = L if np.all(lengths == L) else float(np.mean(lengths))
        if self.single:
            rest = self.base_frames[0, :3, 3] + L * self.base_frames[0, :3, 2]
        self.rest_position = rest
        # the rest rotation vector (base frames turn about z only: angle atan2(R_10, R_00) about z)
        self._rest_phi = np.array([0.0, 0.0, math.atan2(self.rest_rotation[1, 0], self.rest_rotation[0, 0])])
        if fixed:
            _check_fixed_joint_basis(self.rods, self.base_frames, self.single)
        specs = c.tendon_specs
        nt = max(max(self.tendons_per_leg), 1)
        offsets = np.zeros((self.n_legs, self.rod.n_points, nt, 6))
        for i, rod in enumerate(self.rods):
            offsets[i, :, : rod.paths.shape[1]] = rod.paths
        #: the compiled kernels' model (pcr_core.chain_kernels.ChainModel, views of kernel_arrays) and
        #: its packed arrays, what the compiled entry points take (model_arrays)
        self.kernel_model, self.kernel_arrays = model_arrays(
            ChainModel(
                base_frames=self.base_frames,
                attachments=np.ascontiguousarray(self.attachments),
                f_ext=self.platform_force,
                m_ext=self.platform_moment,
                h=np.ascontiguousarray([rod.h for rod in self.rods]),
                phi1=self.rod.phi1,
                phi2=self.rod.phi2,
                phi=self.rod.phi,
                phiW=np.ascontiguousarray([rod.phiW for rod in self.rods]),
                K=np.ascontiguousarray([rod.K for rod in self.rods]),
                offsets=offsets,
                weights=np.ascontiguousarray([rod.weights for rod in self.rods]),
                distal=np.ascontiguousarray(self.rod.distal, dtype=float),
                tension_start=np.concatenate([[0], np.cumsum(self.tendons_per_leg)]).astype(np.int64),
                tension_gain=np.array([t.tension_gain for t in specs]),
                tension_bias=np.array([t.tension_bias for t in specs]),
                joint_rotations=joint_rotations,
                strain_rows=basis_rows(self.rod.phi, self.rod.phi1, self.rod.phi2),
            )
        )
        #: where solve_one's output array holds x, r, dr/dx, dr/dT and R ((slice, shape) each)
        self._solve_parts = solve_one_parts(self.nx, self.n_tensions)
        km = self.kernel_model  # the robot's loads and frames are the kernel's (the same arrays)
        self.base_frames, self.platform_force, self.platform_moment = km.base_frames, km.f_ext, km.m_ext
        # load the compiled single-solve kernels now (from numba's disk cache, once per process) so
        # that the first solve's time is the solve's
        _batched_newton(self, self._guess_states(None, 1), np.zeros((1, self.n_tensions)))

    # ------------------------------------------------------------------ construction / info
    @classmethod
    def from_preset(cls, name: str = "accurate", **kwargs) -> "ParallelRobot":
        return cls(RobotConfig.from_preset(name), **kwargs)

    @classmethod
    def from_file(cls, path, **kwargs) -> "ParallelRobot":
        return cls(RobotConfig.from_file(path), **kwargs)

    @property
    def leg_length(self) -> float:
        """The (first) leg's length, m: the length scale of the solver's rows and of the inverse."""
        return self._leg_length

    @property
    def tension_bounds(self):
        """(lower (M,), upper (M,)) per-tendon tension bounds in N (read-only arrays, built once)."""
        b = self.__dict__.get("_tension_bounds")
        if b is None:
            specs = self.config.tendon_specs
            b = tuple(np.array([float(getattr(t, k)) for t in specs]) for k in ("tension_min", "tension_max"))
            for a in b:
                a.setflags(write=False)
            self._tension_bounds = b
        return b

    def fingerprint(self) -> str:
        return self.config.fingerprint()

    def describe(self) -> dict:
        m = self.material
        return {
            "config": self.config.to_dict(),
            "fingerprint": self.fingerprint(),
            "derived": {
                "shear_modulus_pa": m.shear_modulus,
                "ei_nm2": m.youngs_modulus * m.second_moment,
                "ea_n": m.youngs_modulus * m.area,
                "gi_x_nm2": m.shear_modulus * 2 * m.second_moment,
                "dof_per_leg": self.n_dof,
                "dof_total": self.n_legs * self.n_dof + 6,
                "unknowns": self.nx,
                "quadrature_points": int(self.config.n_gauss),
                "rest_position_m": self.rest_position.tolist(),
            },
            "tension_order": list(self.tension_names),
        }

    def __getstate__(self):
        return {"config": self.config, "tol": self.tol, "max_iter": self.max_iter}

    def __setstate__(self, state):
        self.__init__(state["config"], tol=state["tol"], max_iter=state["max_iter"])

    # ------------------------------------------------------------------ input checks
    def check_tensions(self, tensions, batch: bool = False) -> np.ndarray:
        """Validate tensions (M,) or (N, M) in N (M = n_tensions); raise PCRInputError (nothing changes)
        if bad."""
        ub = self._uniform_bounds
        if not batch and ub is not None and type(tensions) is np.ndarray and tensions.ndim == 1:
            # the control loop's case, decided on Python floats: finite and in the bounds (else the
            # checks below, which clip or raise)
            t = tensions.tolist()
            ok = tensions.dtype is _F64 and len(t) == self.n_tensions
            if ok and ub[0] <= min(t) and max(t) <= ub[1] and math.isfinite(sum(t)):
                return tensions.copy()
        if type(tensions) is np.ndarray and tensions.dtype == np.float64:
            T = tensions.copy()
        elif np.iscomplexobj(tensions):
            raise PCRInputError("tensions must be real numbers")
        else:
            try:
                T = np.array(tensions, dtype=float)
            except (TypeError, ValueError) as exc:
                raise PCRInputError(f"tensions must be numbers: {exc}") from exc
        m = self.n_tensions
        if batch:
            if T.ndim != 2 or T.shape[1] != m:
                raise PCRInputError(f"tensions must have shape (N, {m}), got {T.shape}")
            if T.shape[0] == 0:
                return T
        elif T.shape != (m,):
            raise PCRInputError(f"expected {m} tensions ({self._tension_layout}), got shape {T.shape}")
        if batch:
            t_min, t_max = T.min(), T.max()
            finite = np.isfinite(t_min) and np.isfinite(t_max)  # NaN propagates to min/max
        else:  # a few numbers: Python floats are faster
            t = T.tolist()
            t_min, t_max, finite = min(t), max(t), math.isfinite(sum(t))
        if not finite and not np.all(np.isfinite(T)):
            raise PCRInputError("tensions contain NaN or inf")
        if self._uniform_bounds is not None:
            lo, hi = self._uniform_bounds
            eps = 1e-9 * max(1.0, hi)
            if t_min < lo - eps or t_max > hi + eps:
                raise PCRInputError(
                    f"tensions must lie in [{lo}, {hi}] N; got min {t_min:.6g}, max {t_max:.6g}"
                )
            if t_min < lo or t_max > hi:
                np.clip(T, lo, hi, out=T)
            return T
        lo, hi = self.tension_bounds
        eps = 1e-9 * np.maximum(1.0, hi)
        bad = (T < lo - eps) | (T > hi + eps)
        if np.any(bad):
            idx = np.argwhere(bad)[0]
            j = int(idx[-1])
            raise PCRInputError(
                f"tension {self.tension_names[j]} must lie in [{lo[j]}, {hi[j]}] N; got {T[tuple(idx)]:.6g}"
            )
        np.clip(T, lo, hi, out=T)
        return T

    def _guess_states(self, guess, N: int) -> np.ndarray:
        if guess is None:
            x = np.zeros((N, self.nx))
            x[:, self.layout.p] = self.rest_position
            if self.single:
                x[:, self.layout.r] = self._rest_phi
            return x
        if isinstance(guess, Equilibrium):
            guess = guess.state
        elif isinstance(guess, StateSolution):
            guess = guess.x
        elif isinstance(guess, BatchEquilibrium):
            guess = guess.states
        g = np.array(guess, dtype=float)
        if g.ndim == 1:
            g = np.broadcast_to(g, (N, g.size)).copy()
        if g.shape != (N, self.nx) or not np.all(np.isfinite(g)):
            raise PCRInputError(
                f"guess must be an Equilibrium or a finite state of shape ({self.nx},) "
                f"or ({N}, {self.nx}); got {g.shape}"
            )
        return g

    # ------------------------------------------------------------------ residual
    def unpack(self, x: np.ndarray):
        """State (N, nx) -> q (N, legs, n), p (N, 3), R (N, 3, 3), lambda (N, legs, joint_size)
        (each joint's force, then for fixed joints its moment)."""
        N = x.shape[0]
        L = self.layout
        return (
            x[:, L.q].reshape(N, self.n_legs, self.n_dof),
            x[:, L.p],
            so3_exp(x[:, L.r]),
            x[:, L.l].reshape(N, self.n_legs, self.joint_size),
        )

    def residual(self, x: np.ndarray, tensions: np.ndarray, jacobian: bool = True):
        """Unscaled residual (N, nx), Jacobian (N, nx, nx) and tension derivative (N, nx, M).

        x (N, nx) states, tensions (N, M) N (M = ``n_tensions``; dr/dT is taken in the commanded
        tensions, before each tendon's gain and bias). The Jacobian is with respect to the step coordinates
        (the rotation as a world-frame increment), see :meth:`retract`.
        """
        x = np.ascontiguousarray(x, dtype=float)
        N = x.shape[0]
        r = np.empty((N, self.nx))
        jac = np.empty((N, self.nx, self.nx))
        dT = np.empty((N, self.nx, self.n_tensions))
        kernel = _chain_parallel if self.n_legs * N >= PARALLEL_MIN_RODS else _chain_serial
        kernel(x, np.ascontiguousarray(tensions, dtype=float), self.kernel_arrays, r, jac, dT, bool(jacobian))
        return (r, jac, dT) if jacobian else (r, None, None)

    def retract(self, x: np.ndarray, dx: np.ndarray, alpha: np.ndarray) -> np.ndarray:
        """Apply steps: ``x + alpha dx``, the rotation updated as R <- exp(skew(alpha dtheta)) R."""
        out = np.empty_like(x)
        _retract_kernel(
            np.ascontiguousarray(x),
            np.ascontiguousarray(dx),
            np.ascontiguousarray(alpha),
            self.layout.r.start,
            self.n_dof,
            self.kernel_model.offsets.shape[2],
            self.rod.n_points,
            out,
        )
        return out

    # ------------------------------------------------------------------ public solves
    def solve(self, tensions, guess=None, raise_on_failure: bool = False) -> Equilibrium:
        """Equilibrium for one tension vector (n_tensions,) in N; warm-starts from ``guess`` if given.

        Without a guess the solve starts from the straight rest state. Non-convergence is reported
        in ``converged`` (or raised as ConvergenceError with ``raise_on_failure``).
        """
        T = self.check_tensions(tensions)
        t0 = time.perf_counter()
        out, conv, it, norm = self._solve_one(T, guess, exact=False)
        (sx, _), _, (sj, shj), (sd, shd), (sr, _) = self._solve_parts
        x, jac, dT, R = out[sx], out[sj].reshape(shj), out[sd].reshape(shd), out[sr].reshape(3, 3)
        L = self.layout
        forces, moments = L.tip_loads(x)
        eq = Equilibrium(
            T,
            x[L.p].copy(),
            R,
            forces,
            bool(conv),
            int(it),
            float(norm),
            x,
            time.perf_counter() - t0,
            jac,
            dT,
            moments,
        )
        if raise_on_failure and not eq.converged:
            raise ConvergenceError(
                f"equilibrium did not converge in {eq.iterations} iterations "
                f"(residual {eq.residual_norm:.3g})",
                eq,
            )
        return eq

    def solve_batch(self, tensions, guess=None, chunk: int = BATCH_CHUNK) -> BatchEquilibrium:
        """Equilibria for tensions (N, n_tensions), vectorised over the batch (single process)."""
        T = self.check_tensions(tensions, batch=True)
        N = T.shape[0]
        x0 = self._guess_states(guess, N)
        t0 = time.perf_counter()
        parts = [
            _batched_newton(self, x0[i : i + chunk], T[i : i + chunk], jacobians=False)
            for i in range(0, N, chunk)
        ]
        if not parts:  # an empty batch
            parts = [_batched_newton(self, x0, T, jacobians=False)]
        elapsed = time.perf_counter() - t0
        res = _concat(parts)
        return self._equilibria(res, elapsed)

    def solve_state(self, tensions, state=None) -> "StateSolution":
        """Compiled solve of one tension vector (n_tensions,) N from a solver state (nx,) (or an Equilibrium,
        or None: the straight rest state); the raw solution with its derivatives (one row).

        This is the statics' interface for the inverse: see :class:`StateSolution` and
        :attr:`layout` for what the rows hold."""
        T = self.check_tensions(tensions)
        out, conv, it, norm = self._solve_one(T, state, exact=True)
        (sx, _), _, (sj, shj), (sd, shd), _ = self._solve_parts
        x, jac, dT = out[sx], out[sj].reshape(shj), out[sd].reshape(shd)
        return StateSolution(
            x[None],
            np.array([conv]),
            np.array([it], dtype=np.int64),
            np.array([norm]),
            jac[None],
            dT[None],
            T[None],
        )

    def _solve_one(self, T, guess, exact: bool):
        """One compiled solve (:func:`pcr_core.chain_kernels.solve_one`: (out, converged, iterations,
        norm), ``out``'s parts at ``_solve_parts``; ``exact``: the
        Jacobians at the solution, else at the final step's start). Warm starts from
        a converged Equilibrium or StateSolution (which carry their Jacobians) begin at the
        first-order predictor; if that run fails, the plain warm start is retried."""
        args = (self.kernel_arrays, self.row_scale, self.layout.r.start, self.tol, self.max_iter)
        if isinstance(guess, Equilibrium) and guess.jacobian is not None and guess.converged:
            x0, predict = guess.state, (guess.tensions, guess.jacobian, guess.tension_jacobian)
        elif isinstance(guess, StateSolution) and guess.converged[0] and guess.jacobian is not None:
            x0, predict = guess.x[0], (guess.tensions[0], guess.jacobian[0], guess.tension_jacobian[0])
        else:
            x0, predict = self._guess_states(guess, 1)[0], None
        if predict is not None:
            c = np.ascontiguousarray
            x0 = c(x0, dtype=float)
            Tp, Jp, Dp = predict
            out = solve_one(
                x0, T, *args, True, c(Tp, dtype=float), c(Jp, dtype=float), c(Dp, dtype=float), exact
            )
            if out[1]:
                return out
        return solve_one(
            np.ascontiguousarray(x0, dtype=float), T, *args, False, T, _NO_JACOBIAN, _NO_JACOBIAN, exact
        )

    def solve_states(self, tensions, states) -> "StateSolution":
        """Compiled solves of tensions (N, n_tensions) N from states (N, nx) (or one state (nx,) for all);
        in parallel on all cores for large batches. See :meth:`solve_state`."""
        T = self.check_tensions(tensions, batch=True)
        return _batched_newton(self, self._guess_states(states, T.shape[0]), T)

    def linearise(self, state, tensions) -> "StateSolution":
        """The residual and its derivatives at a state (nx,) and tensions (n_tensions,) N, without solving:
        a one-row StateSolution (iterations 0, ``converged`` if max |scaled r| <= tol, ``residual``
        set). For methods that move state and tensions together (the tracking inverse)."""
        x = np.array(state, dtype=float).reshape(1, -1)
        T = np.array(tensions, dtype=float).reshape(1, -1)
        nx = self.nx
        m = self.n_tensions
        r, jac, dT = np.empty((1, nx)), np.empty((1, nx, nx)), np.empty((1, nx, m))
        XA = np.empty((1, nx, m + 1))
        norm = _linearise_kernel(x[0], T[0], self.kernel_arrays, self.row_scale, r[0], jac[0], dT[0], XA[0])
        return StateSolution(
            x,
            np.array([norm <= self.tol]),
            np.zeros(1, dtype=np.int64),
            np.array([norm]),
            jac,
            dT,
            T,
            r,
            XA[:, :, :m],
            XA[:, :, m],
            self.kernel_model,
        )

    def equilibrium(self, sol: "StateSolution", i: int = 0, solve_time_s: float = 0.0) -> Equilibrium:
        """The Equilibrium of row i of a :class:`StateSolution` (``solve_time_s``: its solve time)."""
        x = sol.x[i]
        L = self.layout
        R = np.empty((1, 3, 3))
        so3_exp_batch(sol.x[i : i + 1, L.r], R)
        forces, moments = L.tip_loads(x)
        return Equilibrium(
            sol.tensions[i].copy(),
            x[L.p].copy(),
            R[0],
            forces,
            bool(sol.converged[i]),
            int(sol.iterations[i]),
            float(sol.residual_norm[i]),
            x.copy(),
            solve_time_s,
            sol.jacobian[i],
            sol.tension_jacobian[i],
            moments,
        )

    def _equilibria(self, res, elapsed) -> BatchEquilibrium:
        x = res.x
        N = x.shape[0]
        L = self.layout
        R = np.empty((N, 3, 3))
        so3_exp_batch(np.ascontiguousarray(x[:, L.r]), R)
        forces, moments = L.tip_loads(x)
        return BatchEquilibrium(
            res.tensions.copy(),
            x[:, L.p].copy(),
            R,
            forces,
            res.converged.copy(),
            res.iterations.copy(),
            res.residual_norm.copy(),
            x.copy(),
            elapsed,
            moments,
        )

    def state_sensitivity(self, jacobian: np.ndarray, tension_jacobian: np.ndarray) -> np.ndarray:
        """d(state)/d(tensions) (nx, M) or (N, nx, M) by the implicit function theorem: -J^-1 dr/dT
        (block-condensed, see pcr_core.block_solve)."""
        return _sensitivity(jacobian, tension_jacobian, self.kernel_arrays)

    def sensitivity(self, eq: Equilibrium):
        """Platform sensitivities at an equilibrium: d(position)/dT (3, M) in m/N and
        d(rotation)/dT (3, M) in rad/N (world-frame rotation increments)."""
        _, jac, dT = self.residual(eq.state[None], eq.tensions[None])
        dx = self.state_sensitivity(jac[0], dT[0])
        return dx[self.layout.p], dx[self.layout.r]

    def inverse(self, target, guess=None, orientation=None, max_time=None, **options):
        """Tensions that put the platform on ``target`` (3,) m (and, if given, at ``orientation``:
        a rotation (3, 3) or a quaternion (x, y, z, w)) with least effort, within ``max_time`` s;
        see :func:`pcr_core.inverse.solve_inverse` for the options and the result."""
        return _solve_inverse()(
            self, target, guess=guess, orientation=orientation, max_time=max_time, **options
        )

    def backbones(self, eq, n_points: int = 20) -> np.ndarray:
        """Leg centrelines (legs, n_points, 3), m, base frame, base to tip, for plots and RViz."""
        state = eq.state if isinstance(eq, Equilibrium) else np.asarray(eq, dtype=float)
        q = state[self.layout.q].reshape(self.n_legs, self.n_dof)
        return np.stack(
            [
                rod.backbone(q[i], self.base_frames[i], max(2, int(n_points)))
                for i, rod in enumerate(self.rods)
            ]
        )


@dataclass
class StateSolution:
    """Output of the compiled Newton solver for N configurations (row i: ``tensions[i]``).

    The state rows follow :class:`StateLayout`; the Jacobians are those of the unscaled residual
    (see the module docstring) at the solution, with respect to the step coordinates (the
    rotation as a world-frame increment), so that ``sensitivity(i)`` is d(state)/d(tensions).
    """

    x: np.ndarray  # (N, nx) states
    converged: np.ndarray  # (N,) bool
    iterations: np.ndarray  # (N,) Newton steps
    residual_norm: np.ndarray  # (N,) max |scaled residual|
    jacobian: np.ndarray  # (N, nx, nx) dr/dx at the solution
    tension_jacobian: np.ndarray  # (N, nx, M) dr/dT at the solution
    tensions: np.ndarray  # (N, M) N
    residual: np.ndarray = None  # (N, nx) unscaled residual (set by ParallelRobot.linearise)
    state_tension_sensitivity: np.ndarray = None  # (N, nx, M) dx/dT = -J^-1 dr/dT (linearise)
    newton_step: np.ndarray = None  # (N, nx) -J^-1 r (linearise)
    model: tuple = None  # the robot's kernel_model (its block structure, for sensitivity)

    def __len__(self):
        return self.x.shape[0]

    def sensitivity(self, i: int = 0) -> np.ndarray:
        """d(state)/d(tensions) (nx, M) of row i (implicit function theorem: -J^-1 dr/dT)."""
        if self.state_tension_sensitivity is not None:
            return self.state_tension_sensitivity[i]
        if self.model is None:
            return -np.linalg.solve(self.jacobian[i], self.tension_jacobian[i])
        return _sensitivity(self.jacobian[i], self.tension_jacobian[i], self.model)


def _sensitivity(jacobian, tension_jacobian, model) -> np.ndarray:
    """-J^-1 dr/dT (nx, M) or (N, nx, M) (``_sensitivities``) for a ChainModel or its model_arrays."""
    J = np.ascontiguousarray(jacobian, dtype=float)
    D = np.ascontiguousarray(tension_jacobian, dtype=float)
    single = J.ndim == 2
    J, D = (J[None], D[None]) if single else (J, D)
    out = np.empty(D.shape)
    _sensitivities(J, D, packed_arrays(model), out)
    return out[0] if single else out


@functools.cache
def _solve_inverse():
    """:func:`pcr_core.inverse.solve_inverse`, imported on the first inverse (the statics load without
    the inverse's quadprog) and kept: an import statement in ``inverse`` would run on every query."""
    from pcr_core.inverse import solve_inverse

    return solve_inverse


def _check_fixed_joint_basis(rods, base_frames, single: bool) -> None:
    """Refuse (one line) fixed platform joints on legs whose strain basis cannot move the tip in all
    six directions (rank of the straight leg's tip Jacobian < 6): the clamped platform would then be
    statically indeterminate (a singular Jacobian). A single robot's free tip needs no such check."""
    if single:
        return
    for i, rod in enumerate(rods):
        _, J = rod.kinematics(np.zeros(rod.dof), base_frames[i])
        rank = int(np.linalg.matrix_rank(J[-1], tol=1e-9 * max(1.0, np.abs(J[-1]).max())))
        if rank < 6:
            raise PCRInputError(
                f"fixed platform joints need legs whose strains can move the tip in all 6 directions; "
                f"leg {i}'s basis (orders) moves it in {rank}: give every strain mode an order "
                "(e.g. the accurate orders) or use platform_joint: spherical"
            )


def _routing(leg):
    """None for a leg of straight tendons (RodModel's straight paths), else the function of X that
    gives its tendons' paths (pcr_core.rod.tendon_paths)."""
    if all(t.straight for t in leg.tendons) or not leg.tendons:
        return None
    ts = leg.tendons

    def paths(X):
        return tendon_paths(
            X,
            leg.length,
            [t.angle_deg for t in ts],
            [t.offset for t in ts],
            [t.tip_offset for t in ts],
            [t.helix_turns for t in ts],
        )

    return paths


def _straight_offsets(tendons) -> np.ndarray:
    """Body-frame offsets (nt, 3) of straight tendons (offset at angle_deg from body x about body z)."""
    if not tendons:
        return np.zeros((0, 3))
    psi = np.deg2rad([t.angle_deg for t in tendons])
    rho = np.array([t.offset for t in tendons])
    return np.stack([rho * np.cos(psi), rho * np.sin(psi), np.zeros_like(psi)], axis=-1)


#: placeholder predictor Jacobians of a solve without predictor (never read)
_NO_JACOBIAN = np.zeros((1, 1))


def _batched_newton(
    robot: ParallelRobot, x0: np.ndarray, T: np.ndarray, predict=None, jacobians: bool = True
) -> StateSolution:
    """Newton on every configuration (compiled; in parallel for large batches).

    ``predict``: None or (T_prev (N, M), J_prev (N, nx, nx), dr/dT_prev (N, nx, M)) of the
    equilibria x0: the start is then the first-order prediction x0 + dx/dT (T - T_prev).
    Without ``jacobians`` the result's Jacobians are None (nothing of size N x nx x nx is written)."""
    N = x0.shape[0]
    nx = robot.nx
    X = np.array(x0, dtype=float, order="C", copy=True)
    R = np.empty_like(X)
    rows = N if jacobians else 1
    JAC = np.empty((rows, nx, nx))
    DT = np.empty((rows, nx, robot.n_tensions))
    conv = np.zeros(N, dtype=np.bool_)
    iters = np.zeros(N, dtype=np.int64)
    norms = np.zeros(N)
    T = np.ascontiguousarray(T, dtype=float)
    if predict is None:
        Tp, Jp, Dp, use = T, JAC, DT, False
    else:
        Tp, Jp, Dp = (np.ascontiguousarray(a, dtype=float) for a in predict)
        use = True
    args = (
        X,
        T,
        robot.kernel_arrays,
        robot.row_scale,
        robot.layout.r.start,
        robot.tol,
        robot.max_iter,
        R,
        JAC,
        DT,
        conv,
        iters,
        norms,
        use,
        Tp,
        Jp,
        Dp,
        jacobians,
    )
    if robot.n_legs * N < PARALLEL_MIN_RODS:
        _solve_serial(*args)
    else:
        # work items handed out one at a time: the iteration counts differ, and a static split idles
        # the thread that drew the easy half
        previous = numba.set_parallel_chunksize(1)
        try:
            _solve_parallel(*args)
        finally:
            numba.set_parallel_chunksize(previous)
    if not jacobians:
        JAC = DT = None
    return StateSolution(X, conv, iters, norms, JAC, DT, T, model=robot.kernel_model)


def _concat(parts) -> StateSolution:
    def join(f):
        rows = [getattr(p, f) for p in parts]
        return None if rows[0] is None else np.concatenate(rows)

    return StateSolution(
        *(
            join(f)
            for f in (
                "x",
                "converged",
                "iterations",
                "residual_norm",
                "jacobian",
                "tension_jacobian",
                "tensions",
            )
        ),
        model=parts[0].model,
    )


# ---------------------------------------------------------------------- compiled helpers
@njit(cache=True)
def _sensitivities(JAC, DT, arrays, out):
    """out[i] = -JAC[i]^-1 DT[i] (N, nx, k), block-condensed (one factorisation per row; the dense LU
    if a block is singular); the first M columns are the tension derivative, solved leg by leg
    (block_solve_tensions). ``arrays``: the robot's model_arrays."""
    model = chain_model(arrays)
    n_legs, n, _, _, m = model_sizes(model)
    nx = JAC.shape[1]
    bws = block_workspace(n, n_legs, joint_size(model))
    b, dx = np.empty(nx), np.empty(nx)
    for i in range(JAC.shape[0]):
        if not block_factor(JAC[i], n, n_legs, bws):
            out[i] = -np.linalg.solve(JAC[i], DT[i])
        else:
            j0 = 0
            if DT.shape[2] >= m:  # the tension derivative: leg-local columns
                block_solve_tensions(JAC[i], n, n_legs, model.tension_start, bws, DT[i, :, :m], out[i, :, :m])
                j0 = m
            for j in range(j0, DT.shape[2]):
                for a in range(nx):
                    b[a] = -DT[i, a, j]
                block_solve(JAC[i], n, n_legs, bws, b, dx)
                for a in range(nx):
                    out[i, a, j] = dx[a]


@njit(cache=True)
def _linearise_kernel(x, T, arrays, scale, r, jac, dT, XA):
    """Residual and Jacobians at (x, T), and XA = -jac^-1 [dT, r] (nx, M + 1); returns max |scaled r|.
    ``arrays``: the robot's model_arrays."""
    model = chain_model(arrays)
    _, n, nt, P, m = model_sizes(model)
    chain_eval(x, T, model, r, jac, dT, True, model_workspace(model))
    nx = x.size
    D = np.empty((1, nx, m + 1))
    for a in range(nx):
        for j in range(m):
            D[0, a, j] = dT[a, j]
        D[0, a, m] = r[a]
    out = np.empty((1, nx, m + 1))
    J = np.empty((1, nx, nx))
    J[0] = jac
    _sensitivities(J, D, arrays, out)
    XA[:, :] = out[0]
    return max_abs_scaled(r, scale)
