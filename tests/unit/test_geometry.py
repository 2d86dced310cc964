import numpy as np

from helipad.camera import BEBOP2
from helipad.geometry import (
    BODY_TO_CAMERA,
    CameraPose,
    PadPose,
    pad_to_image_homography,
    project_pad_points,
)


def test_body_to_camera_matches_the_documented_frames():
    v_b = np.array([1.0, 2.0, 3.0])
    v_c = BODY_TO_CAMERA @ v_b
    # vx_b = -vY_c, vy_b = -vX_c, vz_b = -vZ_c
    assert np.allclose([-v_c[1], -v_c[0], -v_c[2]], v_b)
    assert np.allclose(BODY_TO_CAMERA @ BODY_TO_CAMERA, np.eye(3))


def test_aligned_camera_sees_pad_frame_axes_as_image_axes():
    pose = CameraPose(0.0, 0.0, 2.0, yaw_rad=0.0)
    uv = project_pad_points(BEBOP2, pose, PadPose(), [[0.0, 0.0], [0.1, 0.0], [0.0, 0.1]])
    assert np.allclose(uv[0], [BEBOP2.cx_px, BEBOP2.cy_px])
    assert uv[1, 0] > uv[0, 0] and np.isclose(uv[1, 1], uv[0, 1])  # pad x -> image right
    assert uv[2, 1] > uv[0, 1] and np.isclose(uv[2, 0], uv[0, 0])  # pad y -> image down


def test_pad_ahead_of_drone_appears_in_upper_half():
    pose = CameraPose(0.0, 0.0, 2.0, yaw_rad=0.3)
    pad = PadPose(1.0 * np.cos(0.3), 1.0 * np.sin(0.3), yaw_rad=0.0)  # 1 m along the nose
    uv = project_pad_points(BEBOP2, pose, pad, [[0.0, 0.0]])[0]
    assert np.isclose(uv[0], BEBOP2.cx_px) and uv[1] < BEBOP2.cy_px


def test_drone_yawing_ccw_rotates_scene_clockwise_in_image():
    pose = CameraPose(0.0, 0.0, 2.0, yaw_rad=0.2)
    uv = project_pad_points(BEBOP2, pose, PadPose(), [[0.0, -0.2]])[0]  # top of the H
    # clockwise on screen (y down): the top point moves to the right
    assert uv[0] > BEBOP2.cx_px


def test_homography_agrees_with_point_projection():
    pose = CameraPose(0.3, -0.2, 3.0, yaw_rad=1.0, roll_rad=0.1, pitch_rad=-0.05)
    pad = PadPose(0.5, 0.1, 0.4)
    pts = np.random.default_rng(1).uniform(-0.4, 0.4, size=(20, 2))
    H = pad_to_image_homography(BEBOP2, pose, pad)
    h = np.column_stack([pts, np.ones(len(pts))]) @ H.T
    assert np.allclose(h[:, :2] / h[:, 2:], project_pad_points(BEBOP2, pose, pad, pts))


def test_points_in_frame_keeps_the_margin_on_every_side_and_counts_nan_as_outside():
    from helipad.geometry import points_in_frame

    assert points_in_frame([[2.0, 2.0], [97.0, 47.0]], 100, 50, margin_px=2.0)
    assert not points_in_frame([[1.9, 2.0]], 100, 50, margin_px=2.0)
    assert not points_in_frame([[2.0, 47.1]], 100, 50, margin_px=2.0)
    assert not points_in_frame([[97.1, 2.0]], 100, 50, margin_px=2.0)
    assert points_in_frame([[0.0, 0.0], [99.0, 49.0]], 100, 50)
    assert not points_in_frame([[np.nan, 10.0]], 100, 50)
