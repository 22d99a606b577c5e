"""Balance checks of an equilibrium, summed here in numpy from the loads (not a test module)."""

import numpy as np

from pcr_core.strain_basis import XI_REF


def leg_balance_residuals(robot, eq):
    """Per leg, (K q - sum_k L W_k Phi_k^T F_k, |K q|): F_k the body-frame wrench (moment first) that
    the loads distal to quadrature point k put on that section, summed here from the joint's tip
    wrench (eq.tip_forces, eq.tip_moments), the tendons (-T [d x t; t], t the unit tangent of the
    tendon's path) and the lumped weight. Zero when each section of the leg is in balance."""
    q = eq.state[robot.layout.q].reshape(robot.n_legs, robot.n_dof)
    model = robot.kernel_model
    start = model.tension_start
    applied = model.tension_gain * eq.tensions + model.tension_bias
    out = []
    for i, rod in enumerate(robot.rods):
        g, _ = rod.kinematics(q[i], robot.base_frames[i], jacobian=False)
        T = applied[start[i] : start[i + 1]]
        f, m = eq.tip_forces[i], eq.tip_moments[i]
        p_tip = g[-1, :3, 3]
        kq = rod.K @ q[i]
        r = kq.copy()
        for k in range(1, g.shape[0] - 1):
            R, p = g[k, :3, :3], g[k, :3, 3]
            c = rod.distal[k]
            force = f + c @ rod.weights
            moment = np.cross(p_tip - p, f) + m + (c[:, None] * np.cross(g[:, :3, 3] - p, rod.weights)).sum(0)
            F = np.concatenate([R.T @ moment, R.T @ force])
            xi = rod.phi[k] @ q[i] + XI_REF
            for j in range(T.size):
                d, dd = rod.paths[k, j, :3], rod.paths[k, j, 3:]
                tang = np.cross(xi[:3], d) + xi[3:] + dd
                t = tang / np.linalg.norm(tang)
                F -= T[j] * np.concatenate([np.cross(d, t), t])
            r -= rod.phiW[k] @ F
        out.append((r, float(np.abs(kq).max())))
    return out


def platform_balance(robot, eq):
    """(force, moment) left on the platform: its dead wrench minus the joints' wrenches on the tips
    (-sum f_i + f_ext, -sum ((R a_i) x f_i + m_i) + m_ext), N and N m, base frame."""
    arms = (eq.rotation @ robot.attachments.T).T
    force = robot.platform_force - eq.tip_forces.sum(axis=0)
    moment = robot.platform_moment - (np.cross(arms, eq.tip_forces) + eq.tip_moments).sum(axis=0)
    return force, moment
