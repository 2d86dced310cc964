"""The robot the servo's velocity is handed to: a drone with a camera on it.

It owns the camera mount (the camera-to-body frame change), the body-frame
velocity bounds and the conversion of an imposed body vz to the camera's vZ.
Frames: camera optical (X right, Y down, Z along the optical axis) and body FLU,
through ``helipad.geometry.BODY_TO_CAMERA`` and the mount (docs/architecture.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from helipad.geometry import BODY_TO_CAMERA, rot_z


@dataclass(frozen=True)
class CameraMount:
    """Camera extrinsic in the body frame.

    Attributes
    ----------
    offset_m : tuple of 3 floats
        Camera centre in body FLU coordinates, metres (``BEBOP2_MOUNT`` for
        the Bebop 2's nose camera).
    yaw_rad : float
        Rotation of the camera about the body z axis (CCW positive); 0 means
        the image top points to the nose.
    """

    offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_rad: float = 0.0

    def __post_init__(self) -> None:
        offset = tuple(float(v) for v in self.offset_m)
        if len(offset) != 3 or not all(np.isfinite(offset)) or not np.isfinite(self.yaw_rad):
            raise ValueError(
                f"offset_m must be 3 finite metres and yaw_rad finite, "
                f"got {self.offset_m!r}, {self.yaw_rad!r}"
            )
        object.__setattr__(self, "offset_m", offset)

    @property
    def camera_to_body(self) -> NDArray[np.float64]:
        """``R_bc``: camera optical axes expressed in the body frame."""
        # BODY_TO_CAMERA is its own inverse; the mount yaw turns the camera about body z.
        return rot_z(self.yaw_rad) @ BODY_TO_CAMERA

    def twist_to_body(self, v_cam: ArrayLike) -> NDArray[np.float64]:
        """Camera twist ``(vX, vY, vZ, ωZ)`` to body ``(vx, vy, vz, ωz)`` at the body origin.

        With ωX = ωY = 0 the body angular velocity is ``R_bc ω_c`` (about z), and
        the body origin moves at ``v_cam - ω × r`` where ``r`` is the camera
        offset.
        """
        v = np.asarray(v_cam, dtype=np.float64)
        if v.shape != (4,):
            raise ValueError(f"v_cam must have shape (4,), got {v.shape}")
        R = self.camera_to_body
        lin_b = R @ v[:3]
        w_b = R @ np.array([0.0, 0.0, v[3]])
        lin_b = lin_b - np.cross(w_b, np.asarray(self.offset_m, dtype=np.float64))
        return np.array([lin_b[0], lin_b[1], lin_b[2], w_b[2]])

    def twist_to_camera(self, v_body: ArrayLike) -> NDArray[np.float64]:
        """Inverse of ``twist_to_body``."""
        v = np.asarray(v_body, dtype=np.float64)
        if v.shape != (4,):
            raise ValueError(f"v_body must have shape (4,), got {v.shape}")
        w_b = np.array([0.0, 0.0, v[3]])
        lin_cam_b = v[:3] + np.cross(w_b, np.asarray(self.offset_m, dtype=np.float64))
        R_cb = self.camera_to_body.T
        lin_c = R_cb @ lin_cam_b
        w_c = R_cb @ w_b
        return np.array([lin_c[0], lin_c[1], lin_c[2], w_c[2]])


#: The Bebop 2's camera: in the nose, 0.10 m ahead of the body centre, on its axis and at
#: its height, looking down with the image top to the nose. The figure is the
#: ``camera_offset_len`` (0.1 m, vertical 0) of the ``bebop_description`` URDF of
#: bebop_autonomy, the ROS driver for the Bebop (AutonomyLab, ``bebop_base.urdf.xacro``).
BEBOP2_MOUNT = CameraMount(offset_m=(0.10, 0.0, 0.0), yaw_rad=0.0)


class DroneRobot:
    """A drone flying body-frame velocity commands, seen through its mounted camera.

    Parameters
    ----------
    mount : CameraMount
        Where the camera is on the body.
    max_velocity : (4,) floats
        Bound on ``|vx|, |vy|`` (m/s), ``|vz|`` (m/s) and ``|ωz|`` (rad/s) in the
        body frame: the horizontal velocity is scaled down as a whole (its
        direction kept), vz and the yaw rate are clipped on their own.
    """

    def __init__(self, mount: CameraMount, max_velocity: tuple[float, float, float, float]) -> None:
        self.mount = mount
        self._cap_body = np.asarray(max_velocity, dtype=np.float64)

    def to_body(self, v_camera: ArrayLike) -> NDArray[np.float64]:
        """Camera twist to the body command (``CameraMount.twist_to_body``)."""
        return self.mount.twist_to_body(v_camera)

    def to_camera(self, v_body: ArrayLike) -> NDArray[np.float64]:
        """Body command to the camera twist (``CameraMount.twist_to_camera``)."""
        return self.mount.twist_to_camera(v_body)

    def camera_vz(self, vz_body_mps: float) -> float:
        """The camera's vZ for a body vertical speed (up +): the mount only turns about z."""
        return float(self.mount.camera_to_body[2, 2]) * float(vz_body_mps)

    def saturate(
        self, v_camera: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Apply the body bounds to a camera twist; also say which components were limited."""
        # The bounds are body-frame ones (they keep the small-tilt assumption, eq. 8B). The
        # horizontal pair is scaled as a whole, so a long descent or a large yaw error does
        # not slow the horizontal motion down while a moving pad is being followed.
        v_b = self.mount.twist_to_body(v_camera)
        cap = self._cap_body
        worst = float(np.max(np.abs(v_b[:2]) / cap[:2]))
        limited = np.array([worst > 1.0, worst > 1.0, abs(v_b[2]) > cap[2], abs(v_b[3]) > cap[3]])
        if not limited.any():
            return v_camera, limited
        if worst > 1.0:
            v_b[:2] = v_b[:2] / worst
        v_b[2:] = np.clip(v_b[2:], -cap[2:], cap[2:])
        return self.mount.twist_to_camera(v_b), limited
