"""A picture of the robot from the model: the three legs' centrelines, their nine tendons, the base
and the platform, at the equilibrium for given tensions (``pcr render``).

Tendon paths are drawn at their offsets in frames carried along each centreline by parallel
transport of the base frame (torsion-free): exact for the drawing's purpose (the legs barely twist),
not a kinematics result.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _transported_frames(points: np.ndarray, R0: np.ndarray) -> np.ndarray:
    """Frames (n, 3, 3) along a polyline (n, 3): R0 at the first point, each next frame the previous
    one turned by the smallest rotation from the previous tangent to the next."""
    t = np.gradient(points, axis=0)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    frames = [R0]
    for a, b in zip(t[:-1], t[1:]):
        v, c = np.cross(a, b), float(np.dot(a, b))
        K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
        frames.append((np.eye(3) + K + K @ K / (1.0 + c)) @ frames[-1])
    return np.asarray(frames)


def plot_robot(robot, eq, path, title: str = "", n_points: int = 40) -> Path:
    """PNG of ``robot`` at equilibrium ``eq`` (3-D view + top view), lengths in mm."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from pcr_core.figures import pyplot, save_figure

    plt = pyplot()

    legs = robot.backbones(eq, n_points=n_points) * 1e3  # (3, n, 3) mm
    offsets = np.asarray(robot.rod.offsets) * 1e3  # (3 tendons, 3) body
    platform = (np.asarray(eq.position) + robot.attachments @ np.asarray(eq.rotation).T) * 1e3
    base = robot.base_frames[:, :3, 3] * 1e3
    fig = plt.figure(figsize=(11, 5.5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    top = fig.add_subplot(1, 2, 2)
    radius = float(robot.config.rod_radius) * 1e3
    ring = np.linspace(0.0, 2 * np.pi, 25)
    circle = np.stack([np.cos(ring), np.sin(ring), 0 * ring], axis=1) * radius  # (25, 3) body
    for i, leg in enumerate(legs):
        frames = _transported_frames(leg, robot.base_frames[i, :3, :3])
        tube = leg[:, None, :] + np.einsum("nij,kj->nki", frames, circle)  # (n, 25, 3)
        ax.plot_surface(
            tube[..., 0], tube[..., 1], tube[..., 2], color="0.6", alpha=0.28, linewidth=0, shade=True
        )
        for end in (0, -1):
            top.plot(tube[end, :, 0], tube[end, :, 1], color="0.45", lw=1, ls="-" if end else ":")
        for k, d in enumerate(offsets):
            tendon = leg + frames @ d
            kw = dict(color="C3", lw=1.0, label="tendons" if i == k == 0 else None)
            ax.plot(*tendon.T, **kw)
            top.plot(tendon[:, 0], tendon[:, 1], **kw)
        ax.plot(*leg.T, color="0.3", lw=1, ls="--", label="leg centrelines" if i == 0 else None)
    for pts, colour, label in ((base, "k", "base"), (platform, "C0", "platform")):
        ring = np.vstack([pts, pts[:1]])
        ax.plot(*ring.T, color=colour, lw=2, label=label)
        ax.add_collection3d(Poly3DCollection([pts], alpha=0.25, facecolor=colour))
        top.fill(pts[:, 0], pts[:, 1], color=colour, alpha=0.15)
        top.plot(ring[:, 0], ring[:, 1], color=colour, lw=2)
    p = np.asarray(eq.position) * 1e3
    ax.scatter(*p, color="C0", s=20)
    ax.set(xlabel="x [mm]", ylabel="y [mm]", zlabel="z [mm]", title="3-D view (base frame)")
    span = 130.0
    ax.set(xlim=(-span, span), ylim=(-span, span), zlim=(0, 2 * span * 1.2))
    ax.set_box_aspect((1, 1, 1.2))
    ax.view_init(elev=18, azim=-60)
    ax.legend(loc="upper left", fontsize=8)
    top.set(
        xlabel="x [mm]",
        ylabel="y [mm]",
        title=f"top view: platform at ({p[0]:.1f}, {p[1]:.1f}, {p[2]:.1f}) mm",
    )
    top.axis("equal")
    top.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    return save_figure(fig, path, dpi=110)
