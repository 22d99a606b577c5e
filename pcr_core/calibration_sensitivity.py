"""The model poses of a recording's tensions and their exact parameter sensitivities.

For parameters p (:mod:`pcr_core.calibration_params`) the equilibrium state x(p) of each commanded
tension vector satisfies R(x, T; p) = 0 (:meth:`pcr_core.closed_chain.ParallelRobot.residual`), so by
the implicit function theorem ``dx/dp = -(dR/dx)^-1 dR/dp``, solved with the statics' block
factorisation (:meth:`ParallelRobot.state_sensitivity`, as the tension sensitivities). ``dR/dp`` at
the fixed state is exact: from the tension derivative for the tension model (applied tension =
gain x command + bias, so dR/d bias_k = dR/dT_k / gain_k and dR/d gain_k = dR/dT_k T_k / gain_k),
in closed form for E (the leg rows K q, K proportional to E) and the platform mass (its weight in
the platform force rows), else the central difference of the residual of the robot with the
parameter moved (exact for the parameters the residual is linear in, such as gravity and density;
second order in the step for the geometry). Positions are m (base frame), rotations world-frame
increments (rad).
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np

from pcr_core.calibration_params import apply
from pcr_core.errors import PCRInputError

#: relative step (of each parameter's scale) of the residual's central difference
FD_STEP = 1e-3


class PoseModel:
    """Equilibria of fixed commanded tensions (n, M) N for parameter values; warm-started along the
    recording on the first solve, then from the previous solution moved by its first-order change
    (dx/dp dp), all samples in one compiled batch (in parallel on all cores for large batches)."""

    def __init__(self, config, params, tensions, progress: bool = False):
        self.config = config
        self.params = list(params)
        self.tensions = np.ascontiguousarray(tensions, dtype=float)
        self.progress = progress
        self._robots: OrderedDict = OrderedDict()
        self._last = None  # (values, states, dxdp or None)

    # ------------------------------------------------------------------ robots
    def robot(self, values):
        """The ParallelRobot with the parameters at ``values`` (a few kept)."""
        from pcr_core.closed_chain import ParallelRobot

        key = tuple(float(v) for v in values)
        r = self._robots.get(key)
        if r is None:
            r = ParallelRobot(apply(self.config, self.params, key))
            self._robots[key] = r
            while len(self._robots) > 8:
                self._robots.popitem(last=False)
        else:
            self._robots.move_to_end(key)
        return r

    # ------------------------------------------------------------------ solves
    def solve(self, values):
        """States (n, nx) and converged (n,) at ``values``."""
        values = np.asarray(values, dtype=float)
        robot = self.robot(values)
        T = self.tensions
        if self._last is None:
            states, conv = self._solve_along(robot, T)
        else:
            v0, x0, dxdp = self._last
            guess = x0
            if dxdp is not None:
                guess = robot.retract(x0, np.einsum("nxp,p->nx", dxdp, values - v0), np.ones(len(T)))
            sol = robot.solve_states(T, guess)
            states, conv = sol.x, sol.converged.copy()
            if not conv.all():  # the plain warm start, then the rest state, for the failures
                for start in (x0, None):
                    bad = np.flatnonzero(~conv)
                    if bad.size == 0:
                        break
                    g = None if start is None else start[bad]
                    retry = robot.solve_states(T[bad], g)
                    states[bad[retry.converged]] = retry.x[retry.converged]
                    conv[bad] = retry.converged
        self._last = (values.copy(), states.copy(), None)
        return states, conv

    def _solve_along(self, robot, T):
        """Solve the samples in recording order, each from the previous one's solution."""
        n = len(T)
        states = np.empty((n, robot.nx))
        conv = np.zeros(n, dtype=bool)
        prev = None
        rows = range(n)
        if self.progress and n > 200:
            from tqdm import tqdm

            rows = tqdm(rows, desc="model solves", unit="sample", leave=False)
        for i in rows:
            sol = robot.solve_state(T[i], prev)
            if not sol.converged[0]:
                sol = robot.solve_state(T[i], None)
            states[i], conv[i] = sol.x[0], sol.converged[0]
            prev = sol if sol.converged[0] else None
        return states, conv

    # ------------------------------------------------------------------ sensitivities
    def residual_derivative(self, values, states) -> np.ndarray:
        """dR/dp (n, nx, P) of the residual at fixed states (see the module docstring)."""
        values = np.asarray(values, dtype=float)
        robot = self.robot(values)
        T = self.tensions
        _, _, dT = robot.residual(states, T)
        gain = robot.kernel_model.tension_gain
        out = np.empty((len(T), robot.nx, len(self.params)))
        for j, p in enumerate(self.params):
            if p.key == "tension_bias":
                cols = range(len(gain)) if p.index is None else [p.index]
                out[:, :, j] = sum(dT[:, :, k] / gain[k] for k in cols)
            elif p.key == "tension_gain":
                cols = range(len(gain)) if p.index is None else [p.index]
                out[:, :, j] = sum(dT[:, :, k] * (T[:, k] / gain[k])[:, None] for k in cols)
            elif p.key == "youngs_modulus":  # the leg rows K q_i, with K proportional to E (and G)
                L = robot.layout
                out[:, :, j] = 0.0
                for i in range(robot.n_legs) if p.index is None else [p.index]:
                    q = states[:, L.leg(i)]
                    E = robot.rods[i].material.youngs_modulus
                    out[:, L.leg(i), j] = q @ robot.kernel_model.K[i].T / E
            elif p.key == "platform_mass":  # the platform force rows: -sum lambda + f_ext + m g
                out[:, :, j] = 0.0
                out[:, robot.layout.p, j] = robot.gravity
            else:
                h = FD_STEP * p.scale
                up, down = values.copy(), values.copy()
                up[j] += h
                down[j] -= h
                try:
                    r_up = self.robot(up).residual(states, T, jacobian=False)[0]
                    r_dn = self.robot(down).residual(states, T, jacobian=False)[0]
                except PCRInputError:  # at a bound of the robot's validity: the one-sided difference
                    r0 = robot.residual(states, T, jacobian=False)[0]
                    try:
                        r_up, r_dn, h = self.robot(up).residual(states, T, jacobian=False)[0], r0, h / 2
                    except PCRInputError:
                        r_up, r_dn, h = r0, self.robot(down).residual(states, T, jacobian=False)[0], h / 2
                out[:, :, j] = (r_up - r_dn) / (2 * h)
        return out

    def state_sensitivity(self, values, states) -> np.ndarray:
        """dx/dp (n, nx, P): -(dR/dx)^-1 dR/dp with the statics' block solve."""
        values = np.asarray(values, dtype=float)
        robot = self.robot(values)
        _, jac, dT = robot.residual(states, self.tensions)
        D = self.residual_derivative(values, states)
        M = dT.shape[2]
        dx = robot.state_sensitivity(jac, np.concatenate([dT, D], axis=2))[:, :, M:]
        if self._last is not None and np.array_equal(self._last[0], values):
            self._last = (self._last[0], self._last[1], dx)
        return dx

    def poses(self, values, states):
        """Positions (n, 3) m and rotation matrices (n, 3, 3) of states."""
        from pcr_core.lie import so3_exp

        L = self.robot(values).layout
        return states[:, L.p].copy(), so3_exp(states[:, L.r])

    def pose_sensitivity(self, values, states):
        """d(position)/dp (n, 3, P) m per parameter unit and d(rotation)/dp (n, 3, P) rad per unit
        (world-frame increments)."""
        L = self.robot(values).layout
        dx = self.state_sensitivity(values, states)
        return dx[:, L.p, :], dx[:, L.r, :]


def rotation_error(R_model, R_meas) -> np.ndarray:
    """log(R_model R_meas^T) (n, 3) rad: the world-frame rotation from the measured to the model."""
    from pcr_core.lie import so3_log

    return so3_log(R_model @ np.swapaxes(R_meas, 1, 2))


def left_jacobian_inverse(e) -> np.ndarray:
    """J_l^-1(e) (n, 3, 3): d log(exp(d) exp(e)) / dd at d = 0, for rotation vectors e (n, 3)."""
    from pcr_core.lie import skew

    th = np.linalg.norm(e, axis=1)
    S = skew(e)
    small = th < 1e-6
    ths = np.where(small, 1.0, th)
    c = np.where(small, 1.0 / 12.0, 1.0 / ths**2 - (1 + np.cos(ths)) / (2 * ths * np.sin(ths)))
    return np.eye(3)[None] - 0.5 * S + c[:, None, None] * (S @ S)
