"""Pose targets on ROS messages and orientation tracking errors (what the nodes add for full-pose control).

- :func:`pose_target` reads a geometry_msgs/Pose(Stamped) target: position (3,) m and rotation (3, 3);
  a non-finite position, or a quaternion that is non-finite or of zero norm, is a ``BadMessage``; any
  other quaternion is normalised (one above 1 scaled by its largest component first, so a huge finite one
  is too).
- :func:`pose_stamped` builds one (trajectory_node's ``target_pose``).
- :class:`OrientationLog` keeps the orientation error (deg, the angle of R_target^T R) of each measured
  ``platform_pose`` against the latest setpoint and against the setpoint whose stamp it carries, and
  summarises them as ``orientation_*`` keys (absent, never NaN, without samples).
"""

from __future__ import annotations

import math

import numpy as np

from pcr_ros import messages as M
from pcr_ros.trajectories import orientation_error, quaternion_rotation


def pose_target(pose) -> tuple[np.ndarray, np.ndarray]:
    """(position (3,) m, rotation (3, 3)) of a geometry_msgs/Pose; BadMessage if malformed."""
    p = M.point_array(pose.position)
    o = pose.orientation
    q = (o.x, o.y, o.z, o.w)
    scale = max(abs(c) for c in q)
    if math.isfinite(scale) and scale > 1.0:  # a huge finite quaternion: its norm would overflow
        q = tuple(c / scale for c in q)
    try:
        R = quaternion_rotation(q)
    except ValueError as exc:
        raise M.BadMessage(f"orientation: {exc}") from None
    return p, R


def pose_stamped(p: np.ndarray, R: np.ndarray, stamp, frame_id: str):
    """geometry_msgs/PoseStamped of a position (m) and rotation."""
    return M.pose_stamped_msg(p, R, stamp, frame_id)


class OrientationLog:
    """Orientation errors (rad) per measured pose: vs the latest setpoint and stamp-paired (NaN if
    unpaired)."""

    def __init__(self):
        self._rows = []  # (time s, cycle, latest error rad, paired error rad or nan)

    def add(self, t: float, cycle: int, R_latest: np.ndarray, R_measured: np.ndarray, R_paired=None) -> float:
        e = float(orientation_error(R_latest, R_measured))
        ep = float(orientation_error(R_paired, R_measured)) if R_paired is not None else math.nan
        self._rows.append((t, cycle, e, ep))
        return e

    def __len__(self):
        return len(self._rows)

    @property
    def array(self) -> np.ndarray:
        return np.asarray(self._rows, float).reshape(-1, 4)

    def summary(self) -> dict:
        """orientation_samples, orientation_rms_deg / _max_deg (latest setpoint), orientation_model_rms_deg /
        _max_deg (stamp-paired), those with samples only."""
        a = self.array
        out = {"orientation_samples": int(len(a))}
        for key, col in (("orientation", 2), ("orientation_model", 3)):
            e = np.degrees(a[:, col])
            e = e[np.isfinite(e)]
            if e.size:
                out[f"{key}_rms_deg"] = float(np.sqrt(np.mean(e**2)))
                out[f"{key}_max_deg"] = float(e.max())
        return out
