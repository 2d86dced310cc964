"""Frames and the one pad-plane -> image mapping every part shares.

Frames (docs/architecture.md §3):

* World ``W``: x forward ("north"), y left, z up; the pad plane is z = 0.
* Body ``B`` (REP-103 FLU): x forward, y left, z up. Attitude is
  ``R_wb = Rz(yaw) @ Ry(pitch) @ Rx(roll)``; yaw positive counter-clockwise
  seen from above, pitch positive nose down, roll positive right side down.
* Camera optical ``C``: X right, Y down, Z along the optical axis. The camera
  looks straight down with the image top towards the nose, so
  ``X_c = -y_b, Y_c = -x_b, Z_c = -z_b`` (``BODY_TO_CAMERA``).
* Pad frame ``P`` (see ``helipad.pad``): x right of the upright H, y towards
  its bottom, z into the ground. The pad relates to its own FLU frame exactly
  as the camera relates to the body, so with drone yaw = pad yaw the H
  appears upright in the image.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from helipad.camera import CameraIntrinsics

#: Camera optical frame from body FLU (its own inverse: it is a symmetric involution).
BODY_TO_CAMERA = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def rot_x(a: float) -> NDArray[np.float64]:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> NDArray[np.float64]:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> NDArray[np.float64]:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def wrap_angle(a: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return float((a + np.pi) % (2 * np.pi) - np.pi)


@dataclass(frozen=True)
class CameraPose:
    """Pose of the camera centre in the world frame.

    ``z_m`` is the height above the pad plane. ``roll_rad`` and ``pitch_rad``
    are the camera's own tilt (zero for a stabilised nadir camera).
    """

    x_m: float
    y_m: float
    z_m: float
    yaw_rad: float
    roll_rad: float = 0.0
    pitch_rad: float = 0.0

    @property
    def rotation(self) -> NDArray[np.float64]:
        """``R_wb``: body axes expressed in the world frame."""
        return rot_z(self.yaw_rad) @ rot_y(self.pitch_rad) @ rot_x(self.roll_rad)

    @property
    def position(self) -> NDArray[np.float64]:
        return np.array([self.x_m, self.y_m, self.z_m])


@dataclass(frozen=True)
class PadPose:
    """Position of the pad centre on the ground plane and its yaw (world frame)."""

    x_m: float = 0.0
    y_m: float = 0.0
    yaw_rad: float = 0.0


def pad_to_world(points_p: ArrayLike, pad: PadPose) -> NDArray[np.float64]:
    """Pad-plane points ``(N, 2)`` (metres, pad frame) to world points ``(N, 3)``."""
    p = np.asarray(points_p, dtype=np.float64).reshape(-1, 2)
    p3 = np.column_stack([p, np.zeros(len(p))])
    R = rot_z(pad.yaw_rad) @ BODY_TO_CAMERA
    return p3 @ R.T + np.array([pad.x_m, pad.y_m, 0.0])


def world_to_camera(points_w: ArrayLike, pose: CameraPose) -> NDArray[np.float64]:
    """World points ``(N, 3)`` to camera optical frame points ``(N, 3)``."""
    p = np.asarray(points_w, dtype=np.float64).reshape(-1, 3)
    R_cw = BODY_TO_CAMERA @ pose.rotation.T
    return (p - pose.position) @ R_cw.T


def pad_to_camera_matrix(pose: CameraPose, pad: PadPose) -> NDArray[np.float64]:
    """3x3 ``A`` with ``p_c = A @ [x_p, y_p, 1]`` for points on the pad plane."""
    R_cw = BODY_TO_CAMERA @ pose.rotation.T
    R_cp = R_cw @ rot_z(pad.yaw_rad) @ BODY_TO_CAMERA
    t = R_cw @ (np.array([pad.x_m, pad.y_m, 0.0]) - pose.position)
    return np.column_stack([R_cp[:, 0], R_cp[:, 1], t])


def pad_to_image_homography(
    camera: CameraIntrinsics, pose: CameraPose, pad: PadPose
) -> NDArray[np.float64]:
    """Homography from pad-plane metres ``(x_p, y_p, 1)`` to pixels ``(u, v, 1)``."""
    return camera.matrix @ pad_to_camera_matrix(pose, pad)


def project_pad_points(
    camera: CameraIntrinsics, pose: CameraPose, pad: PadPose, points_p: ArrayLike
) -> NDArray[np.float64]:
    """Pixels ``(N, 2)`` of pad-plane points ``(N, 2)`` seen from ``pose``."""
    p_c = world_to_camera(pad_to_world(points_p, pad), pose)
    return camera.project(p_c)


def points_in_frame(uv: ArrayLike, width_px: int, height_px: int, margin_px: float = 0.0) -> bool:
    """Whether every point ``uv`` (N, 2) lies ``margin_px`` or more inside a
    ``width_px`` x ``height_px`` image (pixel centres 0 .. size - 1); NaN is outside."""
    p = np.asarray(uv, dtype=np.float64)
    m = margin_px
    return bool(
        np.all(p >= m)
        and np.all(p[:, 0] <= width_px - 1 - m)
        and np.all(p[:, 1] <= height_px - 1 - m)
    )
