"""A picture of any robot from its file: every leg's centreline and tube, every tendon on its path
(straight, converging or helical), the base and the platform, at the equilibrium for given tensions
(``pcr render``), or unloaded (straight legs) for a robot file the statics solver does not take yet.

Geometry (m, base frame): leg i's frames along its centreline are the rod's own kinematics at the
equilibrium (:func:`pcr_core.rod.rod_kinematics`, torsion included); tendon k of leg i is drawn at
``g_i(s) [d_k(s); 1]`` with ``d_k(s)`` its path in the cross-section (:func:`pcr_core.rod.tendon_paths`:
radius ``rho(s)`` and angle ``psi(s)`` about body z).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pcr_core.rod import tendon_paths


@dataclass
class RobotGeometry:
    """What a picture draws (m, base frame): per leg its frames along the centreline, its tendons'
    paths, base point and radius; the platform's attachment points and centre (None: no platform)."""

    frames: list  # per leg (n_points, 4, 4) poses from base to tip
    tendons: list  # per leg (k, n_points, 3) tendon paths
    radii: list  # per leg rod radius (m)
    base: np.ndarray  # (n_legs, 3) leg base points
    platform: np.ndarray | None  # (n_legs, 3) attachment points, None for a single robot
    centre: np.ndarray  # (3,) platform centre, or the tip of a single robot
    loaded: bool  # an equilibrium (True) or the unloaded straight robot (False)

    @property
    def legs(self) -> list:
        """Per leg (n_points, 3) centreline points."""
        return [g[:, :3, 3] for g in self.frames]


def _tendons(leg, frames: np.ndarray) -> np.ndarray:
    """(k, n, 3) paths of ``leg``'s tendons (LegSpec) through its frames (n, 4, 4) at uniform s."""
    ts = leg.tendons
    if not ts:
        return np.zeros((0, frames.shape[0], 3))
    X = np.linspace(0.0, 1.0, frames.shape[0])
    d = tendon_paths(
        X,
        leg.length,
        [t.angle_deg for t in ts],
        [t.offset for t in ts],
        [t.tip_offset for t in ts],
        [t.helix_turns for t in ts],
    )[..., :3]  # (n, k, 3) body frame
    return np.einsum("nij,nkj->kni", frames[:, :3, :3], d) + frames[None, :, :3, 3]


def _base_frames(legs) -> np.ndarray:
    """(n_legs, 4, 4) leg base poses: at base_radius (cos, sin, 0), body x radially out, body z = +z."""
    out = np.tile(np.eye(4), (len(legs), 1, 1))
    for i, leg in enumerate(legs):
        a = np.deg2rad(leg.base_angle_deg)
        radial = np.array([np.cos(a), np.sin(a), 0.0])
        out[i, :3, 0], out[i, :3, 1] = radial, np.cross([0.0, 0.0, 1.0], radial)
        out[i, :3, 3] = leg.base_radius * radial
    return out


def geometry(robot, eq=None, n_points: int = 40) -> RobotGeometry:
    """The picture's geometry of ``robot`` (a ParallelRobot at equilibrium ``eq``, or, with
    ``eq`` None, a RobotConfig or ParallelRobot drawn unloaded: straight legs, platform at rest)."""
    from pcr_core.rod import _zanna_grid, rod_kinematics

    config = getattr(robot, "config", robot)
    legs = config.leg_specs()
    g0 = _base_frames(legs)
    n = max(2, int(n_points))
    frames = []
    if eq is not None:
        state = np.asarray(eq.state, dtype=float)
        q = state[robot.layout.q].reshape(robot.n_legs, robot.n_dof)
        for i, rod in enumerate(robot.rods):
            h, phi1, phi2 = _zanna_grid(rod.basis, np.linspace(0.0, 1.0, n), rod.length)
            g0i = np.ascontiguousarray(robot.base_frames[i])
            g, _ = rod_kinematics(np.ascontiguousarray(q[i]), g0i, h, phi1, phi2, False)
            frames.append(g.copy())
    else:
        for i, leg in enumerate(legs):
            g = np.repeat(g0[i][None], n, axis=0)
            g[:, 2, 3] += np.linspace(0.0, leg.length, n)
            frames.append(g)
    tendons = [_tendons(leg, f) for leg, f in zip(legs, frames)]
    base = g0[:, :3, 3]
    if not config.platform:
        tip = frames[0][-1, :3, 3]
        radii = [leg.rod_radius for leg in legs]
        return RobotGeometry(frames, tendons, radii, base, None, tip, eq is not None)
    psi = np.deg2rad([leg.platform_angle_deg for leg in legs])
    attach = np.array([leg.platform_radius for leg in legs])[:, None] * np.stack(
        [np.cos(psi), np.sin(psi), np.zeros(psi.size)], axis=-1
    )
    if eq is not None:
        p, R = np.asarray(eq.position, float), np.asarray(eq.rotation, float)
    else:  # straight legs: the platform where their tips are, level
        p = np.mean(base - attach, axis=0)
        p[2] = float(np.mean([leg.length for leg in legs]))
        R = np.eye(3)
    return RobotGeometry(
        frames, tendons, [leg.rod_radius for leg in legs], base, p + attach @ R.T, p, eq is not None
    )


