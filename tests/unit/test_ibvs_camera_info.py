"""The ibvs service servoes with the camera camera/info names, not a built-in one.

(The tracker and detector work in pixels only: neither uses a camera model.)
"""

from __future__ import annotations

import numpy as np

from helipad.camera import BEBOP2, CameraIntrinsics
from helipad.geometry import CameraPose, PadPose, project_pad_points
from helipad.pad import get_profile
from schemas import Altitude, CameraInfo, Track, VehicleState
from schemas.messages import corners_from_array
from services.common.testing import FakeNode
from services.ibvs.service import IbvsSettings, run

PAD = get_profile("paper")
NS = 1_000_000_000
#: Another camera: another size, focal length and centre.
WIDE = CameraIntrinsics(800, 600, 610.0, 606.0, 401.3, 297.8)
POSE = CameraPose(0.25, -0.15, 2.0, 0.3)


def _commands(seen_by: CameraIntrinsics, announced: list[CameraIntrinsics]) -> list:
    """Velocity commands for tracks of POSE as ``seen_by`` sees it, after each
    camera/info in ``announced`` (one track after each)."""
    uv = project_pad_points(seen_by, POSE, PadPose(), PAD.corners_m())
    node = FakeNode("ibvs")
    node.feed("state", VehicleState(0, "hovering", 90.0, "sim", True))
    node.feed("altitude", Altitude(0, 0, POSE.z_m, "sim"))
    for k, camera in enumerate(announced):
        node.feed("camera/info", CameraInfo.from_intrinsics(camera, k, "cam"))
        track = Track(
            (k + 1) * NS // 30, k, "tracking", "", (0.0, 0.0, 1.0, 1.0), corners_from_array(uv), 0
        )
        node.feed("track", track)
    run(node, IbvsSettings())
    return node.published("cmd/velocity")


def _v(cmd) -> np.ndarray:
    return np.array([cmd.vx_mps, cmd.vy_mps, cmd.vz_mps, cmd.yaw_rate_radps])


def test_the_same_view_through_another_camera_gives_the_same_command() -> None:
    (bebop,) = _commands(BEBOP2, [BEBOP2])
    (wide,) = _commands(WIDE, [WIDE])
    assert np.linalg.norm(_v(bebop)) > 0.05  # off the pad: a real command
    assert np.allclose(_v(wide), _v(bebop), atol=1e-6)


def test_pixels_read_with_the_wrong_camera_give_another_command() -> None:
    (right,) = _commands(WIDE, [WIDE])
    (wrong,) = _commands(WIDE, [BEBOP2])
    assert np.linalg.norm(_v(wrong) - _v(right)) > 0.02


def test_a_new_camera_info_takes_effect_from_the_next_track() -> None:
    first, second = _commands(WIDE, [BEBOP2, WIDE])
    (right,) = _commands(WIDE, [WIDE])
    assert not np.allclose(_v(first), _v(right), atol=1e-3)
    assert np.allclose(_v(second), _v(right), atol=1e-6)
