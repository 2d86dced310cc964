"""Synthetic nadir camera views of a pad on a textured, cluttered ground.

The renderer is the ground truth every detector, tracker and closed-loop test
measures against, so its geometry is exact and its looks are varied:

* The pad is a top-down texture computed analytically once per ``PadSpec``
  and resolution level (box-filtered coverage of the H rectangles, the ring
  and the square or round disc, in the profile's grey levels or, for a
  colour frame, its BGR colours), then mapped into the image with the one shared
  pad-plane homography (``helipad.geometry.pad_to_image_homography``) and
  bilinear sampling. A mip level is picked per frame so texels are about as
  large as image pixels: edges land where the homography says to well under
  half a pixel.
* The ground is a periodic texture in world metres (paving, grass, concrete)
  with clutter drawn into it (discs, rings without an H, an H without a ring,
  letters, stripes, bright rectangles), warped through the same homography,
  so it moves and yaws with the camera exactly as the real ground would.
* ``RenderConditions`` then applies the camera: exposure gain, an
  illumination field (vignetting, gradient, a soft shadow), motion and
  defocus blur, sensor noise, a gamma tone curve, 8-bit quantisation and JPEG.

Everything is cached that can be (pad textures, illumination fields, noise)
so a frame at 856x480 costs a few milliseconds.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from helipad.camera import CameraIntrinsics
from helipad.geometry import (
    BODY_TO_CAMERA,
    CameraPose,
    PadPose,
    pad_to_image_homography,
    project_pad_points,
)
from helipad.pad import PadSpec

#: Grey level of the ground when ``render_view`` gets no background.
FLAT_GROUND_GRAY = 120

#: Background kinds ``make_background`` knows.
BACKGROUND_KINDS = ("paving", "grass", "concrete")

_PAD_TEXTURE_MAX_PX = 2048  # level-0 side of a pad texture; coarser levels halve it
_PAD_TEXTURE_MIN_PX = 16
_NOISE_POOL_SEED = 0x5EED  # the pool is fixed; each frame's rng picks where to read it


# --------------------------------------------------------------------------- conditions


@dataclass(frozen=True)
class RenderConditions:
    """How the camera and the light spoil a view (all defaults: a perfect camera).

    Attributes
    ----------
    gain : float
        Exposure: scene reflectance is multiplied by this before clipping
        (0.25 is dusk, 1 nominal, 1.6 bright sun with clipped whites).
    gamma : float
        Tone curve ``out = in ** gamma`` on the [0, 1] signal (< 1 lifts the
        shadows, > 1 darkens them).
    noise_sigma : float
        Standard deviation of additive Gaussian sensor noise, grey levels.
    blur_px : float
        Length of a linear motion-blur kernel, pixels (0: none).
    blur_angle_rad : float
        Direction of the motion blur in the image, from the u axis towards v.
    defocus_sigma_px : float
        Gaussian (defocus) blur sigma, pixels (0: none).
    jpeg_quality : int or None
        Encode and decode at this JPEG quality (1-100); ``None`` skips it.
    vignetting : float
        Fractional light loss at the image corners (0: none, 0.4: 40 %).
    gradient : float
        Fractional illumination change across the image along
        ``gradient_angle_rad`` (a sky gradient, a building's reflection).
    gradient_angle_rad : float
        Direction of the gradient, from the u axis towards v.
    shadow : float
        Fractional darkening inside a soft-edged half-plane shadow (0: none).
    shadow_angle_rad : float
        Direction of the shadow's edge normal, from the u axis towards v.
    shadow_offset : float
        Signed distance of the shadow edge from the image centre, as a
        fraction of the image diagonal.
    """

    gain: float = 1.0
    gamma: float = 1.0
    noise_sigma: float = 0.0
    blur_px: float = 0.0
    blur_angle_rad: float = 0.0
    defocus_sigma_px: float = 0.0
    jpeg_quality: int | None = None
    vignetting: float = 0.0
    gradient: float = 0.0
    gradient_angle_rad: float = 0.0
    shadow: float = 0.0
    shadow_angle_rad: float = 0.0
    shadow_offset: float = 0.0

    def __post_init__(self) -> None:
        positive = {"gain": self.gain, "gamma": self.gamma}
        for name, value in positive.items():
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        non_negative = {
            "noise_sigma": self.noise_sigma,
            "blur_px": self.blur_px,
            "defocus_sigma_px": self.defocus_sigma_px,
        }
        for name, value in non_negative.items():
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        fractions = {
            "vignetting": self.vignetting,
            "gradient": self.gradient,
            "shadow": self.shadow,
        }
        for name, value in fractions.items():
            if not 0 <= value < 1:
                raise ValueError(f"{name} must lie in [0, 1), got {value!r}")
        angles = {
            "blur_angle_rad": self.blur_angle_rad,
            "gradient_angle_rad": self.gradient_angle_rad,
            "shadow_angle_rad": self.shadow_angle_rad,
            "shadow_offset": self.shadow_offset,
        }
        for name, value in angles.items():
            if not math.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value!r}")
        q = self.jpeg_quality
        if q is not None and (isinstance(q, bool) or not isinstance(q, int) or not 1 <= q <= 100):
            raise ValueError(f"jpeg_quality must be None or an int in 1..100, got {q!r}")

    @classmethod
    def clean(cls) -> RenderConditions:
        """A perfect camera in even light: the geometry alone."""
        return cls()

    @classmethod
    def low_light(cls) -> RenderConditions:
        """Dusk: a quarter of the light, strong noise, some vignetting, JPEG."""
        return cls(gain=0.25, noise_sigma=6.0, vignetting=0.3, jpeg_quality=75)

    @classmethod
    def bright(cls) -> RenderConditions:
        """Midday sun: whites clip, a hard shadow edge, mild noise."""
        return cls(gain=1.6, gamma=0.9, noise_sigma=2.0, shadow=0.5, shadow_offset=0.1)

    @classmethod
    def random(cls, rng: np.random.Generator) -> RenderConditions:
        """Conditions drawn to span low light to bright, with every artefact.

        Gain is log-uniform in [0.25, 1.6]; noise grows as light falls (a
        camera raises its analogue gain in the dark); motion blur up to 4 px
        on half the frames, defocus on a fifth, JPEG 50-95 on half, a shadow
        on a third.
        """
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy Generator, got {type(rng).__name__}")
        gain = float(np.exp(rng.uniform(np.log(0.25), np.log(1.6))))
        noise = float(rng.uniform(0.5, 3.0) / np.sqrt(min(gain, 1.0)))
        blur = float(rng.uniform(0.0, 4.0)) if rng.random() < 0.5 else 0.0
        defocus = float(rng.uniform(0.3, 1.2)) if rng.random() < 0.2 else 0.0
        jpeg = int(rng.integers(50, 96)) if rng.random() < 0.5 else None
        shadow = float(rng.uniform(0.2, 0.6)) if rng.random() < 1 / 3 else 0.0
        return cls(
            gain=gain,
            gamma=float(rng.uniform(0.8, 1.25)),
            noise_sigma=noise,
            blur_px=blur,
            blur_angle_rad=float(rng.uniform(0, np.pi)),
            defocus_sigma_px=defocus,
            jpeg_quality=jpeg,
            vignetting=float(rng.uniform(0.0, 0.4)),
            gradient=float(rng.uniform(0.0, 0.3)),
            gradient_angle_rad=float(rng.uniform(-np.pi, np.pi)),
            shadow=shadow,
            shadow_angle_rad=float(rng.uniform(-np.pi, np.pi)),
            shadow_offset=float(rng.uniform(-0.3, 0.3)),
        )


# --------------------------------------------------------------------------- results


@dataclass(frozen=True, eq=False)
class RenderResult:
    """One rendered view and its ground truth.

    Attributes
    ----------
    image : ndarray, (H, W) uint8 or (H, W, 3) uint8 BGR
        The camera frame.
    center_uv : ndarray, (2,) float64
        Pixel position of the pad centre (the ring's and the H's centre).
    corners_uv : ndarray, (12, 2) float64
        The H's 12 corners in the paper's label order (``pad.corners_m()``
        projected), pixels.
    fully_visible : bool
        Whether the whole ring (its outer edge) lies inside the image.
    homography : ndarray, (3, 3) float64
        Pad-plane metres to pixels, as ``pad_to_image_homography``.
    """

    image: NDArray[np.uint8]
    center_uv: NDArray[np.float64]
    corners_uv: NDArray[np.float64]
    fully_visible: bool
    homography: NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Background:
    """A periodic ground texture laid out in world metres.

    Texel ``(row j, column i)`` of level 0 sits at world
    ``x = center_x - ((j + 0.5) / px_per_m - size_m / 2)`` and
    ``y = center_y - ((i + 0.5) / px_per_m - size_m / 2)``: north (world x)
    is up in the texture, west (world y) to the left, which is the pad frame
    of a pad at yaw 0 (so one homography serves pad and ground). The
    texture tiles the plane when ``periodic``.

    Attributes
    ----------
    levels_bgr, levels_gray : tuple of ndarray
        Mip levels, level ``k`` at ``px_per_m / 2**k``; (N, N, 3) / (N, N) uint8.
    px_per_m : float
        Resolution of level 0.
    size_m : float
        Side of the tile, metres.
    center_xy_m : tuple of float
        World position of the tile centre.
    kind : str
        One of ``BACKGROUND_KINDS`` or ``"flat"``.
    periodic : bool
        Whether the tile wraps around seamlessly.
    """

    levels_bgr: tuple[NDArray[np.uint8], ...]
    levels_gray: tuple[NDArray[np.uint8], ...]
    px_per_m: float
    size_m: float
    center_xy_m: tuple[float, float]
    kind: str
    periodic: bool = True
    clutter: tuple[str, ...] = field(default=())

    def world_to_texel(self, xy_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """World ground points ``(N, 2)`` to level-0 texel ``(column, row)``."""
        p = np.asarray(xy_m, dtype=np.float64).reshape(-1, 2)
        half = self.size_m / 2
        col = (-(p[:, 1] - self.center_xy_m[1]) + half) * self.px_per_m - 0.5
        row = (-(p[:, 0] - self.center_xy_m[0]) + half) * self.px_per_m - 0.5
        return np.column_stack([col, row])


# --------------------------------------------------------------------------- rendering


def render_view(
    pad: PadSpec,
    camera: CameraIntrinsics,
    pose: CameraPose,
    pad_pose: PadPose,
    rng: np.random.Generator,
    conditions: RenderConditions | None = None,
    *,
    background: Background | None = None,
    color: bool = False,
) -> RenderResult:
    """Render the pad seen by a camera at ``pose``, with its ground truth.

    Parameters
    ----------
    pad : PadSpec
        The pad design.
    camera : CameraIntrinsics
        Image size and intrinsics.
    pose : CameraPose
        Camera pose in the world; ``z_m`` > 0 is the height above the pad.
        The camera must not see the horizon (tilt well under 90 degrees
        minus half the field of view).
    pad_pose : PadPose
        Pad position and yaw on the ground.
    rng : numpy.random.Generator
        Source of the per-frame randomness (noise); a fixed seed gives the
        same image.
    conditions : RenderConditions, optional
        Light and camera artefacts; default ``RenderConditions.clean()``.
    background : Background, optional
        Ground texture (see ``make_background``); default a flat grey ground.
    color : bool
        Return a BGR image instead of grey.

    Returns
    -------
    RenderResult
        Image, pad centre and 12 labelled corners in pixels, visibility.
    """
    _check_view_args(camera, pose, rng, conditions, background)
    if not isinstance(pad, PadSpec):
        raise ValueError(f"pad must be a PadSpec, got {type(pad).__name__}")
    if not isinstance(pad_pose, PadPose):
        raise ValueError(f"pad_pose must be a PadPose, got {type(pad_pose).__name__}")
    cond = conditions if conditions is not None else RenderConditions.clean()

    scene = _ground_image(camera, pose, background, color)
    H_pad = pad_to_image_homography(camera, pose, pad_pose)
    _composite_pad(scene, pad, H_pad, camera)
    image = _apply_camera(scene, cond, rng, camera)

    center_uv = project_pad_points(camera, pose, pad_pose, np.zeros((1, 2)))[0]
    corners_uv = project_pad_points(camera, pose, pad_pose, _pad_corners_m(pad))
    ring_uv = project_pad_points(camera, pose, pad_pose, _ring_points_m(pad))
    inside = (
        (ring_uv[:, 0] >= 0)
        & (ring_uv[:, 0] <= camera.width_px - 1)
        & (ring_uv[:, 1] >= 0)
        & (ring_uv[:, 1] <= camera.height_px - 1)
    )
    return RenderResult(
        image=image,
        center_uv=center_uv,
        corners_uv=corners_uv,
        fully_visible=bool(inside.all()),
        homography=H_pad,
    )


def render_clutter_only(
    camera: CameraIntrinsics,
    pose: CameraPose,
    rng: np.random.Generator,
    conditions: RenderConditions | None = None,
    *,
    background: Background | None = None,
    color: bool = False,
) -> NDArray[np.uint8]:
    """A view of the ground with no pad in it: the detector's negatives.

    With ``background=None`` a fresh cluttered background is made around the
    camera's footprint (so clutter is certain to be in view), drawing from
    ``rng``; pass a ``Background`` to look at a fixed ground instead.

    Returns
    -------
    ndarray, (H, W) uint8 or (H, W, 3) uint8 BGR
    """
    _check_view_args(camera, pose, rng, conditions, background)
    cond = conditions if conditions is not None else RenderConditions.clean()
    if background is None:
        size_m, px_per_m = _footprint(camera, pose)
        background = make_background(
            camera,
            rng,
            size_m=size_m,
            px_per_m=px_per_m,
            center_xy_m=(pose.x_m, pose.y_m),
        )
    scene = _ground_image(camera, pose, background, color)
    return _apply_camera(scene, cond, rng, camera)


def _check_view_args(camera: Any, pose: Any, rng: Any, conditions: Any, background: Any) -> None:
    if not isinstance(camera, CameraIntrinsics):
        raise ValueError(f"camera must be a CameraIntrinsics, got {type(camera).__name__}")
    if not isinstance(pose, CameraPose):
        raise ValueError(f"pose must be a CameraPose, got {type(pose).__name__}")
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy Generator, got {type(rng).__name__}")
    if conditions is not None and not isinstance(conditions, RenderConditions):
        raise ValueError(f"conditions must be RenderConditions, got {type(conditions).__name__}")
    if background is not None and not isinstance(background, Background):
        raise ValueError(f"background must be a Background, got {type(background).__name__}")
    values = (pose.x_m, pose.y_m, pose.z_m, pose.yaw_rad, pose.roll_rad, pose.pitch_rad)
    if not all(math.isfinite(float(v)) for v in values):
        raise ValueError(f"pose must be finite, got {pose}")
    if pose.z_m <= 0:
        raise ValueError(f"pose.z_m must be above the ground (> 0), got {pose.z_m}")
    if not _sees_only_ground(camera, pose):
        raise ValueError("pose: the camera is tilted so far it sees the horizon")


def _sees_only_ground(camera: CameraIntrinsics, pose: CameraPose) -> bool:
    """Whether the rays through all four image corners point down."""
    w, h = camera.width_px - 1, camera.height_px - 1
    uv1 = np.array([[0, 0, 1], [w, 0, 1], [0, h, 1], [w, h, 1]], dtype=np.float64)
    rays_c = uv1 @ np.linalg.inv(camera.matrix).T
    rays_w = rays_c @ (pose.rotation @ BODY_TO_CAMERA).T
    return bool(np.all(rays_w[:, 2] < -1e-3))


# --------------------------------------------------------------------------- the pad


@functools.lru_cache(maxsize=32)
def _pad_corners_m(pad: PadSpec) -> NDArray[np.float64]:
    corners = pad.corners_m()
    corners.setflags(write=False)
    return corners


@functools.lru_cache(maxsize=32)
def _ring_points_m(pad: PadSpec) -> NDArray[np.float64]:
    t = np.linspace(0, 2 * np.pi, 96, endpoint=False)
    pts = pad.ring_outer_radius_m * np.column_stack([np.cos(t), np.sin(t)])
    pts.setflags(write=False)
    return pts


def _pad_base_px_per_m(pad: PadSpec) -> float:
    return _PAD_TEXTURE_MAX_PX / pad.ground_size_m


def _interval_coverage(
    centers_m: NDArray[np.float64], half_texel_m: float, lo_m: float, hi_m: float
) -> NDArray[np.float64]:
    """Fraction of each texel ``[c - h, c + h]`` inside ``[lo, hi]`` (a 1-D box filter)."""
    upper = np.minimum(centers_m + half_texel_m, hi_m)
    overlap = upper - np.maximum(centers_m - half_texel_m, lo_m)
    return np.clip(overlap, 0.0, 2 * half_texel_m) / (2 * half_texel_m)


def _pad_coverage(
    pad: PadSpec, px_per_m: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], float]:
    """Area fractions of the H, the ring and the disc in each texel, and the half side."""
    n = math.ceil(pad.ground_size_m * px_per_m) + 4  # 2-texel margin for the AA edge
    half_m = n / (2 * px_per_m)
    c = (np.arange(n, dtype=np.float64) + 0.5) / px_per_m - half_m
    ht = 0.5 / px_per_m

    w, h = pad.h_width_m / 2, pad.h_height_m / 2
    xi = w - pad.h_stroke_m
    cb = pad.h_crossbar_m / 2
    bars_x = _interval_coverage(c, ht, -w, -xi) + _interval_coverage(c, ht, xi, w)
    bars_y = _interval_coverage(c, ht, -h, h)
    cross_x = _interval_coverage(c, ht, -xi, xi)
    cross_y = _interval_coverage(c, ht, -cb, cb)
    h_cov = bars_y[:, None] * bars_x[None, :] + cross_y[:, None] * cross_x[None, :]

    # Distance-based coverage of the annulus; exact to first order in texel size.
    r = np.hypot(c[None, :], c[:, None])
    outer = np.clip((pad.ring_outer_radius_m - r) * px_per_m + 0.5, 0.0, 1.0)
    inner = np.clip((pad.ring_inner_radius_m - r) * px_per_m + 0.5, 0.0, 1.0)
    ring_cov = outer - inner

    g = pad.ground_size_m / 2
    if pad.ground_shape == "round":
        alpha = np.clip((g - r) * px_per_m + 0.5, 0.0, 1.0)
    else:
        sq = _interval_coverage(c, ht, -g, g)
        alpha = sq[:, None] * sq[None, :]
    return h_cov, ring_cov, alpha, half_m


@functools.lru_cache(maxsize=64)
def pad_texture(
    pad: PadSpec, px_per_m: float, *, color: bool = False
) -> tuple[NDArray[np.uint8], float]:
    """Top-down texture of the pad: premultiplied grey (or BGR) and alpha.

    Each texel holds the exact area fraction of the H rectangles, the ring
    and the disc (a square, or round: ``pad.ground_shape``) inside it
    (box-filtered, hence antialiased with no edge shift). Texel
    ``(row j, column i)`` is centred at pad-frame
    ``x = (i + 0.5) / px_per_m - half_m``, ``y = (j + 0.5) / px_per_m - half_m``.

    Parameters
    ----------
    pad : PadSpec
    px_per_m : float
        Texture resolution, texels per metre.
    color : bool
        BGR from ``pad.color_bgr`` instead of the grey levels.

    Returns
    -------
    texture : ndarray, (N, N, 2) or (N, N, 4) uint8
        Reflectance times coverage of the disc (grey levels or B, G, R,
        premultiplied), then that coverage (0-255).
    half_m : float
        Half the side of the texture, metres (the disc plus a texel margin).
    """
    if not (math.isfinite(px_per_m) and px_per_m > 0):
        raise ValueError(f"px_per_m must be positive, got {px_per_m!r}")
    h_cov, ring_cov, alpha, half_m = _pad_coverage(pad, px_per_m)
    if color:
        levels = [pad.color_bgr(part) for part in ("h", "ring", "ground")]
        channels = [tuple(c[k] for c in levels) for k in range(3)]
    else:
        channels = [(pad.h_gray, pad.ring_gray, pad.ground_gray)]
    texture = np.empty((*alpha.shape, len(channels) + 1), dtype=np.uint8)
    for k, (h_level, ring_level, ground_level) in enumerate(channels):
        value = ground_level * (1.0 - ring_cov - h_cov) + ring_level * ring_cov + h_level * h_cov
        texture[..., k] = np.clip(np.rint(value * alpha), 0, 255)
    texture[..., -1] = np.clip(np.rint(255.0 * alpha), 0, 255)
    texture.setflags(write=False)
    return texture, half_m


def _texel_to_plane(px_per_m: float, half_m: float) -> NDArray[np.float64]:
    """3x3 map from texel (column, row) to plane metres, texel centres at +0.5."""
    k = 1.0 / px_per_m
    return np.array([[k, 0.0, 0.5 * k - half_m], [0.0, k, 0.5 * k - half_m], [0.0, 0.0, 1.0]])


def _scale_px_per_m(H: NDArray[np.float64], xy_m: NDArray[np.float64]) -> float:
    """Largest stretch (pixels per metre) of the homography at a plane point."""
    p = np.array([xy_m[0], xy_m[1], 1.0])
    q = H @ p
    u, v, wq = q[0] / q[2], q[1] / q[2], q[2]
    J = np.array(
        [
            [(H[0, 0] - u * H[2, 0]) / wq, (H[0, 1] - u * H[2, 1]) / wq],
            [(H[1, 0] - v * H[2, 0]) / wq, (H[1, 1] - v * H[2, 1]) / wq],
        ]
    )
    return float(np.linalg.svd(J, compute_uv=False)[0])


def _level_for(base_px_per_m: float, needed_px_per_m: float, n_levels: int) -> int:
    """Coarsest mip level still at least as fine as the image (no aliasing, no blur)."""
    if needed_px_per_m <= 0:
        return n_levels - 1
    k = math.floor(math.log2(base_px_per_m / needed_px_per_m))
    return min(max(k, 0), n_levels - 1)


def _composite_pad(
    scene: NDArray[np.float32], pad: PadSpec, H_pad: NDArray[np.float64], camera: CameraIntrinsics
) -> None:
    """Warp the pad's texture into ``scene`` (float32 grey levels) in place."""
    g = pad.ground_size_m / 2
    square = np.array([[-g, -g, 1], [g, -g, 1], [g, g, 1], [-g, g, 1]], dtype=np.float64) @ H_pad.T
    if np.any(square[:, 2] <= 0):
        return  # part of the pad is behind the camera; cannot happen for a ground-only view
    square_uv = square[:, :2] / square[:, 2:]
    u0 = max(math.floor(square_uv[:, 0].min()) - 2, 0)
    v0 = max(math.floor(square_uv[:, 1].min()) - 2, 0)
    u1 = min(math.ceil(square_uv[:, 0].max()) + 3, camera.width_px)
    v1 = min(math.ceil(square_uv[:, 1].max()) + 3, camera.height_px)
    if u1 <= u0 or v1 <= v0:
        return

    base = _pad_base_px_per_m(pad)
    n_levels = max(1, int(math.log2(_PAD_TEXTURE_MAX_PX / _PAD_TEXTURE_MIN_PX)) + 1)
    level = _level_for(base, _scale_px_per_m(H_pad, np.zeros(2)), n_levels)
    px_per_m = base / 2**level
    color = scene.ndim == 3
    texture, half_m = pad_texture(pad, px_per_m, color=color)

    shift = np.array([[1.0, 0.0, -u0], [0.0, 1.0, -v0], [0.0, 0.0, 1.0]])
    tex_to_roi = shift @ H_pad @ _texel_to_plane(px_per_m, half_m)
    warped = cv2.warpPerspective(
        texture,
        tex_to_roi,
        (u1 - u0, v1 - v0),
        flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=(0, 0, 0, 0),
    )
    alpha = warped[..., -1].astype(np.float32) * np.float32(1 / 255)
    roi = scene[v0:v1, u0:u1]
    if color:
        roi *= (1.0 - alpha)[..., None]
        roi += warped[..., :3].astype(np.float32)
    else:
        roi *= 1.0 - alpha
        roi += warped[..., 0].astype(np.float32)


# --------------------------------------------------------------------------- the ground


def _ground_image(
    camera: CameraIntrinsics, pose: CameraPose, background: Background | None, color: bool
) -> NDArray[np.float32]:
    """The ground seen from ``pose``, float32 grey levels, (H, W) or (H, W, 3)."""
    shape = (camera.height_px, camera.width_px, 3) if color else (camera.height_px, camera.width_px)
    if background is None:
        return np.full(shape, FLAT_GROUND_GRAY, dtype=np.float32)
    cx, cy = background.center_xy_m
    H_ground = pad_to_image_homography(camera, pose, PadPose(cx, cy, 0.0))
    # Pick the level from the stretch at the ground point on the optical axis.
    H_inv = np.linalg.inv(H_ground)
    q = H_inv @ np.array([camera.cx_px, camera.cy_px, 1.0])
    needed = _scale_px_per_m(H_ground, q[:2] / q[2])
    levels = background.levels_bgr if color else background.levels_gray
    level = _level_for(background.px_per_m, needed, len(levels))
    px_per_m = background.px_per_m / 2**level
    M = H_ground @ _texel_to_plane(px_per_m, background.size_m / 2)
    border = cv2.BORDER_WRAP if background.periodic else cv2.BORDER_REFLECT
    warped = cv2.warpPerspective(
        levels[level],
        M,
        (camera.width_px, camera.height_px),
        flags=cv2.INTER_LINEAR,
        borderMode=border,
    )
    return warped.astype(np.float32)


def _footprint(camera: CameraIntrinsics, pose: CameraPose) -> tuple[float, float]:
    """Tile side (m) covering the view from ``pose`` and the image scale (px/m)."""
    fov_diag = math.hypot(camera.width_px / camera.fx_px, camera.height_px / camera.fy_px)
    tilt = math.hypot(pose.roll_rad, pose.pitch_rad)
    size_m = pose.z_m * fov_diag * 1.3 / max(math.cos(tilt), 0.3) ** 2 + 0.5
    px_per_m = 1.5 * max(camera.fx_px, camera.fy_px) / pose.z_m
    return size_m, min(px_per_m, 2048 / size_m)


def make_background(
    camera: CameraIntrinsics,
    rng: np.random.Generator,
    *,
    kind: str | None = None,
    clutter: bool = True,
    size_m: float = 12.0,
    px_per_m: float | None = None,
    center_xy_m: tuple[float, float] = (0.0, 0.0),
    keep_clear: tuple[tuple[float, float, float], ...] = (),
    n_clutter: int | None = None,
) -> Background:
    """A periodic textured ground with clutter, in world metres.

    Parameters
    ----------
    camera : CameraIntrinsics
        Sets the default resolution (the image scale at 1.5 m altitude,
        capped so the tile stays under 2048 texels a side).
    rng : numpy.random.Generator
        All of the texture and clutter is drawn from it.
    kind : str, optional
        ``"paving"``, ``"grass"`` or ``"concrete"``; default drawn from ``rng``.
    clutter : bool
        Draw pad-like distractors: discs, rings without an H, an H without a
        ring, letters (some inside rings), stripes, bright rectangles.
        Distractors never overlap each other, so they never combine into an
        "H in a circle".
    size_m : float
        Side of the square tile, metres; it repeats beyond that.
    px_per_m : float, optional
        Texels per metre of the finest level.
    center_xy_m : (float, float)
        World position of the tile centre.
    keep_clear : tuple of (x_m, y_m, radius_m)
        World discs left free of clutter (e.g. where the pad will lie).
    n_clutter : int, optional
        Number of distractors to try to place; default about one per 3 m^2
        (at least 4, at most 60).

    Returns
    -------
    Background
    """
    if not isinstance(camera, CameraIntrinsics):
        raise ValueError(f"camera must be a CameraIntrinsics, got {type(camera).__name__}")
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy Generator, got {type(rng).__name__}")
    if kind is None:
        kind = str(rng.choice(BACKGROUND_KINDS))
    if kind not in BACKGROUND_KINDS:
        raise ValueError(f"kind must be one of {', '.join(BACKGROUND_KINDS)}, got {kind!r}")
    if not (math.isfinite(size_m) and size_m > 0):
        raise ValueError(f"size_m must be positive, got {size_m!r}")
    if px_per_m is None:
        px_per_m = min(max(camera.fx_px, camera.fy_px) / 1.5, 2048 / size_m)
    if not (math.isfinite(px_per_m) and px_per_m > 0):
        raise ValueError(f"px_per_m must be positive, got {px_per_m!r}")
    n = round(size_m * px_per_m)
    if not 16 <= n <= 8192:
        raise ValueError(f"size_m * px_per_m must give 16..8192 texels, got {n}")
    if n_clutter is not None and n_clutter < 0:
        raise ValueError(f"n_clutter must be >= 0, got {n_clutter}")
    for disc in keep_clear:
        if len(disc) != 3:
            raise ValueError(f"keep_clear entries must be (x_m, y_m, radius_m), got {disc!r}")
    px_per_m = n / size_m  # whole texels per tile so the tile wraps exactly

    bgr = _ground_texture(kind, n, px_per_m, rng)
    names: tuple[str, ...] = ()
    if clutter:
        background = Background((bgr,), (bgr,), px_per_m, size_m, center_xy_m, kind)
        clear_px = []
        for x, y, r in keep_clear:
            col, row = background.world_to_texel(np.array([[x, y]]))[0]
            clear_px.append((float(col), float(row), float(r * px_per_m)))
        count = n_clutter if n_clutter is not None else int(np.clip(size_m**2 / 3.0, 4, 60))
        names = _draw_clutter(bgr, px_per_m, rng, count, clear_px)
    levels_bgr = [bgr]
    while min(levels_bgr[-1].shape[:2]) >= 32:
        levels_bgr.append(_downsample_periodic(levels_bgr[-1]))
    levels_gray = [cv2.cvtColor(level, cv2.COLOR_BGR2GRAY) for level in levels_bgr]
    for arr in (*levels_bgr, *levels_gray):
        arr.setflags(write=False)
    return Background(
        tuple(levels_bgr), tuple(levels_gray), px_per_m, size_m, center_xy_m, kind, True, names
    )


def _downsample_periodic(image: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """Halve a tile with a 2x2 box filter, keeping texel centres consistent.

    A level-(k+1) texel covers level-k texels 2i and 2i+1, so its centre is
    where ``_texel_to_plane`` puts it at half the resolution. An odd side
    loses its last texel; the tile then wraps with a tiny seam, acceptable
    at the coarse levels where it happens.
    """
    h, w = image.shape[:2]
    even = image[: h - h % 2, : w - w % 2]
    out = cv2.resize(even, (w // 2, h // 2), interpolation=cv2.INTER_AREA)
    return np.asarray(out, dtype=np.uint8)


# --------------------------------------------------------------------------- the camera


@functools.lru_cache(maxsize=16)
def _illumination(
    width_px: int,
    height_px: int,
    vignetting: float,
    gradient: float,
    gradient_angle_rad: float,
    shadow: float,
    shadow_angle_rad: float,
    shadow_offset: float,
) -> NDArray[np.float32] | None:
    """Multiplicative light field (H, W): vignetting, gradient, shadow.

    Cached on the field's own parameters only (not the gain), so a simulator
    that swings the exposure frame to frame still reuses one field.
    """
    if vignetting == 0 and gradient == 0 and shadow == 0:
        return None
    u = (np.arange(width_px, dtype=np.float32) - (width_px - 1) / 2)[None, :]
    v = (np.arange(height_px, dtype=np.float32) - (height_px - 1) / 2)[:, None]
    diag = math.hypot(width_px, height_px) / 2
    field = np.ones((height_px, width_px), dtype=np.float32)
    if vignetting:
        # cos^4-like falloff reaching (1 - vignetting) at the corners
        r2 = (u * u + v * v) / np.float32(diag * diag)
        field *= 1.0 - vignetting * r2 * r2
    if gradient:
        ca, sa = math.cos(gradient_angle_rad), math.sin(gradient_angle_rad)
        field *= 1.0 + gradient * (u * ca + v * sa) / np.float32(2 * diag)
    if shadow:
        ca, sa = math.cos(shadow_angle_rad), math.sin(shadow_angle_rad)
        d = (u * ca + v * sa) / np.float32(2 * diag) - shadow_offset
        softness = 0.02  # of the diagonal: a penumbra of a few pixels to tens
        inside = 1.0 / (1.0 + np.exp(-d / softness))
        field *= 1.0 - shadow * inside
    field.setflags(write=False)
    return field


@functools.lru_cache(maxsize=32)
def _motion_kernel(length_px: float, angle_rad: float) -> NDArray[np.float32]:
    """Normalised line kernel centred on its middle texel (no image shift)."""
    half = math.ceil(length_px / 2) + 1
    size = 2 * half + 1
    kernel = np.zeros((size, size), dtype=np.float64)
    samples = max(math.ceil(length_px * 4), 2)
    t = np.linspace(-length_px / 2, length_px / 2, samples)
    xs = half + t * math.cos(angle_rad)
    ys = half + t * math.sin(angle_rad)
    # bilinear splat: a sub-pixel-exact line whose centroid is the kernel centre
    x0, y0 = np.floor(xs).astype(int), np.floor(ys).astype(int)
    fx, fy = xs - x0, ys - y0
    for dx, dy, wgt in (
        (0, 0, (1 - fx) * (1 - fy)),
        (1, 0, fx * (1 - fy)),
        (0, 1, (1 - fx) * fy),
        (1, 1, fx * fy),
    ):
        np.add.at(kernel, (y0 + dy, x0 + dx), wgt)
    kernel /= kernel.sum()
    out = kernel.astype(np.float32)
    out.setflags(write=False)
    return out


@functools.lru_cache(maxsize=4)
def _noise_pool(height_px: int, width_px: int) -> NDArray[np.float32]:
    """A fixed field of unit Gaussian noise twice the image size.

    Drawing 400k normals a frame would cost more than the rest of the
    render; each frame instead reads a window at an offset drawn from its
    rng, which is as random as any frame-to-frame test can tell.
    """
    pool = np.random.default_rng(_NOISE_POOL_SEED).standard_normal(
        (2 * height_px, 2 * width_px), dtype=np.float32
    )
    pool.setflags(write=False)
    return pool


@functools.lru_cache(maxsize=16)
def _gamma_lut(gamma: float) -> NDArray[np.float32]:
    x = np.linspace(0.0, 1.0, 4096, dtype=np.float64)
    lut = (255.0 * x**gamma + 0.5).astype(np.float32)
    lut.setflags(write=False)
    return lut


def _apply_camera(
    scene: NDArray[np.float32],
    cond: RenderConditions,
    rng: np.random.Generator,
    camera: CameraIntrinsics,
) -> NDArray[np.uint8]:
    """Light, blur, noise, tone curve, quantise, JPEG: scene grey levels -> frame."""
    h, w = scene.shape[:2]
    light = _illumination(
        w,
        h,
        cond.vignetting,
        cond.gradient,
        cond.gradient_angle_rad,
        cond.shadow,
        cond.shadow_angle_rad,
        cond.shadow_offset,
    )
    if light is not None:
        scene *= light[..., None] if scene.ndim == 3 else light
    if cond.gain != 1.0:
        scene *= np.float32(cond.gain)
    if cond.blur_px > 0.5:
        kernel = _motion_kernel(round(cond.blur_px, 2), round(cond.blur_angle_rad, 3))
        scene = np.asarray(cv2.filter2D(scene, -1, kernel, borderType=cv2.BORDER_REFLECT))
    if cond.defocus_sigma_px > 0:
        scene = np.asarray(cv2.GaussianBlur(scene, (0, 0), cond.defocus_sigma_px))
    if cond.noise_sigma > 0:
        pool = _noise_pool(h, w)
        sigma = np.float32(cond.noise_sigma)
        planes = [scene[..., ch] for ch in range(3)] if scene.ndim == 3 else [scene]
        for plane in planes:  # independent noise per channel: one pool window each
            dv, du = int(rng.integers(0, h + 1)), int(rng.integers(0, w + 1))
            plane += sigma * pool[dv : dv + h, du : du + w]
    if cond.gamma != 1.0:
        idx = np.clip(scene * np.float32(4095 / 255), 0, 4095).astype(np.uint16)
        image = np.take(_gamma_lut(cond.gamma), idx).astype(np.uint8)
    else:
        image = np.clip(scene + 0.5, 0, 255).astype(np.uint8)
    if cond.jpeg_quality is not None:
        ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, cond.jpeg_quality])
        if not ok:  # pragma: no cover - OpenCV only fails on an empty image
            raise RuntimeError("JPEG encoding failed")
        flag = cv2.IMREAD_COLOR if image.ndim == 3 else cv2.IMREAD_GRAYSCALE
        image = cv2.imdecode(buf, flag)
    return image


# --------------------------------------------------------------------------- ground textures


def _periodic_noise(n: int, cells: int, rng: np.random.Generator) -> NDArray[np.float32]:
    """Smooth unit-variance value noise on an (n, n) tile with ``cells`` cells a side.

    Bicubic interpolation of a random grid read with wrap-around borders, so
    the tile repeats seamlessly whatever ``n`` is.
    """
    cells = max(int(cells), 2)
    grid = rng.standard_normal((cells, cells)).astype(np.float32)
    k = cells / n
    M = np.array([[k, 0.0, 0.5 * k - 0.5], [0.0, k, 0.5 * k - 0.5]])
    out = cv2.warpAffine(
        grid, M, (n, n), flags=cv2.INTER_CUBIC | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_WRAP
    )
    return out / np.float32(max(float(out.std()), 1e-6))


def _fbm(n: int, px_per_m: float, rng: np.random.Generator, cell_m: tuple[float, ...]) -> Any:
    """Sum of value-noise octaves with cells of the given sizes (metres), amplitude ~ size."""
    size_m = n / px_per_m
    total = np.zeros((n, n), dtype=np.float32)
    weights = np.array(cell_m, dtype=np.float64) ** 0.5
    for c_m, wgt in zip(cell_m, weights / weights.sum(), strict=True):
        cells = round(size_m / c_m)
        if cells >= n // 2:
            continue  # finer than the texels: left to the per-texel speckle
        total += np.float32(wgt) * _periodic_noise(n, cells, rng)
    return total


def _ground_texture(kind: str, n: int, px_per_m: float, rng: np.random.Generator) -> Any:
    """An (n, n, 3) uint8 BGR periodic ground texture of the given kind."""
    speckle = rng.standard_normal((n, n), dtype=np.float32)
    if kind == "paving":
        lum, tint = _paving(n, px_per_m, rng)
        lum += 8.0 * speckle + 12.0 * _fbm(n, px_per_m, rng, (3.0, 0.8))
    elif kind == "grass":
        lum = 95.0 + 22.0 * _fbm(n, px_per_m, rng, (2.0, 0.5, 0.1)) + 20.0 * speckle
        dry = np.clip(_fbm(n, px_per_m, rng, (1.5, 0.4)), 0, None)[..., None]
        green = np.array([0.55, 1.15, 0.75], dtype=np.float32)
        straw = np.array([0.6, 1.0, 1.15], dtype=np.float32)
        tint = green * (1 - 0.5 * dry) + straw * 0.5 * dry
    else:  # concrete
        lum = 150.0 + 14.0 * _fbm(n, px_per_m, rng, (4.0, 1.0, 0.25)) + 7.0 * speckle
        joints_m = float(rng.uniform(2.0, 4.0))
        count = max(round(n / px_per_m / joints_m), 1)
        pitch = n / count
        idx = np.arange(n, dtype=np.float32)
        joint = (idx % pitch) < max(px_per_m * 0.012, 1.0)
        lum[joint, :] -= 45.0
        lum[:, joint] -= 45.0
        tint = np.array([1.0, 1.0, 1.02], dtype=np.float32)
    tinted = lum[..., None] * tint
    return np.clip(tinted, 0, 255).astype(np.uint8)


def _paving(
    n: int, px_per_m: float, rng: np.random.Generator
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Running-bond block paving: per-block brightness and tint, dark joints."""
    block_m = float(rng.uniform(0.08, 0.22))
    nb = max(2 * round(n / px_per_m / block_m / 2), 2)  # even, so the bond wraps
    pitch = n / nb
    r = np.arange(n, dtype=np.float32)
    row_block = np.floor(r / pitch).astype(np.int64) % nb
    col_shift = (row_block % 2) * (pitch / 2)  # odd rows shifted half a block
    cols = r[None, :] + col_shift[:, None].astype(np.float32)
    col_block = np.floor(cols / pitch).astype(np.int64) % nb
    block_lum = rng.normal(165.0, 20.0, size=(nb, nb)).astype(np.float32)
    block_red = rng.uniform(-0.1, 0.35, size=(nb, nb)).astype(np.float32) * (
        rng.random((nb, nb)) < 0.25
    )
    lum = block_lum[row_block[:, None], col_block]
    red = block_red[row_block[:, None], col_block]
    joint_px = max(0.15 * pitch, 1.0)
    in_joint = ((r % pitch) < joint_px)[:, None] | ((cols % pitch) < joint_px)
    lum = np.where(in_joint, np.float32(85.0), lum)
    tint = np.stack([1.0 - red, 1.0 - 0.4 * red, 1.0 + 0.4 * red], axis=-1).astype(np.float32)
    return lum.astype(np.float32), tint


# --------------------------------------------------------------------------- clutter

_CLUTTER_KINDS = ("disc", "ring", "ring_letter", "h", "letters", "stripes", "rect")
_LETTERS = "AXTOEKLMNVWZ8"  # never an H
_SHIFT = 4  # cv2 drawing: coordinates in 1/16 pixel


def _bright_bgr(rng: np.random.Generator) -> tuple[float, float, float]:
    choice = rng.random()
    if choice < 0.6:
        g = float(rng.uniform(200, 255))
        return (g, g, g)
    if choice < 0.8:
        yellow = rng.uniform((0, 180, 210), (60, 230, 250))
        return (float(yellow[0]), float(yellow[1]), float(yellow[2]))
    red = rng.uniform((30, 30, 170), (80, 80, 230))
    return (float(red[0]), float(red[1]), float(red[2]))


def _dark_bgr(rng: np.random.Generator) -> tuple[float, float, float]:
    g = float(rng.uniform(10, 60))
    return (g, g, g)


def _draw_clutter(
    tile: NDArray[np.uint8],
    px_per_m: float,
    rng: np.random.Generator,
    count: int,
    keep_clear_px: list[tuple[float, float, float]],
) -> tuple[str, ...]:
    """Draw up to ``count`` non-overlapping distractors into ``tile`` in place.

    Items are placed by rejection so that their bounding discs (plus a
    margin) neither touch each other nor a ``keep_clear`` disc, measuring
    distance around the wrap, and are drawn at every wrapped copy that
    overlaps the tile so the tile stays periodic.
    """
    n = tile.shape[0]
    placed: list[tuple[float, float, float]] = list(keep_clear_px)
    names: list[str] = []
    for _ in range(count):
        kind = str(rng.choice(_CLUTTER_KINDS))
        radius_m = float(rng.uniform(0.12, 0.55))
        r_px = radius_m * px_per_m
        if 2 * r_px >= n / 2:
            continue
        for _attempt in range(30):
            cx, cy = rng.uniform(0, n, size=2)
            if all(_wrapped_gap(cx, cy, r_px, q, n) > 0.1 * px_per_m for q in placed):
                break
        else:
            continue
        placed.append((float(cx), float(cy), r_px))
        names.append(kind)
        params = _clutter_params(kind, r_px, rng)
        for ox in (-n, 0, n):
            for oy in (-n, 0, n):
                x, y = cx + ox, cy + oy
                if -r_px <= x <= n + r_px and -r_px <= y <= n + r_px:
                    _draw_item(tile, kind, x, y, r_px, params)
    return tuple(names)


def _wrapped_gap(
    cx: float, cy: float, r: float, other: tuple[float, float, float], n: int
) -> float:
    dx = abs(cx - other[0]) % n
    dy = abs(cy - other[1]) % n
    return math.hypot(min(dx, n - dx), min(dy, n - dy)) - r - other[2]


def _clutter_params(kind: str, r_px: float, rng: np.random.Generator) -> dict[str, Any]:
    """Everything random about one item, drawn once so every wrapped copy matches."""
    return {
        "angle": float(rng.uniform(0, np.pi)),
        "bright": _bright_bgr(rng),
        "dark": _dark_bgr(rng),
        "on_square": bool(rng.random() < 0.5),
        "thick": float(rng.uniform(0.08, 0.25)),
        "aspect": float(rng.uniform(0.5, 1.0)),
        "letter": str(rng.choice(list(_LETTERS))),
        "count": int(rng.integers(3, 7)),
        "dark_item": bool(rng.random() < 0.4),
    }


def _fix(points: NDArray[np.float64]) -> NDArray[np.int32]:
    return np.round(points * (1 << _SHIFT)).astype(np.int32)


def _rotated_rect(cx: float, cy: float, w: float, h: float, angle: float) -> NDArray[np.float64]:
    c, s = math.cos(angle), math.sin(angle)
    local = np.array([[-w, -h], [w, -h], [w, h], [-w, h]]) / 2
    return local @ np.array([[c, s], [-s, c]]) + (cx, cy)


def _draw_item(
    tile: NDArray[np.uint8], kind: str, cx: float, cy: float, r: float, p: dict[str, Any]
) -> None:
    aa = cv2.LINE_AA
    center = (round(cx * (1 << _SHIFT)), round(cy * (1 << _SHIFT)))
    if kind in ("ring", "ring_letter", "h") and p["on_square"]:
        square = _rotated_rect(cx, cy, 2 * r, 2 * r, p["angle"])
        cv2.fillPoly(tile, [_fix(square)], p["dark"], aa, _SHIFT)
    if kind == "disc":
        color = p["dark"] if p["dark_item"] else p["bright"]
        cv2.circle(tile, center, round(0.9 * r * (1 << _SHIFT)), color, -1, aa, _SHIFT)
    elif kind in ("ring", "ring_letter"):
        thick = max(p["thick"] * 0.5 * r, 1.0)
        radius = 0.9 * r - thick / 2
        cv2.circle(
            tile,
            center,
            round(radius * (1 << _SHIFT)),
            p["bright"],
            max(round(thick), 1),
            aa,
            _SHIFT,
        )
        if kind == "ring_letter":
            _draw_letter(tile, p["letter"], cx, cy, 0.9 * (radius - thick), p["bright"])
    elif kind == "h":
        half_h, half_w = 0.6 * r, 0.6 * r * p["aspect"]
        stroke = max(p["thick"] * 1.2, 0.1) * half_w
        ca, sa = math.cos(p["angle"]), math.sin(p["angle"])
        rot = np.array([[ca, sa], [-sa, ca]])
        for x0, x1, y0, y1 in (
            (-half_w, -half_w + stroke, -half_h, half_h),
            (half_w - stroke, half_w, -half_h, half_h),
            (-half_w + stroke, half_w - stroke, -stroke / 2, stroke / 2),
        ):
            quad = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]) @ rot + (cx, cy)
            cv2.fillPoly(tile, [_fix(quad)], p["bright"], aa, _SHIFT)
    elif kind == "letters":
        color = p["dark"] if p["dark_item"] else p["bright"]
        _draw_letter(tile, p["letter"], cx, cy, 0.7 * r, color)
    elif kind == "stripes":
        count = p["count"]
        pitch = 2 * r / count
        c, s = math.cos(p["angle"]), math.sin(p["angle"])
        for k in range(count):
            off = (k + 0.5) * pitch - r
            bar = _rotated_rect(cx - s * off, cy + c * off, 1.6 * r, 0.45 * pitch, p["angle"])
            cv2.fillPoly(tile, [_fix(bar)], p["bright"], aa, _SHIFT)
    else:  # rect
        color = p["dark"] if p["dark_item"] else p["bright"]
        rect = _rotated_rect(cx, cy, 1.3 * r, 1.3 * r * p["aspect"], p["angle"])
        cv2.fillPoly(tile, [_fix(rect)], color, aa, _SHIFT)


def _draw_letter(
    tile: NDArray[np.uint8], letter: str, cx: float, cy: float, half_m: float, color: Any
) -> None:
    """A letter about ``2 * half_m`` texels tall centred on (cx, cy)."""
    font = cv2.FONT_HERSHEY_SIMPLEX
    (w, h), _ = cv2.getTextSize(letter, font, 1.0, 2)
    scale = 2 * half_m / max(h, 1)
    thickness = max(round(scale * 3), 1)
    (w, h), _ = cv2.getTextSize(letter, font, scale, thickness)
    origin = (round(cx - w / 2), round(cy + h / 2))
    cv2.putText(tile, letter, origin, font, scale, color, thickness, cv2.LINE_AA)
