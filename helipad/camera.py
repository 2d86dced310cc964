"""Pinhole camera intrinsics and the pixel <-> normalised coordinate maps.

Conventions (docs/architecture.md §3.1): pixels ``uv`` have u right, v down, origin at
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


#: Distortion models of the ROS ``camera_info`` layout and their coefficient counts:
#: ``plumb_bob`` (k1, k2, p1, p2, k3; OpenCV's pinhole model) and ``equidistant``
#: (k1..k4; OpenCV's fisheye model).
DISTORTION_MODELS = {"plumb_bob": 5, "equidistant": 4}


@dataclass(frozen=True)
class CameraModel:
    """A calibrated camera: the raw image's intrinsics, its distortion, the rectified camera.

    ``rectified`` is what the rectified stream's pixels obey (ROS's projection matrix P),
    and what travels on ``camera/info``; with no distortion it is ``intrinsics``.

    Attributes
    ----------
    intrinsics : CameraIntrinsics
        Image size and the camera matrix K of the raw (distorted) image.
    distortion_model : str
        A key of ``DISTORTION_MODELS``.
    distortion : tuple of float
        Its coefficients (5 for ``plumb_bob``, 4 for ``equidistant``).
    rectified : CameraIntrinsics or None
        Intrinsics of the rectified image (None: the same as ``intrinsics``).
    rectification : tuple of 9 float
        Row-major rotation R from the raw to the rectified camera (identity for one camera).
    """

    intrinsics: CameraIntrinsics
    distortion_model: str = "plumb_bob"
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)
    rectified: CameraIntrinsics | None = None
    rectification: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)

    def __post_init__(self) -> None:
        n = DISTORTION_MODELS.get(self.distortion_model)
        if n is None:
            raise ValueError(
                f"distortion_model must be one of {sorted(DISTORTION_MODELS)}, "
                f"got {self.distortion_model!r}"
            )
        d = tuple(float(x) for x in self.distortion)
        if len(d) != n or not all(np.isfinite(d)):
            raise ValueError(
                f"distortion must be {n} finite coefficients for "
                f"{self.distortion_model}, got {self.distortion!r}"
            )
        r = tuple(float(x) for x in self.rectification)
        if len(r) != 9 or not all(np.isfinite(r)):
            raise ValueError(f"rectification must be 9 finite numbers, got {self.rectification!r}")
        object.__setattr__(self, "distortion", d)
        object.__setattr__(self, "rectification", r)
        if self.rectified is None:
            object.__setattr__(self, "rectified", self.intrinsics)
        if (self.stream.width_px, self.stream.height_px) != (
            self.intrinsics.width_px,
            self.intrinsics.height_px,
        ):
            raise ValueError("rectified image size must equal the raw image size")

    @property
    def distorted(self) -> bool:
        """Whether raw frames must be rectified before pinhole geometry applies to them."""
        identity = self.rectification == (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
        return any(self.distortion) or not identity or self.rectified != self.intrinsics

    @property
    def stream(self) -> CameraIntrinsics:
        """The intrinsics the published (rectified) frames obey: ``rectified``."""
        return self.rectified if self.rectified is not None else self.intrinsics

    @property
    def fisheye(self) -> bool:
        """True for the equidistant (OpenCV fisheye) model."""
        return self.distortion_model == "equidistant"
