"""The pad's planar model fitted to the image: the 12 corners of a small pad.

Departure from the paper (sections 2.3-3): with the ring under about 40 px of
radius the thresholded H no longer has 12 separable corners. Here, once a
ring candidate is known, the pad's model (H and ring bright on a dark disc,
from the ``PadSpec`` geometry) is aligned to the grey crop by intensity (ECC,
an affine warp), the H's axis from the crop's gradients, tried both ways
round, and the 12 corners are read off the fitted model and labelled by the
paper's rule. The paper's checks stay the acceptance test, measured on the
crop rectified by the fit (``_checks``); the model's correlation with the
image, over the pad and over the H alone, the warp's skew and the ring's
brightness all round are added, because a fitted model can make any bright
blob look like a pad. docs/detection.md says why each is as it is.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, TypedDict, Unpack

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from helipad.corners import label_corners
from helipad.pad import PadSpec


@dataclass(frozen=True)
class FitParams:
    """Settings of the model fit.

    Attributes
    ----------
    work_radius_px : float
        The crop is downscaled so the ring's outer radius is at most this
        (larger pads cost more and gain nothing at this step).
    domain_frac : float
        The model covers the disc of this many ring outer radii (clipped to
        the pad's dark square): the ring and a margin of dark disc around it.
    gauss_size : int
        ECC's pre-blur kernel (odd); widens its basin of convergence.
    max_iterations : int
        ECC iterations per orientation hypothesis.
    min_correlation : float
        Fitted model vs image correlation over the whole model, at least.
    min_h_correlation : float
        The same over the inside of the ring (the H alone), at least: a ring
        with a letter or nothing in it fails here. Rendered pads from 8 to
        12 m measured 0.95-0.99 over the whole model, 0.94-0.98 inside.
    min_axis_ratio : float
        Smaller over larger singular value of the fitted warp: 0.85 is a
        tilt of about 30 degrees.
    max_scale_change : float
        The fitted scale may differ from the candidate's by at most this factor.
    min_ring_evenness : float
        The ring's contrast over the disc inside it, eighth by eighth of a
        turn: the dimmest over the median, at least (a shadow dims some
        eighths to 0.4; a dark square's sides under the ring leave about 0).
    min_start_correlation : float
        Model vs image correlation at the starting warp (the candidate's
        centre, radius and H axis) below which no fit is tried: true pads
        measured 0.88-0.97 on rendered views from 5 to 12 m, Hough candidates
        on pad-free clutter under 0.25 but one at 0.46.
    """

    work_radius_px: float = 24.0
    domain_frac: float = 1.25
    gauss_size: int = 3
    max_iterations: int = 40
    min_correlation: float = 0.75
    min_h_correlation: float = 0.7
    min_axis_ratio: float = 0.85
    max_scale_change: float = 1.35
    min_start_correlation: float = 0.5
    min_ring_evenness: float = 0.3

    def __post_init__(self) -> None:
        if not self.work_radius_px >= 8:
            raise ValueError(f"work_radius_px must be >= 8, got {self.work_radius_px}")
        if not self.domain_frac > 1:
            raise ValueError(f"domain_frac must be > 1, got {self.domain_frac}")
        if self.gauss_size < 1 or self.gauss_size % 2 == 0:
            raise ValueError(f"gauss_size must be odd and positive, got {self.gauss_size}")
        if self.max_iterations < 1:
            raise ValueError(f"max_iterations must be >= 1, got {self.max_iterations}")
        if not 0 < self.min_axis_ratio <= 1:
            raise ValueError(f"min_axis_ratio must be in (0, 1], got {self.min_axis_ratio}")
        if not self.max_scale_change > 1:
            raise ValueError(f"max_scale_change must be > 1, got {self.max_scale_change}")


class _Scores(TypedDict, total=False):
    """The correlations ``PadFit.failed`` may report."""

    correlation: float
    h_correlation: float
    start_correlation: float


@dataclass(frozen=True)
class PadFit:
    """Result of ``fit_pad``; falsy when the model does not fit (``reason`` says why).

    Attributes
    ----------
    corners_uv : ndarray, shape (12, 2)
        The H's corners in label order, frame pixels.
    center_uv : ndarray, shape (2,)
        The fitted pad centre, frame pixels.
    affine : ndarray, shape (2, 3)
        Pad-plane metres to frame pixels.
    inner_radius_px : float
        Equivalent radius of the ring's inner edge, frame pixels.
    correlation, h_correlation : float
        Model vs image correlation over the whole model and inside the ring.
    start_correlation : float
        Over the whole model at the starting warp.
    checks : dict
        ``diag_offset``, ``centroid_offset``, ``area_ratio`` (module docstring).
    half_turn : bool
        As ``helipad.corners.Labelling.half_turn``.
    """

    corners_uv: NDArray[np.float64]
    center_uv: NDArray[np.float64]
    affine: NDArray[np.float64]
    inner_radius_px: float
    correlation: float = float("nan")
    h_correlation: float = float("nan")
    start_correlation: float = float("nan")
    checks: dict[str, float] = field(default_factory=dict)
    half_turn: bool = False
    reason: str = ""

    def __bool__(self) -> bool:
        return not self.reason

    @classmethod
    def failed(cls, reason: str, **values: Unpack[_Scores]) -> PadFit:
        nan = np.full(2, np.nan)
        return cls(
            np.full((12, 2), np.nan),
            nan,
            np.full((2, 3), np.nan),
            float("nan"),
            reason=reason,
            **values,
        )


@dataclass(frozen=True)
class _Model:
    """The pad's model image at one scale (read-only arrays)."""

    image: NDArray[np.float32]  # 1 on the H and the ring, 0 on the disc
    mask: NDArray[np.uint8]  # where the model is known
    h_region: NDArray[np.bool_]  # inside the ring's inner edge (a little in)
    h_area: NDArray[np.bool_]  # within half way from the H's corners to the ring
    ring_area: NDArray[np.bool_]  # from there to a pixel beyond the ring
    ring_px2: float  # the ring's area in model pixels
    ring_sectors: tuple[NDArray[np.bool_], ...]  # fully on the ring, by eighths of a turn
    inside_dark: NDArray[np.bool_]  # fully on the disc, inside the ring
    dark_core: NDArray[np.bool_]  # on the disc a pixel clear of any paint (for its level)
    inside_sectors: tuple[NDArray[np.bool_], ...]  # inside_dark by eighths of a turn
    px_per_m: float
    center_px: float  # model pixel of the pad centre (both axes)
    angle: NDArray[np.float64]  # of each pixel about the centre, radians
    ring_radius: NDArray[np.float64]  # distance from the centre over the ring's mid radius
    rim_radius: NDArray[np.float64]  # the same over the rim's (``rim_sectors``) mid radius
    light_sectors: tuple[NDArray[np.bool_], ...]  # on the ring, by sixteenths of a turn
    rim_sectors: tuple[NDArray[np.bool_], ...]  # on the disc just inside the ring, the same


_N_LIGHT = 16  # sectors of a turn the light across the pad is sampled in


def _coverage(c: NDArray[np.float64], half: float, lo: float, hi: float) -> NDArray[np.float64]:
    """Fraction of each texel ``[c - half, c + half]`` inside ``[lo, hi]``."""
    return np.clip(np.minimum(c + half, hi) - np.maximum(c - half, lo), 0, 2 * half) / (2 * half)


@functools.lru_cache(maxsize=128)
def _model(pad: PadSpec, ring_px: float, domain_frac: float) -> _Model:
    """The model with the ring's outer radius ``ring_px`` model pixels (texel coverage)."""
    ppm = ring_px / pad.ring_outer_radius_m
    half_m = min(domain_frac * pad.ring_outer_radius_m, pad.ground_size_m / 2 * math.sqrt(2))
    n = 2 * math.ceil(half_m * ppm) + 1
    center = (n - 1) / 2
    c = (np.arange(n, dtype=np.float64) - center) / ppm  # texel centres, metres
    ht = 0.5 / ppm
    w, h = pad.h_width_m / 2, pad.h_height_m / 2
    xi, cb = w - pad.h_stroke_m, pad.h_crossbar_m / 2
    bars_x = _coverage(c, ht, -w, -xi) + _coverage(c, ht, xi, w)
    h_cov = (
        _coverage(c, ht, -h, h)[:, None] * bars_x[None, :]
        + _coverage(c, ht, -cb, cb)[:, None] * _coverage(c, ht, -xi, xi)[None, :]
    )
    r = np.hypot(c[None, :], c[:, None])
    ring = np.clip((pad.ring_outer_radius_m - r) * ppm + 0.5, 0, 1) - np.clip(
        (pad.ring_inner_radius_m - r) * ppm + 0.5, 0, 1
    )
    image = (h_cov + ring).astype(np.float32)
    g = pad.ground_size_m / 2
    on_disc: NDArray[np.bool_]
    if pad.ground_shape == "round":  # a round disc: its corners are ground, not disc
        on_disc = r <= g
    else:
        on_disc = (np.abs(c) <= g)[:, None] & (np.abs(c) <= g)[None, :]
    mask = (on_disc & (r <= domain_frac * pad.ring_outer_radius_m)).astype(np.uint8) * 255
    h_region = r <= pad.ring_inner_radius_m - 1.0 / ppm
    half_way = 0.5 * (0.5 * math.hypot(pad.h_width_m, pad.h_height_m) + pad.ring_inner_radius_m)
    h_area = r <= half_way
    ring_area = (r > half_way) & (r <= pad.ring_outer_radius_m + 2.0 / ppm) & (mask > 0)
    ring_px2 = math.pi * (pad.ring_outer_radius_m**2 - pad.ring_inner_radius_m**2) * ppm**2
    core = ring > 0.9
    sector = ((np.arctan2(c[:, None], c[None, :]) + np.pi) / (np.pi / 4)).astype(int) % 8
    ring_sectors = tuple(core & (sector == k) for k in range(8))
    inside_dark = (mask > 0) & (image < 0.01) & (r < pad.ring_inner_radius_m)
    dark = ((mask > 0) & (image < 0.02)).astype(np.uint8)
    eroded = cv2.erode(
        dark, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=0
    )
    dark_core = (eroded if eroded.sum() >= 8 else dark) > 0
    inside_sectors = tuple(inside_dark & (sector == k) for k in range(8))
    # The light's samples all round: sixteenths of the ring (its core where it has one:
    # a thin ring at range may have no texel 0.9 covered) and of the disc inside it.
    angle = np.arctan2(c[:, None], c[None, :])
    sixteenth = ((angle + np.pi) / (np.pi / 8)).astype(int) % _N_LIGHT
    on_ring = core if core.sum() >= 4 * _N_LIGHT else ring > 0.5
    light_sectors = tuple(on_ring & (sixteenth == k) for k in range(_N_LIGHT))
    rim_lo = max(0.7 * pad.ring_inner_radius_m, 0.5 * math.hypot(pad.h_width_m, pad.h_height_m))
    rim = dark_core & (r >= rim_lo) & (r < pad.ring_inner_radius_m)
    rim_sectors = tuple(rim & (sixteenth == k) for k in range(_N_LIGHT))
    ring_radius = r / (0.5 * (pad.ring_inner_radius_m + pad.ring_outer_radius_m))
    rim_radius = r / (0.5 * (rim_lo + pad.ring_inner_radius_m))
    for arr in (
        image,
        mask,
        h_region,
        h_area,
        ring_area,
        inside_dark,
        dark_core,
        *ring_sectors,
        *inside_sectors,
        angle,
        ring_radius,
        rim_radius,
        *light_sectors,
        *rim_sectors,
    ):
        arr.setflags(write=False)
    return _Model(
        image,
        mask,
        h_region,
        h_area,
        ring_area,
        ring_px2,
        ring_sectors,
        inside_dark,
        dark_core,
        inside_sectors,
        ppm,
        center,
        angle,
        ring_radius,
        rim_radius,
        light_sectors,
        rim_sectors,
    )


def _harmonic(
    values: NDArray[np.float64], angle: NDArray[np.float64], rel_radius: NDArray[np.float64]
) -> NDArray[np.float64]:
    """The harmonic function inside a circle with ``values`` on it (equal sectors of a
    turn from -pi), at pixels of ``angle`` and ``rel_radius`` (1 on the circle; beyond
    it, the circle's value): each harmonic of the values fades as ``rel_radius ** k``."""
    n = len(values)
    t = -np.pi + (np.arange(n) + 0.5) * (2 * np.pi / n)
    rho = np.clip(rel_radius, 0, 1)
    out = np.full(angle.shape, float(np.mean(values)))
    for k in range(1, (n - 1) // 2 + 1):  # the Nyquist term has no phase: left out
        a = 2 / n * float(values @ np.cos(k * t))
        b = 2 / n * float(values @ np.sin(k * t))
        out += rho**k * (a * np.cos(k * angle) + b * np.sin(k * angle))
    return out


@functools.lru_cache(maxsize=32)
def _corners_m(pad: PadSpec) -> NDArray[np.float64]:
    corners = pad.corners_m()
    corners.setflags(write=False)
    return corners


def _zncc(a: NDArray[np.float32], b: NDArray[np.float32], where: NDArray[np.bool_]) -> float:
    """Zero-mean normalised correlation of ``a`` and ``b`` over ``where``."""
    x = a[where].astype(np.float64)
    y = b[where].astype(np.float64)
    x -= x.mean()
    y -= y.mean()
    den = math.sqrt(float(x @ x) * float(y @ y))
    return float(x @ y / den) if den > 0 else 0.0


def h_axis_rad(crop: NDArray[np.float32], center: ArrayLike, radius_px: float) -> float:
    """Direction of the H's x axis in a crop, modulo 90 degrees (u towards v, radians).

    The H's edges all run along its two axes, so its gradients point along
    them: the magnitude-weighted mean of 4 times the gradient direction,
    inside ``radius_px`` of ``center``, over 4.
    """
    gx = cv2.Sobel(crop, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(crop, cv2.CV_32F, 0, 1, ksize=3)
    h, w = crop.shape
    c = np.asarray(center, np.float64)
    x0, y0 = max(int(c[0] - radius_px), 0), max(int(c[1] - radius_px), 0)
    x1, y1 = min(int(c[0] + radius_px) + 2, w), min(int(c[1] + radius_px) + 2, h)
    yy, xx = np.ogrid[y0:y1, x0:x1]
    inside = (xx - c[0]) ** 2 + (yy - c[1]) ** 2 <= radius_px**2
    g = (gx[y0:y1, x0:x1] + 1j * gy[y0:y1, x0:x1])[inside].astype(np.complex128)
    # |g|^2 exp(4 i phi) = g^4 / |g|^2: no angles computed.
    z = np.sum(g**4 / np.maximum(np.abs(g) ** 2, 1e-12))
    return float(np.angle(z) / 4)


@dataclass(frozen=True)
class _Start:
    """The crop, model and two starting warps (best first) for one radius guess."""

    rho: float  # the better start's correlation
    crop: NDArray[np.float32]
    valid: NDArray[np.uint8]
    origin: NDArray[np.float64]
    s: float  # work pixels per frame pixel
    model: _Model
    k: float  # work pixels per model pixel at the start
    starts: list[tuple[float, NDArray[np.float32]]]


def _start(
    img: NDArray[np.uint8],
    c0: NDArray[np.float64],
    inner_radius_px: float,
    pad: PadSpec,
    params: FitParams,
) -> _Start:
    """The starting warps for one guess at the ring's inner radius (``fit_pad``)."""
    r_out = inner_radius_px * pad.ring_outer_radius_m / pad.ring_inner_radius_m
    s = min(1.0, params.work_radius_px / r_out)  # work pixels per frame pixel
    half = params.domain_frac * r_out * 1.3 + 3  # frame px: the model plus the fit's room
    crop, valid, origin = _work_crop(img, c0, half, s)
    c_work = (c0 - origin + 0.5) * s - 0.5
    # Model scales in half-pixel steps (so they are cached); the start warp makes up the rest.
    model = _model(pad, max(round(2 * r_out * s) / 2, 4.0), params.domain_frac)
    m_c = model.center_px
    k = r_out * s / (pad.ring_outer_radius_m * model.px_per_m)
    theta0 = h_axis_rad(crop, c_work, 0.9 * inner_radius_px * s)
    known = model.mask > 0
    shape = model.image.shape[::-1]
    starts = []
    for theta in (theta0, theta0 + np.pi / 2):  # the H's axis either way round
        ct, st = k * math.cos(theta), k * math.sin(theta)
        warp = np.array(
            [
                [ct, -st, c_work[0] - (ct * m_c - st * m_c)],
                [st, ct, c_work[1] - (st * m_c + ct * m_c)],
            ],
            np.float32,
        )
        seen = cv2.warpAffine(crop, warp, shape, flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
        starts.append((_zncc(np.asarray(seen, np.float32), model.image, known), warp))
    starts.sort(key=lambda sw: -sw[0])
    return _Start(starts[0][0], crop, valid, origin, s, model, k, starts)


def fit_pad(
    gray: NDArray[np.uint8],
    center_uv: ArrayLike,
    inner_radius_px: float | Sequence[float],
    pad: PadSpec,
    params: FitParams = FitParams(),
) -> PadFit:
    """Fit the pad's model around a ring candidate and read its 12 corners off it.

    Parameters
    ----------
    gray : ndarray, shape (H, W), uint8
        The frame (bright H and ring on a dark disc).
    center_uv : array_like, shape (2,)
        The ring's centre, frame pixels.
    inner_radius_px : float or sequence of float
        The ring's inner-edge radius, frame pixels (a rough value will do:
        the fit corrects it by up to ``params.max_scale_change``), or several
        guesses at it: the fit starts from the one whose start correlates best.
    pad : PadSpec
    params : FitParams

    Returns
    -------
    PadFit
        Falsy with a reason when the model does not fit or a check fails.
    """
    img = np.asarray(gray)
    if img.ndim != 2 or img.dtype != np.uint8:
        raise ValueError(f"gray must be a 2-D uint8 array, got {img.dtype} {img.shape}")
    c0 = np.asarray(center_uv, np.float64).reshape(2)
    radii = np.atleast_1d(np.asarray(inner_radius_px, np.float64)).ravel()
    if not (
        np.all(np.isfinite(c0)) and radii.size and np.all(np.isfinite(radii)) and np.all(radii > 0)
    ):
        raise ValueError("center_uv and inner_radius_px must be finite, the radius positive")
    st = max((_start(img, c0, float(r), pad, params) for r in radii), key=lambda x: x.rho)
    crop, valid, origin, s, model, k, starts = (
        st.crop,
        st.valid,
        st.origin,
        st.s,
        st.model,
        st.k,
        st.starts,
    )
    m_c = model.center_px
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, params.max_iterations, 1e-4)
    shape = model.image.shape[::-1]
    start_rho = st.rho
    warp: NDArray[Any]  # float32 for the ECC, float64 once fitted
    if start_rho < params.min_start_correlation:
        # The cheap gate: most Hough candidates on clutter end here, before any ECC.
        return PadFit.failed(f"start correlation {start_rho:.2f}", start_correlation=start_rho)
    best: tuple[float, NDArray[np.float64]] | None = None
    for rho0, warp in starts:
        if best is not None and (
            rho0 < params.min_start_correlation or best[0] >= params.min_correlation
        ):
            break
        try:
            rho, warp = cv2.findTransformECCWithMask(
                model.image,
                crop,
                model.mask,
                valid,
                warp,
                cv2.MOTION_AFFINE,
                crit,
                params.gauss_size,
            )
        except cv2.error:
            continue  # did not converge (a flat or degenerate crop)
        if best is None or rho > best[0]:
            best = (float(rho), warp.astype(np.float64))
    if best is None:
        return PadFit.failed("model fit did not converge", start_correlation=start_rho)
    rho, warp = best
    a = warp[:, :2]
    sv = np.linalg.svd(a, compute_uv=False)
    if not sv[1] / sv[0] >= params.min_axis_ratio:
        return PadFit.failed(
            f"fitted warp too skewed ({sv[1] / sv[0]:.2f})",
            correlation=rho,
            start_correlation=start_rho,
        )
    scale = math.sqrt(abs(float(np.linalg.det(a)))) / k
    if not 1 / params.max_scale_change <= scale <= params.max_scale_change:
        return PadFit.failed(
            f"fitted scale {scale:.2f} of the candidate's",
            correlation=rho,
            start_correlation=start_rho,
        )
    rectified = np.asarray(
        cv2.warpAffine(
            crop, warp.astype(np.float32), shape, flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
        ),
        np.float32,
    )
    h_rho = _zncc(rectified, model.image, model.h_region)
    if rho < params.min_correlation or h_rho < params.min_h_correlation:
        return PadFit.failed(
            f"model correlation {rho:.2f}, inside the ring {h_rho:.2f}",
            correlation=rho,
            h_correlation=h_rho,
            start_correlation=start_rho,
        )
    # The ring must be bright all the way round (paper property 1, "a bold circle
    # surrounding the H"): a dark square with an H on it and bright ground around
    # correlates with the ring otherwise, the ring lying on the square's corners.
    # Each eighth against the disc next to it: a shadow across the pad dims ring and
    # disc alike (to 0.4 of the light on rendered views), the square's sides leave
    # no contrast at all.
    inside = float(np.median(rectified[model.inside_dark]))
    pairs = zip(model.ring_sectors, model.inside_sectors, strict=True)
    sectors = [
        float(np.median(rectified[sec]))
        - (float(np.median(rectified[near])) if near.sum() >= 3 else inside)
        for sec, near in pairs
    ]
    if min(sectors) < params.min_ring_evenness * float(np.median(sectors)):
        return PadFit.failed(
            f"ring not bright all round ({min(sectors):.0f} of "
            f"{float(np.median(sectors)):.0f} grey levels)",
            correlation=rho,
            h_correlation=h_rho,
            start_correlation=start_rho,
        )
    # Work pixels -> frame pixels, and pad metres -> model pixels -> frame pixels.
    off = 0.5 / s - 0.5  # work pixel w is frame pixel (w + 0.5) / s - 0.5 + origin
    to_frame = np.array([[1 / s, 0, off + origin[0]], [0, 1 / s, off + origin[1]]])
    ppm = model.px_per_m
    m_to_model = np.array([[ppm, 0, m_c], [0, ppm, m_c], [0, 0, 1.0]])
    w3 = np.vstack([warp, [0, 0, 1.0]])
    aff = to_frame @ w3 @ m_to_model  # (2, 3): pad metres -> frame pixels
    corners = _corners_m(pad) @ aff[:, :2].T + aff[:, 2]
    center = aff[:, 2].copy()
    labels = label_corners(corners, center)
    if not labels:
        return PadFit.failed(
            f"labelling: {labels.reason}",
            correlation=rho,
            h_correlation=h_rho,
            start_correlation=start_rho,
        )
    r_in_px = pad.ring_inner_radius_m * math.sqrt(abs(float(np.linalg.det(aff[:, :2]))))
    checks = _checks(rectified, model, pad, c0, center, r_in_px)
    return PadFit(
        labels.corners, center, aff, r_in_px, rho, h_rho, start_rho, checks, labels.half_turn
    )


def _work_crop(
    img: NDArray[np.uint8], center: NDArray[np.float64], half: float, s: float
) -> tuple[NDArray[np.float32], NDArray[np.uint8], NDArray[np.float64]]:
    """Crop of half side ``half`` around ``center`` scaled by ``s``; its valid mask; its origin."""
    h, w = img.shape
    x0, y0 = math.floor(center[0] - half), math.floor(center[1] - half)
    x1, y1 = math.ceil(center[0] + half) + 1, math.ceil(center[1] + half) + 1
    xa, ya, xb, yb = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    if (xa, ya, xb, yb) == (x0, y0, x1, y1):  # wholly in the frame: no copy, all valid
        inside: NDArray[Any] = img[y0:y1, x0:x1]
        if s < 1:
            size = (max(8, round(inside.shape[1] * s)), max(8, round(inside.shape[0] * s)))
            inside = cv2.resize(inside, size, interpolation=cv2.INTER_AREA)
        all_valid = np.full(inside.shape, 255, np.uint8)
        return inside.astype(np.float32), all_valid, np.array([x0, y0], np.float64)
    patch = np.zeros((y1 - y0, x1 - x0), np.uint8)
    valid = np.zeros_like(patch)
    if xb > xa and yb > ya:
        patch[ya - y0 : yb - y0, xa - x0 : xb - x0] = img[ya:yb, xa:xb]
        valid[ya - y0 : yb - y0, xa - x0 : xb - x0] = 255
    if s < 1:
        size = (max(8, round(patch.shape[1] * s)), max(8, round(patch.shape[0] * s)))
        patch = cv2.resize(patch, size, interpolation=cv2.INTER_AREA)
        valid = cv2.resize(valid, size, interpolation=cv2.INTER_NEAREST)
    return patch.astype(np.float32), valid, np.array([x0, y0], np.float64)


def _clip_bias(rectified: NDArray[np.float32], model: _Model, floor: float) -> float:
    """How much a clip at ``floor`` inflates the H's paint mass over the ring's, on
    the model: blurred (the blur that fits the unclipped pixels best), scaled to
    the image's contrast by least squares there, then clipped as the image is."""
    known = model.mask > 0
    lit = known & (rectified > floor + 1)
    if lit.sum() < 12:
        return 1.0
    y = rectified[lit].astype(np.float64)
    best: tuple[float, NDArray[np.float64]] | None = None
    for sigma in (0.5, 0.8, 1.1, 1.5, 2.0):
        p = cv2.GaussianBlur(model.image, (0, 0), sigma).astype(np.float64)
        a = np.column_stack([p[lit], np.ones(int(lit.sum()))])
        (gain, offset), *_ = np.linalg.lstsq(a, y, rcond=None)
        if not gain > 0:
            continue
        pred = np.maximum(gain * p + offset, floor)
        err = float(np.sum((pred[known] - rectified[known]) ** 2))
        if best is None or err < best[0]:
            best = (err, pred - floor)
    if best is None:
        return 1.0
    pred = best[1]
    ring = float(pred[model.ring_area].sum())
    h = float(pred[model.h_area].sum())
    nominal = float(model.image[model.h_area].sum()) / float(model.image[model.ring_area].sum())
    return h / ring / nominal if ring > 0 and h > 0 else 1.0


def _checks(
    rectified: NDArray[np.float32],
    model: _Model,
    pad: PadSpec,
    ring_center_uv: NDArray[np.float64],
    center_uv: NDArray[np.float64],
    r_in_px: float,
) -> dict[str, float]:
    """The paper's three checks on the rectified crop (module docstring)."""
    # The H's area from its paint "mass" (grey levels above the disc's, summed) over
    # the ring's, times the ring's known area: blur and the camera's gain move paint
    # around but keep its mass, where a threshold made a 1.3 px stroke (a thin-stroke
    # pad at range) look twice as wide or half as wide. H and ring are taken to be
    # the same paint (as on every profile).
    # The disc's level where no paint's blur reaches: next to a stroke 2 px wide the
    # blur lifts the disc, and that lift, taken for the disc, hid a third of the H.
    dark = float(np.median(rectified[model.dark_core]))
    excess = rectified - np.float32(dark)
    # A shadow or a light gradient across the pad dims one side's paint: the paint is
    # weighed under the light the ring shows all round, carried inside harmonically
    # (the Poisson extension: each harmonic of the ring's contrast over the turn fades
    # as (r / R) ** k towards the centre). A plane (the first harmonic alone) left a
    # hard shadow edge across a pad moving the H's centroid 0.09-0.10 of the radius.
    # The disc's own level is carried in the same way from the disc just inside the ring
    # (a shadow darkens the disc too, which read as negative paint).
    disc = np.array(
        [float(np.median(rectified[sec])) if sec.sum() >= 3 else dark for sec in model.rim_sectors]
    )
    paint = np.array(
        [float(np.median(rectified[sec])) if sec.any() else np.nan for sec in model.light_sectors]
    )
    contrast = paint - disc
    if np.all(np.isfinite(contrast)) and float(np.median(contrast)) > 0:
        light = _harmonic(contrast, model.angle, model.ring_radius) / float(np.median(contrast))
        level = _harmonic(disc, model.angle, model.rim_radius)
        excess = np.asarray((rectified - level) / np.clip(light, 0.25, None), np.float32)
    ring_mass = float(excess[model.ring_area].sum())
    weights = np.where(model.h_area, excess, 0)
    h_mass = float(weights.sum())
    area_m2 = h_mass / ring_mass * model.ring_px2 / model.px_per_m**2 if ring_mass > 0 else np.inf
    # An overexposed sheet clips the disc: a pixel the paint covers in part loses its
    # paint below the clip, the ring's (thin, mostly partly covered) more than the H's
    # (a print's ring at 8-12 m measured 1.4-1.5 times the H's nominal area). The same
    # clipping applied to the model tells that bias, which is divided out.
    floor = float(rectified[model.mask > 0].min())
    if np.isfinite(area_m2) and np.mean(rectified[model.dark_core] <= floor + 0.5) > 0.5:
        area_m2 /= _clip_bias(rectified, model, floor)
    w = np.clip(weights, 0, None)
    total = float(w.sum())
    r_in_model = pad.ring_inner_radius_m * model.px_per_m
    if total > 0:
        n = w.shape[0]
        idx = np.arange(n) - model.center_px
        off = math.hypot(float(w.sum(axis=0) @ idx) / total, float(w.sum(axis=1) @ idx) / total)
        centroid_offset = off / r_in_model
    else:
        centroid_offset = float("inf")
    return {
        "diag_offset": float(np.linalg.norm(ring_center_uv - center_uv) / r_in_px),
        "centroid_offset": float(centroid_offset),
        "area_ratio": area_m2 / (math.pi * pad.ring_inner_radius_m**2),
    }
