"""Pose targets on ROS messages (what the nodes add for full-pose control).

- :func:`pose_target` reads a geometry_msgs/Pose(Stamped) target: position (3,) m and rotation (3, 3);
  a non-finite position, or a quaternion that is non-finite or of zero norm, is a ``BadMessage``; any
  other quaternion is normalised (one above 1 scaled by its largest component first, so a huge finite one
  is too).
- :func:`pose_stamped` builds one (trajectory_node's ``target_pose``).

The orientation errors of a run are streamed by ``pcr_ros.tracking_error.OrientationStats``.
"""

from __future__ import annotations

import math

import numpy as np

from pcr_ros import messages as M
from pcr_ros.trajectories import quaternion_rotation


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
