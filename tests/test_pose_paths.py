"""Pose paths and orientation errors of pcr_ros.trajectories (pure numpy/scipy, no ROS)."""

from __future__ import annotations

import numpy as np
import pytest

from pcr_ros.trajectories import (
    POSE_SHAPES,
    SHAPES,
    orientation_error,
    path,
    pose_path,
    quaternion_rotation,
    tilt_rotation,
)

CENTRE = np.array([0.001, -0.002, 0.2967])
S = np.linspace(0.0, 1.0, 97)


def _is_rotation(R):
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)


def test_tilt_circle_normal_on_the_cone_without_twist():
    half = np.deg2rad(1.5)
    P, R = pose_path("tilt_circle", S, CENTRE, 0.0, tilt=half, tilt_azimuth=0.3)
    assert P.shape == (S.size, 3) and R.shape == (S.size, 3, 3)
    _is_rotation(R)
    np.testing.assert_allclose(P, np.broadcast_to(CENTRE, P.shape))
    normal = R[:, :, 2]
    np.testing.assert_allclose(np.arccos(np.clip(normal[:, 2], -1, 1)), half, atol=1e-9)  # on the cone
    az = np.unwrap(np.arctan2(normal[:, 1], normal[:, 0]))
    np.testing.assert_allclose(az - az[0], 2 * np.pi * S, atol=1e-9)  # once round per cycle
    np.testing.assert_allclose(az[0], 0.3, atol=1e-12)
    np.testing.assert_allclose(R[0], R[-1], atol=1e-12)  # closed
    # no twist: the rotation vector is horizontal (swing only)
    from scipy.spatial.transform import Rotation

    np.testing.assert_allclose(Rotation.from_matrix(R).as_rotvec()[:, 2], 0.0, atol=1e-12)
    np.testing.assert_allclose(orientation_error(np.eye(3), R), half, atol=1e-12)


@pytest.mark.parametrize("shape", [s for s in SHAPES if s != "waypoints"])
def test_position_paths_with_constant_tilt(shape):
    tilt = np.deg2rad(1.0)
    P, R = pose_path(shape, S, CENTRE, 0.01, tilt=tilt, tilt_azimuth=np.pi / 2)
    np.testing.assert_allclose(P, path(shape, S, CENTRE, 0.01))
    np.testing.assert_allclose(R, np.broadcast_to(R[0], R.shape))
    np.testing.assert_allclose(R[0][:, 2], [0.0, np.sin(tilt), np.cos(tilt)], atol=1e-12)
    p, r = pose_path(shape, 0.25, CENTRE, 0.01)
    assert p.shape == (3,) and r.shape == (3, 3)
    np.testing.assert_allclose(r, np.eye(3))


def test_pose_shapes_and_bad_input():
    assert set(SHAPES) < set(POSE_SHAPES) and "tilt_circle" in POSE_SHAPES
    for tilt in (-0.1, np.pi / 2, np.nan):
        with pytest.raises(ValueError):
            pose_path("tilt_circle", S, CENTRE, 0.0, tilt=tilt)
    with pytest.raises(ValueError):
        pose_path("spiral", S, CENTRE, 0.01)


def test_orientation_error_is_the_angle_of_RtT_R():
    rng = np.random.default_rng(0)
    from scipy.spatial.transform import Rotation

    A = Rotation.random(50, random_state=1)
    angles = rng.uniform(0.0, np.pi, 50)
    axes = rng.normal(size=(50, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    B = A * Rotation.from_rotvec(angles[:, None] * axes)  # B = A exp(angle axis)
    np.testing.assert_allclose(orientation_error(A.as_matrix(), B.as_matrix()), angles, atol=1e-9)
    np.testing.assert_allclose(orientation_error(B.as_matrix(), A.as_matrix()), angles, atol=1e-9)
    tiny = tilt_rotation(1e-9, 0.0)
    assert orientation_error(np.eye(3), tiny) == pytest.approx(1e-9, rel=1e-6)  # no cancellation
    assert orientation_error(np.eye(3), np.eye(3)) == 0.0


def test_quaternion_rotation_normalises_and_refuses_malformed():
    R = tilt_rotation(0.2, 1.0)
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(R).as_quat()  # (x, y, z, w)
    np.testing.assert_allclose(quaternion_rotation(3.0 * q), R, atol=1e-12)
    np.testing.assert_allclose(quaternion_rotation(-q), R, atol=1e-12)
    for bad in ([0, 0, 0, 0], [np.nan, 0, 0, 1], [0, np.inf, 0, 1], [0, 0, 1], [1e-12, 0, 0, 0]):
        with pytest.raises(ValueError):
            quaternion_rotation(bad)
