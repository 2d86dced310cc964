"""Pinhole camera intrinsics and the pixel <-> normalised coordinate maps.

Conventions (DESIGN section 2): pixels ``uv`` have u right, v down, origin at
the top-left; normalised coordinates are ``x = (u - cx) / fx``,
``y = (v - cy) / fy``. The camera optical frame is X right, Y down, Z along
the optical axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray


@dataclass(frozen=True)
class CameraIntrinsics:
    """Image size and pinhole intrinsics of an undistorted (rectified) camera.

    Attributes
    ----------
    width_px, height_px : int
        Image size.
    fx_px, fy_px : float
        Focal lengths in pixels.
    cx_px, cy_px : float
        Principal point in pixels.
    """

    width_px: int
    height_px: int
    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float

    def __post_init__(self) -> None:
        if self.width_px <= 0 or self.height_px <= 0:
            raise ValueError(f"image size must be positive, got {self.width_px}x{self.height_px}")
        if not (self.fx_px > 0 and self.fy_px > 0):
            raise ValueError(f"focal lengths must be positive, got {self.fx_px}, {self.fy_px}")

    @property
    def matrix(self) -> NDArray[np.float64]:
        """The 3x3 camera matrix K."""
        return np.array(
            [[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]]
        )

    def normalise(self, uv: ArrayLike) -> NDArray[np.float64]:
        """Map pixel coordinates ``(..., 2)`` to normalised image coordinates."""
        uv = np.asarray(uv, dtype=np.float64)
        if uv.shape[-1] != 2:
            raise ValueError(f"uv must have a last axis of 2, got shape {uv.shape}")
        return np.stack(
            [(uv[..., 0] - self.cx_px) / self.fx_px, (uv[..., 1] - self.cy_px) / self.fy_px],
            axis=-1,
        )

    def denormalise(self, xy: ArrayLike) -> NDArray[np.float64]:
        """Map normalised image coordinates ``(..., 2)`` to pixels."""
        xy = np.asarray(xy, dtype=np.float64)
        if xy.shape[-1] != 2:
            raise ValueError(f"xy must have a last axis of 2, got shape {xy.shape}")
        return np.stack(
            [xy[..., 0] * self.fx_px + self.cx_px, xy[..., 1] * self.fy_px + self.cy_px], axis=-1
        )

    def project(self, points_c: ArrayLike) -> NDArray[np.float64]:
        """Project camera-frame points ``(..., 3)`` (metres, Z > 0) to pixels."""
        p = np.asarray(points_c, dtype=np.float64)
        if p.shape[-1] != 3:
            raise ValueError(f"points_c must have a last axis of 3, got shape {p.shape}")
        if np.any(p[..., 2] <= 0):
            raise ValueError("points_c must lie in front of the camera (Z > 0)")
        return self.denormalise(p[..., :2] / p[..., 2:3])

    def scaled(self, width_px: int, height_px: int) -> CameraIntrinsics:
        """The same camera resampled to another image size."""
        sx, sy = width_px / self.width_px, height_px / self.height_px
        return CameraIntrinsics(
            width_px, height_px, self.fx_px * sx, self.fy_px * sy, self.cx_px * sx, self.cy_px * sy
        )


#: The Bebop 2's rectified 856x480 stream, calibration from the paper's own code.
BEBOP2 = CameraIntrinsics(
    width_px=856,
    height_px=480,
    fx_px=537.292878,
    fy_px=527.000348,
    cx_px=427.331854,
    cy_px=240.226888,
)