def default_tensions(robot) -> np.ndarray:
    """``pcr render``'s default tensions (N): leg 0's first tendon at 6 N, on every other leg i its
    tendon (i mod its count) at 2 N, the rest 0 (the paper robot: 6,0,0,0,2,0,0,0,2, bent towards leg
    0's side); clipped to the robot's tension bounds."""
    T = []
    for i, k in enumerate(robot.tendons_per_leg):
        leg = np.zeros(k)
        if k:
            leg[i % k] = 6.0 if i == 0 else 2.0
        T.append(leg)
    lo, hi = robot.tension_bounds
    return np.clip(np.concatenate(T), lo, hi)


def _ring(pts: np.ndarray) -> np.ndarray:
    """``pts`` (n, 3) ordered by angle about the z axis through their mean, closed (n + 1, 3)."""
    c = pts.mean(axis=0)
    order = np.argsort(np.arctan2(pts[:, 1] - c[1], pts[:, 0] - c[0]))
    return np.vstack([pts[order], pts[order][:1]])


def plot_robot(robot, eq, path, title: str = "", n_points: int = 40) -> Path:
    """PNG of ``robot`` at equilibrium ``eq`` (None: unloaded) (3-D view + top view), lengths in mm."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from pcr_core.figures import pyplot, save_figure

    plt = pyplot()
    geo = geometry(robot, eq, n_points)
    mm = 1e3
    fig = plt.figure(figsize=(11, 5.5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    top = fig.add_subplot(1, 2, 2)
    ring = np.linspace(0.0, 2 * np.pi, 25)
    circle = np.stack([np.cos(ring), np.sin(ring), 0 * ring], axis=1)  # (25, 3) body, unit radius
    first = True
    for frames, tendons, radius in zip(geo.frames, geo.tendons, geo.radii):
        leg = frames[:, :3, 3] * mm
        tube = leg[:, None, :] + np.einsum("nij,kj->nki", frames[:, :3, :3], circle * radius * mm)
        ax.plot_surface(
            tube[..., 0], tube[..., 1], tube[..., 2], color="0.6", alpha=0.28, linewidth=0, shade=True
        )
        for end in (0, -1):
            top.plot(tube[end, :, 0], tube[end, :, 1], color="0.45", lw=1, ls="-" if end else ":")
        for k, tendon in enumerate(tendons * mm):
            kw = dict(color="C3", lw=1.0, label="tendons" if first and k == 0 else None)
            ax.plot(*tendon.T, **kw)
            top.plot(tendon[:, 0], tendon[:, 1], **kw)
        ax.plot(*leg.T, color="0.3", lw=1, ls="--", label="leg centrelines" if first else None)
        first = False
    rings = [(geo.base * mm, "k", "base")]
    if geo.platform is not None:
        rings.append((geo.platform * mm, "C0", "platform"))
    for pts, colour, label in rings:
        if len(pts) >= 3:
            closed = _ring(pts)
            ax.plot(*closed.T, color=colour, lw=2, label=label)
            ax.add_collection3d(Poly3DCollection([closed[:-1]], alpha=0.25, facecolor=colour))
            top.fill(closed[:, 0], closed[:, 1], color=colour, alpha=0.15)
            top.plot(closed[:, 0], closed[:, 1], color=colour, lw=2)
        else:
            ax.scatter(*pts.T, color=colour, s=30, label=label)
            top.scatter(pts[:, 0], pts[:, 1], color=colour, s=30)
    p = geo.centre * mm
    what = "platform" if geo.platform is not None else "tip"
    ax.scatter(*p, color="C0", s=20, label=None if geo.platform is not None else "tip")
    ax.set(xlabel="x [mm]", ylabel="y [mm]", zlabel="z [mm]", title="3-D view (base frame)")
    pts = np.vstack([*(f[:, :3, 3] for f in geo.frames), geo.base]) * mm
    span = max(130.0, 1.1 * float(np.abs(pts[:, :2]).max()) + max(geo.radii) * mm)
    ztop = max(2 * span * 1.2, 1.05 * float(pts[:, 2].max()))
    zlow = min(0.0, 1.05 * float(pts[:, 2].min()))
    ax.set(xlim=(-span, span), ylim=(-span, span), zlim=(zlow, ztop))
    ax.set_box_aspect((1, 1, (ztop - zlow) / (2 * span)))
    ax.view_init(elev=18, azim=-60)
    ax.legend(loc="upper left", fontsize=8)
    state = "" if geo.loaded else " (unloaded)"
    top.set(
        xlabel="x [mm]",
        ylabel="y [mm]",
        title=f"top view: {what} at ({p[0]:.1f}, {p[1]:.1f}, {p[2]:.1f}) mm{state}",
    )
    top.axis("equal")
    top.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    return save_figure(fig, path, dpi=110)
