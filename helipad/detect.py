"""Full-frame helipad detection (paper section 2), from a few pixels of ring to the whole frame.

Per frame (``detect``; docs/detection.md has the reasons and measurements):

1. The appearance front-end (``helipad.appearance.pad_gray``): any pad's H and
   ring come out bright on a dark disc.
2. Candidate circles: a gradient Hough transform on an octave pyramid (each
   octave resized so its radius band is ``octave_radius_px`` to twice that:
   bounded radii, one vote threshold for every scale). Without a hint, in
   stages from large radii to small, each with its own strongest circles;
   with ``radius_hint_px``, one band around the hint.
3. Per candidate: a crop with its true offset (black beyond the frame edge),
   thresholded at Otsu's level (the paper's adaptive threshold, per region).
4. Ring refinement: the bright component around the centre at a near-constant
   distance; an ellipse fitted to its inner edge gives the centre and the
   radius ``r_in`` every check uses, and the edge must be an ellipse.
5. H extraction and its 12 corners inside the ring (``helipad.corners``).
   Where that fails, or the ring is too small for corners, the pad's planar
   model is fitted to the image and the corners are read off it
   (``helipad.fit``). Corners within ``EDGE_CLEARANCE_PX`` of the frame's edge
   end the candidate: an H cut by the edge (not in the paper, which assumes the
   pad in view).
6. The paper's three checks (section 2.4), tolerances from the ``PadSpec``:
   diagonal intersection and H centroid within ``center_tolerance`` of the
   centre (over ``r_in``), ``area_ratio`` (H over the area inside the ring's
   inner ellipse) within the pad's range.
7. Several passing candidates (the paper is silent): strongest Hough support
   first, the first clear pass (score at most ``early_exit_score``) ends the
   search, else the best check score wins.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from helipad.corners import (
    CornerParams,
    HCorners,
    convex_quad_areas,
    find_h_corners,
    flatten_light,
)
from helipad.fit import FitParams, PadFit, fit_pad
from helipad.geometry import points_in_frame
from helipad.image import to_gray
from helipad.pad import PadSpec

#: Rays cast from a candidate centre when looking for the ring (5 degree steps).
_N_RAYS = 72
#: Half side of the H crop over the ring's inner radius: the ring's inside and a margin.
_H_CROP = 1.1
#: Frame pixels a stroke's edge spreads by under the blur of a moving, defocused camera.
_BLUR_PX = 2.0
_CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))


@dataclass(frozen=True)
class DetectParams:
    """Detector parameters (defaults: the paper's numbers where it gives them).

    Attributes
    ----------
    corner : CornerParams
        H extraction and Shi-Tomasi settings (``size_px`` = the paper's 228).
    fit : FitParams
        The model fit that takes over from the corner extraction on small
        pads (``helipad.fit``).
    fit_max_radius_px : float
        Candidates whose ring (inner edge) is at most this large and fail the
        paper's corner path are given to the model fit (``helipad.fit``),
        which works at a ring of 24 px whatever the pad's size: so at every
        size (a 2 m orange pad the corner path mislabelled was then found).
    corner_min_radius_px : float
        Rings (inner edge) smaller than this go straight to the model fit:
        the corner path found none of the rendered pads of 13.4 px outer
        radius (11.2 px inner).
    flatten_min_radius_px : float
        Candidates (Hough radius) at least this large on which no pad is found
        are tried again with the light across the ring's crop taken out
        (``flatten_light``); on smaller ones, with strokes of a few blurred
        pixels, it lost rings, and the model fit weighs the light itself.
    confirm_radius_px : float
        A ring (inner edge) under this that passes the paper's checks must
        also pass the model fit: bright ground around a small dark square
        with an H on it passed them as a ring.
    min_radius_px : float
        Smallest Hough radius searched without a hint, frame pixels: the
        inner edge of a ring of 14 px outer radius (the smallest pad the detector must find)
        is 11.7 px on the paper pad; 10 leaves a margin.
    split_radius_px : float
        Without a hint, radii from ``min_radius_px`` to this are a band of
        their own, searched last (step 2).
    max_radius_frac : float
        Largest Hough radius searched, as a fraction of the frame's longer side.
    octave_radius_px : float
        Each octave is resized so its smallest radius appears this large
        (its band runs to twice this). Bounds the Hough radius range.
    canny_frac : float
        Edges that vote: Canny's upper threshold is a step of this fraction
        of the octave image's grey-level spread (99th - 1st percentile), so
        low light and bright sun vote alike.
    hough_votes : float
        The paper's "above a certain decided number of votes", as a fraction
        of the circle's circumference: 1 is one complete edge circle (a ring
        has two, and the H inside adds more: true pads measured 2.0-5.0 on
        real and rendered frames). 1.5 keeps a ring cut to three quarters by
        the frame edge and drops single edge circles (discs, cobbles).
    max_candidates_per_octave : int
        Strongest Hough circles kept per octave.
    max_candidates : int
        Candidates processed per frame (strongest first, over all octaves).
    hint_tolerance : float
        With ``radius_hint_px``, radii within this fraction of the hint are searched.
    crop_margin : float
        Half side of the candidate crop over the Hough radius (the Hough circle
        can be the ring's inner or outer edge, and off centre).
    ring_max_spread : float
        The ring's pixels lie at a near-constant distance: radial standard
        deviation over mean distance at most this.
    ring_max_residual : float
        The ring's inner edge must be an ellipse (a circle on the ground seen
        by a pinhole camera): the median distance of its points from the
        fitted ellipse, over its radius, at most this. Rendered and real pads
        measured 0.001-0.005; the bright ground around a dark square with an
        H on it (clutter that passed every other check as a ring) 0.08-0.1.
    ring_min_coverage : float
        Fraction of directions (out of 36) the ring must cover; less than 1 so
        a ring cut by the frame edge or partly occluded is still a ring.
    ring_size_px : int
        Side the candidate crop is resized to for the ring fit (step 4), at
        most; a crop of side S is resized to ``max(96, 4 S)`` when that is less.
    keep_shrink : float
        The H is searched inside the ring's inner ellipse scaled by this, to
        stay clear of the ring's blurred edge.
    early_exit_score : float
        A candidate that passes every check with a check score (step 7) at most
        this is taken at once, and the weaker candidates are not examined. A
        passing score is below 3; true pads measured 0.16-0.65 on rendered
        frames, and the first passing candidate was the best-scoring one on
        every frame of the benchmark. Negative: examine every candidate.
    """

    corner: CornerParams = field(default_factory=CornerParams)
    fit: FitParams = field(default_factory=FitParams)
    fit_max_radius_px: float = 400.0
    corner_min_radius_px: float = 11.0
    flatten_min_radius_px: float = 24.0
    confirm_radius_px: float = 18.0
    min_radius_px: float = 10.0
    split_radius_px: float = 16.0
    max_radius_frac: float = 0.5
    octave_radius_px: float = 6.0
    canny_frac: float = 0.25
    hough_votes: float = 1.5
    max_candidates_per_octave: int = 6
    max_candidates: int = 8
    hint_tolerance: float = 0.4
    crop_margin: float = 1.5
    ring_max_spread: float = 0.2
    ring_max_residual: float = 0.03
    ring_min_coverage: float = 0.4
    keep_shrink: float = 0.92
    ring_size_px: int = 160
    early_exit_score: float = 1.0

    def __post_init__(self) -> None:
        if not self.min_radius_px > 2:
            raise ValueError(f"min_radius_px must be > 2, got {self.min_radius_px}")
        if not 0 < self.max_radius_frac <= 2:
            raise ValueError(f"max_radius_frac must be in (0, 2], got {self.max_radius_frac}")
        if not self.octave_radius_px >= 3:
            raise ValueError(f"octave_radius_px must be >= 3, got {self.octave_radius_px}")
        if self.max_candidates < 1 or self.max_candidates_per_octave < 1:
            raise ValueError("max_candidates and max_candidates_per_octave must be >= 1")
        if not self.crop_margin > 1:
            raise ValueError(f"crop_margin must be > 1, got {self.crop_margin}")
        if not 0 < self.keep_shrink <= 1:
            raise ValueError(f"keep_shrink must be in (0, 1], got {self.keep_shrink}")


@dataclass(frozen=True)
class Ring:
    """The ring fitted to a candidate, frame pixels.

    Attributes
    ----------
    center_uv : ndarray, shape (2,)
        Centre of the inner-edge ellipse.
    inner_axes_px : (float, float)
        Semi-axes of the inner-edge ellipse.
    angle_deg : float
        Ellipse orientation (OpenCV ``RotatedRect`` convention).
    outer_radius_px : float
        Equivalent radius of the outer edge (NaN when not fitted).
    edge_residual : float
        Median distance of the inner-edge points from the fitted ellipse, over
        its equivalent radius (NaN when not measured): a round edge measures
        about 0.01, the inside of a square 0.05 or more.
    """

    center_uv: NDArray[np.float64]
    inner_axes_px: tuple[float, float]
    angle_deg: float
    outer_radius_px: float
    edge_residual: float = float("nan")

    @property
    def inner_radius_px(self) -> float:
        """Equivalent circle radius of the inner edge, ``sqrt(a * b)``."""
        return float(np.sqrt(self.inner_axes_px[0] * self.inner_axes_px[1]))

    @property
    def inner_area_px(self) -> float:
        return float(np.pi * self.inner_axes_px[0] * self.inner_axes_px[1])


@dataclass(frozen=True)
class Candidate:
    """One Hough candidate and what became of it (for annotation and debugging)."""

    hough_uv: tuple[float, float]
    hough_radius_px: float
    ring: Ring | None = None
    checks: dict[str, float] = field(default_factory=dict)
    passed: bool = False
    reason: str = ""


@dataclass(frozen=True)
class Detection:
    """Result of ``detect``; falsy when no pad was found.

    Attributes
    ----------
    center_uv : ndarray, shape (2,)
        Refined pad centre (the ring's inner-edge ellipse centre), pixels.
    radius_px : float
        The ring's inner-edge radius (equivalent circle), pixels.
    corners_uv : ndarray, shape (12, 2)
        The H's corners in label order (``helipad.corners``), pixels.
    checks : dict
        Measured ``diag_offset``, ``centroid_offset`` (fractions of
        ``radius_px``) and ``area_ratio``.
    half_turn : bool
        See ``helipad.corners.Labelling.half_turn``.
    bbox_uv : (float, float, float, float)
        ``(x, y, w, h)`` around the H, pixels, for the tracker.
    ring : Ring or None
    candidates : list of Candidate
        Every candidate examined, for annotation.
    """

    center_uv: NDArray[np.float64]
    radius_px: float
    corners_uv: NDArray[np.float64]
    checks: dict[str, float]
    half_turn: bool
    bbox_uv: tuple[float, float, float, float]
    ring: Ring | None = None
    candidates: list[Candidate] = field(default_factory=list)
    found: bool = True

    def __bool__(self) -> bool:
        return self.found

    @classmethod
    def none(cls, candidates: list[Candidate]) -> Detection:
        return cls(
            np.full(2, np.nan),
            float("nan"),
            np.full((12, 2), np.nan),
            {},
            False,
            (0.0, 0.0, 0.0, 0.0),
            None,
            candidates,
            found=False,
        )


# --------------------------------------------------------------------------- checks


@dataclass(frozen=True)
class AreaCheck:
    """Result of ``area_check``; truthy when the ratio is in the pad's range."""

    ratio: float
    circle_area_px: float
    passed: bool

    def __bool__(self) -> bool:
        return self.passed


def area_check(
    h_area_px: float,
    pad: PadSpec,
    *,
    inner_radius_px: float | None = None,
    inner_area_px: float | None = None,
    corners_uv: ArrayLike | None = None,
) -> AreaCheck:
    """Paper section 2.4's area check, reusable every frame by the tracker (section 4).

    ``ratio = H area / area inside the ring's inner edge``, accepted within
    ``pad.area_ratio_min .. pad.area_ratio_max``. Give the circle as exactly one of:

    Parameters
    ----------
    h_area_px : float
        Area of the extracted H, pixels squared.
    pad : PadSpec
    inner_radius_px : float, optional
        Radius of the ring's inner edge, pixels.
    inner_area_px : float, optional
        Area inside the ring's inner edge (e.g. ``pi * a * b`` of a fitted ellipse).
    corners_uv : array_like, shape (12, 2), optional
        Labelled corners: the inner-edge area is predicted from the outer
        quadrilateral (labels 0-3) by the pad's geometry, for a tracker that
        sees the H but not the ring.

    Returns
    -------
    AreaCheck
    """
    given = [v is not None for v in (inner_radius_px, inner_area_px, corners_uv)]
    if sum(given) != 1:
        raise ValueError("give exactly one of inner_radius_px, inner_area_px, corners_uv")
    if not np.isfinite(h_area_px) or h_area_px < 0:
        raise ValueError(f"h_area_px must be finite and >= 0, got {h_area_px!r}")
    if inner_radius_px is not None:
        circle = float(np.pi * inner_radius_px**2)
    elif inner_area_px is not None:
        circle = float(inner_area_px)
    else:
        pts = np.asarray(corners_uv, dtype=np.float64)
        if pts.shape != (12, 2):
            raise ValueError(f"corners_uv must have shape (12, 2), got {pts.shape}")
        quad = float(convex_quad_areas(pts[:4], np.arange(4)[None])[0])
        outline_m2 = pad.h_width_m * pad.h_height_m
        circle = quad * np.pi * pad.ring_inner_radius_m**2 / outline_m2 if np.isfinite(quad) else 0
    if not circle > 0:
        return AreaCheck(float("nan"), circle, False)
    ratio = float(h_area_px / circle)
    return AreaCheck(ratio, circle, pad.area_ratio_min <= ratio <= pad.area_ratio_max)


def diagonal_intersection(quad_uv: ArrayLike) -> NDArray[np.float64]:
    """Intersection of the diagonals 0-2 and 1-3 of an ordered quadrilateral ``(4, 2)``.

    NaN when the diagonals are parallel.
    """
    q = np.asarray(quad_uv, dtype=np.float64)
    if q.shape != (4, 2):
        raise ValueError(f"quad_uv must have shape (4, 2), got {q.shape}")
    d1, d2 = q[2] - q[0], q[3] - q[1]
    denom = d1[0] * d2[1] - d1[1] * d2[0]
    if abs(denom) < 1e-12:
        return np.full(2, np.nan)
    w = q[1] - q[0]
    t = (w[0] * d2[1] - w[1] * d2[0]) / denom
    return q[0] + t * d1


def elimination_checks(
    h: HCorners,
    center_uv: ArrayLike,
    inner_radius_px: float,
    inner_area_px: float,
    pad: PadSpec,
) -> tuple[dict[str, float], bool]:
    """The three checks of paper section 2.4 on an extracted H.

    Returns
    -------
    checks : dict
        ``diag_offset`` and ``centroid_offset`` (fractions of ``inner_radius_px``)
        and ``area_ratio``.
    passed : bool
    """
    c = np.asarray(center_uv, dtype=np.float64)
    diag = diagonal_intersection(h.corners_uv[:4])
    diag_offset = float(np.linalg.norm(diag - c) / inner_radius_px)
    centroid_offset = float(np.linalg.norm(h.centroid_uv - c) / inner_radius_px)
    area = area_check(h.area_px, pad, inner_area_px=inner_area_px)
    checks = {
        "diag_offset": diag_offset,
        "centroid_offset": centroid_offset,
        "area_ratio": area.ratio,
    }
    passed = bool(
        diag_offset <= pad.center_tolerance
        and centroid_offset <= pad.center_tolerance
        and area.passed
    )
    return checks, passed


def _score(checks: dict[str, float], pad: PadSpec) -> float:
    mid = 0.5 * (pad.area_ratio_min + pad.area_ratio_max)
    half = 0.5 * (pad.area_ratio_max - pad.area_ratio_min)
    return (
        checks["diag_offset"] / pad.center_tolerance
        + checks["centroid_offset"] / pad.center_tolerance
        + abs(checks["area_ratio"] - mid) / half
    )


# --------------------------------------------------------------------------- candidates


#: The smallest frame side examined (a 16 px frame holds no ring worth fitting).
MIN_FRAME_SIDE_PX = 16


def _contrast(small: NDArray[np.uint8]) -> float:
    """Grey-level spread of an image: 99th minus 1st percentile (robust to outliers)."""
    hist = np.cumsum(cv2.calcHist([small], [0], None, [256], [0, 256]).ravel())
    total = hist[-1]
    lo = int(np.searchsorted(hist, 0.01 * total))
    hi = int(np.searchsorted(hist, 0.99 * total))
    return float(max(hi - lo, 1))


def _octave_peaks(
    small: NDArray[np.uint8], r_lo: float, r_hi: float, params: DetectParams
) -> tuple[list[tuple[int, int, float]], NDArray[Any]]:
    """Gradient Hough on one octave: its peaks ``(u, v, support)`` in octave pixels, best
    first, and the edge image (for ``_peak_radius``).

    Every Canny edge pixel votes for the centres at distance ``r`` along and
    against its gradient, for each integer ``r`` in the band (a bright ring has
    edges facing both ways). ``support`` is the votes in a 3x3 neighbourhood
    divided by the circumference ``2 pi r``: about 1 per complete edge circle,
    whatever the scale, which is what makes a single vote threshold meaningful
    at every octave.
    """
    h, w = small.shape
    contrast = _contrast(small)
    high = 4.0 * params.canny_frac * contrast  # a 3x3 Sobel sees a step of d as 4 d
    # One 3x3 Sobel serves Canny and the vote directions.
    gx_img, gy_img = cv2.spatialGradient(small, borderType=cv2.BORDER_REPLICATE)
    edges = cv2.Canny(gx_img, gy_img, 0.5 * high, high, L2gradient=True)
    ys, xs = np.nonzero(edges)
    if len(xs) < 8:
        return [], edges
    gx = gx_img[ys, xs].astype(np.float32)
    gy = gy_img[ys, xs].astype(np.float32)
    norm = np.maximum(np.hypot(gx, gy), 1e-6)
    dx, dy = gx / norm, gy / norm
    radii = np.arange(int(np.floor(r_lo)), int(np.ceil(r_hi)) + 1, dtype=np.float32)
    # Votes go into an accumulator with a border of the largest radius, so no vote
    # needs a bounds test; a vote's flat index is the pixel's plus a per-radius
    # offset, and the vote against the gradient is the same offset negated.
    border = int(radii[-1]) + 1
    wp = w + 2 * border
    size = (h + 2 * border) * wp
    base = (ys + border) * wp + (xs + border)  # intp: what bincount takes without a copy
    offset = (np.rint(radii[:, None] * dy) * wp + np.rint(radii[:, None] * dx)).astype(np.intp)
    # All radii in one weighted bincount, a vote weighing 1 / (2 pi r): cheaper than
    # integer counts per radius summed one by one (docs/detection.md, step 2).
    n_edges = len(base)
    votes = np.empty((len(radii), 2 * n_edges), np.intp)  # row r: along, then against
    np.add(base, offset, out=votes[:, :n_edges])
    np.subtract(base, offset, out=votes[:, n_edges:])
    weights = np.repeat(1.0 / (2 * np.pi * radii.astype(np.float64)), 2 * n_edges)
    acc = np.bincount(votes.ravel(), weights=weights, minlength=size)
    acc_img = acc.reshape(h + 2 * border, wp)[border : border + h, border : border + w]
    score = cv2.boxFilter(acc_img.astype(np.float32), -1, (3, 3), normalize=False)
    k = max(3, int(2 * r_lo) | 1)
    peaks = (score >= cv2.dilate(score, np.ones((k, k), np.uint8))) & (score >= params.hough_votes)
    pv, pu = np.nonzero(peaks)
    order = np.argsort(-score[pv, pu])[: params.max_candidates_per_octave]
    return [(int(pu[i]), int(pv[i]), float(score[pv[i], pu[i]])) for i in order], edges


def _peak_radius(edges: NDArray[Any], pu: int, pv: int, r_lo: float, r_hi: float) -> float | None:
    """A Hough peak's radius: the most supported distance of the edge pixels from it, per
    unit of circumference (only the edges within reach can be in the band); None when no
    edge is in the band."""
    reach = int(np.ceil(r_hi)) + 1
    u0, v0 = max(pu - reach, 0), max(pv - reach, 0)
    ey, ex = np.nonzero(edges[v0 : pv + reach + 1, u0 : pu + reach + 1])
    d = np.hypot(ex + (u0 - pu), ey + (v0 - pv))
    hist = np.bincount(np.rint(d[(d >= r_lo) & (d <= r_hi)]).astype(np.intp))
    if hist.size == 0:
        return None
    return float(np.argmax(hist / np.maximum(np.arange(hist.size), 1)))


def _octave_circles(
    small: NDArray[np.uint8], r_lo: float, r_hi: float, params: DetectParams
) -> list[tuple[float, float, float, float]]:
    """Gradient Hough on one octave: ``(u, v, r, support)`` in octave pixels, best first
    (``_octave_peaks``, each with its ``_peak_radius``)."""
    peaks, edges = _octave_peaks(small, r_lo, r_hi, params)
    out = []
    for pu, pv, support in peaks:
        r = _peak_radius(edges, pu, pv, r_lo, r_hi)
        if r is not None:
            out.append((float(pu), float(pv), r, support))
    return out


@dataclass(frozen=True)
class _Octave:
    """One octave of the Hough pyramid: the resized frame and its radius band."""

    image: NDArray[np.uint8]
    r_lo_px: float  # band, octave pixels
    r_hi_px: float
    sx: float  # octave pixels per frame pixel
    sy: float


def _stages(
    shape: tuple[int, int], params: DetectParams, radius_hint_px: float | None
) -> list[list[tuple[float, float]]]:
    """Radius bands ``(r_lo, r_hi)`` (frame pixels) in the order they are searched.

    Without a hint (module docstring, step 2): the bands double from
    ``split_radius_px``; the ones from twice that up are searched first, then
    the band from ``split_radius_px``, then the small-pad band from
    ``min_radius_px`` (the most pixels and texture edges: searched only when
    the others hold no clear pass). With a hint: one band, the hint's
    tolerance either side of it.
    """
    if radius_hint_px is not None:
        if not (np.isfinite(radius_hint_px) and radius_hint_px > 0):
            raise ValueError(f"radius_hint_px must be positive, got {radius_hint_px!r}")
        # One band around the hint: one Hough, where two octaves cost more.
        r_min = max(radius_hint_px * (1 - params.hint_tolerance), 2.0)
        return [[(r_min, radius_hint_px * (1 + params.hint_tolerance))]]
    else:
        r_min = params.min_radius_px
        r_max = params.max_radius_frac * max(shape)
        edges = [r_min] if r_min < params.split_radius_px else []
        r = max(params.split_radius_px, r_min)
        while r < r_max:
            edges.append(r)
            r *= 2
    bands = [
        (lo, min(hi, r_max))
        for lo, hi in zip(edges, [*edges[1:], r_max], strict=True)
        if lo < r_max
    ]
    if r_min >= params.split_radius_px:
        return [bands[1:], bands[:1]] if len(bands) > 1 else [bands]
    stages = [bands[2:], bands[1:2], bands[:1]]
    return [st for st in stages if st]


def _pyramid(
    gray: NDArray[np.uint8],
    bands: list[tuple[float, float]],
    params: DetectParams,
    cache: dict[float, NDArray[np.uint8]],
) -> list[_Octave]:
    """Octave images for some bands: each resized so its band lies within
    ``octave_radius_px`` to twice that.

    Each image is made from the smallest already made (``cache``, by scale) that is
    still finer than it: halving is cheap, and a coarse stage never pays for a fine one.
    """
    out = []
    for r_lo, r_hi in bands:
        # The band spans at most octave_radius_px to twice that, whatever its width
        # (a hint's band is 2.3 times wide: it starts lower, at 5.1 px).
        target = min(1.0, params.octave_radius_px / r_lo, 2 * params.octave_radius_px / r_hi)
        if target not in cache:
            finer = [k for k in cache if k > target]
            src_scale = min(finer) if finer else 1.0
            src = cache[src_scale] if finer else gray
            cache[target] = _downscale(src, target / src_scale)
        small = cache[target]
        sx, sy = small.shape[1] / gray.shape[1], small.shape[0] / gray.shape[0]
        out.append(_Octave(small, r_lo * sx, r_hi * sx, sx, sy))
    return out


def _downscale(image: NDArray[np.uint8], factor: float) -> NDArray[np.uint8]:
    """Area-average ``image`` down by ``factor`` <= 1: exact halvings first (cv2's fast
    path, some 20x cheaper than a fractional INTER_AREA at 856x480), then the rest."""
    out: NDArray[Any] = image  # uint8 throughout (INTER_AREA keeps the dtype)
    while factor <= 0.5 + 1e-9:
        out = cv2.resize(out, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
        factor *= 2
    if factor < 1 - 1e-9:
        out = cv2.resize(out, None, fx=factor, fy=factor, interpolation=cv2.INTER_AREA)
    return np.asarray(out, np.uint8)


def _octaves(
    gray: NDArray[np.uint8], params: DetectParams, radius_hint_px: float | None
) -> list[_Octave]:
    """Every octave of the search, finest first (module docstring, step 2)."""
    bands = sorted(b for st in _stages(gray.shape, params, radius_hint_px) for b in st)
    return _pyramid(gray, bands, params, {})


_Circle = tuple[float, float, float, float]


def _circles(octaves: list[_Octave], params: DetectParams) -> list[_Circle]:
    """Hough circles ``(u, v, r, support)`` of some octaves in frame pixels, unsorted."""
    found: list[_Circle] = []
    for o in octaves:
        for u, v, r, support in _octave_circles(o.image, o.r_lo_px, o.r_hi_px, params):
            # Octave pixel centres back to frame pixels.
            found.append(((u + 0.5) / o.sx - 0.5, (v + 0.5) / o.sy - 0.5, r / o.sx, support))
    return found


def _strongest_circles(
    octaves: list[_Octave], params: DetectParams
) -> Iterator[tuple[float, float, float]]:
    """The ``params.max_candidates`` strongest circles ``(u, v, r)`` of some octaves in
    frame pixels, strongest first: those of ``_circles``, each radius measured only when
    the search reaches its circle (most frames stop at the first)."""
    peaks: list[tuple[float, _Octave, int, int, NDArray[Any]]] = []
    for o in octaves:
        found, edges = _octave_peaks(o.image, o.r_lo_px, o.r_hi_px, params)
        peaks.extend((support, o, pu, pv, edges) for pu, pv, support in found)
    peaks.sort(key=lambda p: -p[0])  # stable: ties keep their octave order, as in _circles
    n = 0
    for _, o, pu, pv, edges in peaks:
        if n >= params.max_candidates:
            return
        r = _peak_radius(edges, pu, pv, o.r_lo_px, o.r_hi_px)
        if r is None:
            continue
        n += 1
        # Octave pixel centres back to frame pixels.
        yield ((pu + 0.5) / o.sx - 0.5, (pv + 0.5) / o.sy - 0.5, r / o.sx)


def hough_candidates(
    gray: NDArray[np.uint8],
    params: DetectParams = DetectParams(),
    *,
    radius_hint_px: float | None = None,
) -> list[tuple[float, float, float]]:
    """Circle candidates ``(u, v, r)`` in frame pixels, by decreasing Hough support.

    See the module docstring, step 2.
    """
    gray = to_gray(gray, "gray", min_side_px=MIN_FRAME_SIDE_PX)
    found = _circles(_octaves(gray, params, radius_hint_px), params)
    found.sort(key=lambda c: -c[3])
    return [(u, v, r) for u, v, r, _ in found]


def _crop(gray: NDArray[np.uint8], center: NDArray, half: float) -> tuple[NDArray, NDArray]:
    """Square crop of side ``2 * half`` around ``center``; outside the frame is black.

    Returns the crop and its true origin (frame position of its pixel (0, 0)),
    which is negative when the circle is cut by the top or left edge.
    """
    h, w = gray.shape
    x0, y0 = round(center[0] - half), round(center[1] - half)
    side = max(8, round(2 * half))
    xa, ya = max(x0, 0), max(y0, 0)
    xb, yb = min(x0 + side, w), min(y0 + side, h)
    if xb <= xa or yb <= ya:
        return np.zeros((side, side), np.uint8), np.array([x0, y0], np.float64)
    patch: NDArray[Any] = gray[ya:yb, xa:xb]
    if (xa, ya, xb, yb) != (x0, y0, x0 + side, y0 + side):
        patch = cv2.copyMakeBorder(
            patch, ya - y0, y0 + side - yb, xa - x0, x0 + side - xb, cv2.BORDER_CONSTANT, value=0
        )
    return patch, np.array([x0, y0], np.float64)


#: Frame pixels an H corner must keep from the frame's edge (module docstring, step 5).
EDGE_CLEARANCE_PX = 1.5


def _corners_in_view(corners_uv: NDArray[np.float64], shape: tuple[int, ...]) -> bool:
    """Whether every corner lies at least ``EDGE_CLEARANCE_PX`` inside the frame.

    A crop is black beyond the frame, so an H that runs out of the view ends in a
    straight cut along the frame's edge, whose ends pass for the H's corners (and
    can pass the checks too): 9 px off on a rendered view. A corner at the edge
    cannot be measured either (its sub-pixel window leaves the frame)."""
    return points_in_frame(corners_uv, shape[1], shape[0], EDGE_CLEARANCE_PX)


def light_window_px(pad: PadSpec, ring_outer_px: float) -> float:
    """``flatten_light``'s square for a ring of outer radius ``ring_outer_px``: 1.5
    times the pad's widest stroke (H bar, crossbar or ring) at that scale, plus the
    blur's reach (``_BLUR_PX`` each side): a square a blurred stroke holds would take
    the stroke's paint for ground (a print at 10 m lost its ring)."""
    ring_m = pad.ring_outer_radius_m - pad.ring_inner_radius_m
    widest = max(pad.h_stroke_m, pad.h_crossbar_m, ring_m)
    return 1.5 * widest / pad.ring_outer_radius_m * ring_outer_px + 2 * _BLUR_PX


def fit_ring(
    patch: NDArray[np.uint8],
    center_px: ArrayLike,
    radius_px: float,
    params: DetectParams = DetectParams(),
    light_window: float | None = None,
) -> Ring | None:
    """Fit the ring's edges around a candidate in a square crop; None when there is no ring.

    Works at a normalised size (``ring_size_px``): Otsu threshold, components, then
    rays from the candidate centre. The ring is the bright component whose
    nearest pixel in each direction lies at a near-constant distance over
    enough directions; those nearest pixels are its inner edge, fitted with
    an ellipse, twice (the second time from the refined centre). Taking the
    *nearest* pixel per direction keeps the fit clean when the ring merges
    with bright ground beyond a mat's edge, and a ring cut by the frame edge
    simply has fewer directions.

    Parameters
    ----------
    patch : ndarray, shape (S, S), uint8
        Grey crop around the candidate.
    center_px : array_like, shape (2,)
        The Hough centre, crop pixels.
    radius_px : float
        The Hough radius, crop pixels.
    params : DetectParams
    light_window : float, optional
        Crop pixels: the light across the crop is taken out first
        (``flatten_light``) with this square.

    Returns
    -------
    Ring or None
        In crop pixels.
    """
    # The ring needs fewer pixels than the H's corners: a 160 px crop (the paper's 228
    # is for the H, step 5), and no more than 4x a small crop's own pixels.
    size = int(min(params.ring_size_px, max(96, 4 * patch.shape[0])))
    s = size / patch.shape[0]
    interp = cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR
    small = np.asarray(cv2.resize(patch, (size, size), interpolation=interp), np.uint8)
    if light_window is not None:
        small = flatten_light(small, light_window * s)
    _, binary = cv2.threshold(small, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
    n, labels = cv2.connectedComponents(binary, connectivity=8)
    if n < 2:
        return None
    c = (np.asarray(center_px, np.float64) + 0.5) * s - 0.5
    r = radius_px * s
    # Only boundary pixels can be the nearest pixel of a component along a ray.
    edge = cv2.subtract(binary, cv2.erode(binary, _CROSS))
    nz = cv2.findNonZero(edge)
    if nz is None:
        return None
    nz = nz.reshape(-1, 2)  # (N, 1, 2) or (N, 2) by OpenCV version
    xs, ys = nz[:, 0], nz[:, 1]
    lab = labels[ys, xs]
    best = -1
    for _ in range(2):
        du, dv = xs - c[0], ys - c[1]
        dist = np.hypot(du, dv)
        bins = _N_RAYS
        ray = ((np.arctan2(dv, du) + np.pi) * (bins / (2 * np.pi))).astype(int) % bins
        key = lab * bins + ray
        # Sort by (component, ray), then distance, in one float key: far cheaper than
        # lexsort (the distance stays below the 1024 a key step is worth).
        order = np.argsort(key * 1024.0 + dist)
        sorted_key = key[order]
        new_ray = np.empty(len(order), bool)
        new_ray[0] = True
        np.not_equal(sorted_key[1:], sorted_key[:-1], out=new_ray[1:])
        first = order[new_ray]  # nearest pixel per ray
        if best < 0:
            # Per component: the rays it covers, and the mean and spread of its nearest
            # pixel's distance over them.
            lab_first, dist_first = lab[first], dist[first]
            hits = np.bincount(lab_first, minlength=n)
            covered = hits / bins
            mean = np.bincount(lab_first, dist_first, n) / np.maximum(hits, 1)
            var = np.bincount(lab_first, dist_first**2, n) / np.maximum(hits, 1) - mean**2
            spread = np.sqrt(np.maximum(var, 0)) / np.maximum(mean, 1e-9)
            ok = (
                (covered >= params.ring_min_coverage)
                & (spread < params.ring_max_spread)
                & (mean > 0.5 * r)
                & (mean < 1.6 * r)
            )
            ok[0] = False
            if not ok.any():
                return None
            # The innermost qualifying component: bright ground around a mat also
            # surrounds the centre at a near-constant distance, further out.
            best = int(np.argmin(np.where(ok, mean, np.inf)))
            # The second pass (from the refined centre) needs the ring's pixels alone.
            on_ring = lab == best
            xs, ys, lab = xs[on_ring], ys[on_ring], lab[on_ring]
            first = first[on_ring[first]]
            first = np.cumsum(on_ring)[first] - 1  # the same pixels, as indices of the ring's
        sel = first[lab[first] == best]
        pts = np.column_stack([xs[sel], ys[sel]]).astype(np.float64)
        # The edge lies half a pixel before the first bright pixel along each ray.
        d = pts - c
        pts -= 0.5 * d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
        if len(pts) < 12:
            return None
        (cu, cv_), (w_ax, h_ax), ang = cv2.fitEllipse(pts.astype(np.float32))
        c = np.array([cu, cv_], np.float64)
    a, b = w_ax / 2 / s, h_ax / 2 / s
    if not (a > 0 and b > 0 and min(a, b) / max(a, b) > 0.6):
        return None
    center = (c + 0.5) / s - 0.5
    residual = _ellipse_residual(pts, c, (w_ax / 2, h_ax / 2), ang)
    if not residual <= params.ring_max_residual:
        return None  # not round: the inside of a square, a polygon
    return Ring(center, (float(a), float(b)), float(ang), float("nan"), residual)


def _ellipse_residual(
    pts: NDArray[np.float64],
    center: NDArray[np.float64],
    axes: tuple[float, float],
    angle_deg: float,
) -> float:
    """Median distance of ``pts`` from an ellipse (``RotatedRect`` convention) over its
    equivalent radius; the radial distance, which is close to the true one when the
    ellipse is near round (the ring's axis ratio is above 0.6)."""
    t = np.deg2rad(angle_deg)
    cos_t, sin_t = np.cos(t), np.sin(t)
    d = pts - center
    du, dv = d[:, 0], d[:, 1]
    x = du * cos_t + dv * sin_t
    y = -du * sin_t + dv * cos_t
    rho = np.hypot(x / axes[0], y / axes[1])  # 1 on the ellipse
    dist = np.abs(rho - 1) * np.hypot(x, y) / np.maximum(rho, 1e-9)
    # np.median's value (the points are finite), by one partition.
    k = len(dist) // 2
    if len(dist) % 2:
        median = np.partition(dist, k)[k]
    else:
        part = np.partition(dist, (k - 1, k))
        median = (part[k - 1] + part[k]) / 2
    return float(median / np.sqrt(axes[0] * axes[1]))


def _keep_mask(shape: tuple[int, int], ring: Ring, shrink: float) -> NDArray[np.uint8]:
    keep = np.zeros(shape, np.uint8)
    axes = (
        max(1, round(ring.inner_axes_px[0] * shrink)),
        max(1, round(ring.inner_axes_px[1] * shrink)),
    )
    cv2.ellipse(
        keep,
        (round(ring.center_uv[0]), round(ring.center_uv[1])),
        axes,
        ring.angle_deg,
        0,
        360,
        255,
        -1,
    )
    return keep


def _examine(
    gray: NDArray[np.uint8], cand: tuple[float, float, float], pad: PadSpec, params: DetectParams
) -> tuple[Candidate, Detection | None]:
    """One candidate: its crop as it is, then, where that finds no pad, with the light
    taken out of the ring's crop (``flatten_light``). Flattened first, a real mat
    frame's ring fit went astray (its ring merges with bright ground), so the plain
    crop keeps what it found before; a hard shadow across a large pad needs the second."""
    info, det = _examine_with(gray, cand, pad, params, None)
    if det is not None or cand[2] < params.flatten_min_radius_px:
        return info, det
    # The Hough circle may be the disc's edge (a print's sheet): the largest of the
    # pad's round edges makes the widest square, never narrower than a stroke.
    info2, det2 = _examine_with(gray, cand, pad, params, light_window_px(pad, cand[2]))
    return (info2, det2) if det2 is not None else (info, det)


def _examine_with(
    gray: NDArray[np.uint8],
    cand: tuple[float, float, float],
    pad: PadSpec,
    params: DetectParams,
    window: float | None,
) -> tuple[Candidate, Detection | None]:
    u, v, r = cand
    patch, origin = _crop(gray, np.array([u, v]), params.crop_margin * r)
    ring = fit_ring(patch, np.array([u, v]) - origin, r, params, window)
    if ring is None and window is not None:
        # The fit from the Hough circle alone was tried on the plain crop already.
        return Candidate((u, v), r, None, reason="no ring in the flattened crop"), None
    if ring is None:
        return _fitted(gray, cand, None, pad, params, "no ring")
    ring_frame = Ring(
        ring.center_uv + origin,
        ring.inner_axes_px,
        ring.angle_deg,
        ring.outer_radius_px,
        ring.edge_residual,
    )
    if ring.inner_radius_px < params.corner_min_radius_px:
        return _fitted(gray, cand, ring_frame, pad, params, "ring too small for corners")
    # Re-crop around the refined ring so the H sits at the centre of a 228 px crop.
    half = _H_CROP * max(ring.inner_axes_px)
    patch2, origin2 = _crop(gray, ring_frame.center_uv, half)
    local = Ring(ring_frame.center_uv - origin2, ring.inner_axes_px, ring.angle_deg, 0.0)
    keep = _keep_mask(patch2.shape, local, params.keep_shrink)
    # The H crop is thresholded as it is: once the ring is found (on the flattened crop
    # if need be) the shadowed pads' H passed, and flattening it cost 1.5 ms at 1 m.
    hc = find_h_corners(
        patch2, params.corner, origin_uv=origin2, center_uv=ring_frame.center_uv, keep=keep
    )
    if not hc:
        return _fitted(gray, cand, ring_frame, pad, params, hc.reason)
    if not _corners_in_view(hc.corners_uv, gray.shape):
        return Candidate((u, v), r, ring_frame, reason="H corner on the frame's edge"), None
    checks, passed = elimination_checks(
        hc, ring_frame.center_uv, ring.inner_radius_px, ring.inner_area_px, pad
    )
    cand_out = Candidate((u, v), r, ring_frame, checks, passed, "" if passed else "checks")
    if not passed:
        return _fitted(gray, cand, ring_frame, pad, params, "checks")
    if ring.inner_radius_px < params.confirm_radius_px:
        # A small "ring" can be bright ground around a dark square with an H on it
        # (clutter): the pad's model must fit too (it needs the ring all round).
        fit = fit_pad(gray, ring_frame.center_uv, ring.inner_radius_px, pad, params.fit)
        if not fit:
            return Candidate((u, v), r, ring_frame, checks, False, f"model: {fit.reason}"), None
    det = Detection(
        ring_frame.center_uv,
        ring.inner_radius_px,
        hc.corners_uv,
        checks,
        hc.labelling.half_turn,
        hc.bbox_uv,
        ring_frame,
    )
    return cand_out, det


def _fitted(
    gray: NDArray[np.uint8],
    cand: tuple[float, float, float],
    ring: Ring | None,
    pad: PadSpec,
    params: DetectParams,
    reason: str,
) -> tuple[Candidate, Detection | None]:
    """The model fit (``helipad.fit``) on a small candidate the corner path failed on."""
    u, v, r = cand
    guesses: list[float]
    if ring is not None:
        center, guesses = ring.center_uv, [ring.inner_radius_px]
    else:
        # No ring fitted: the Hough circle is one of the pad's round edges, the ring's
        # middle or either of its edges, or the disc's (on a print, a stronger edge
        # than the ring's): the fit starts from the guess that correlates best.
        center = np.array([u, v])
        r_i, r_o = pad.ring_inner_radius_m, pad.ring_outer_radius_m
        edges = (0.5 * (r_i + r_o), r_i, r_o, 0.5 * pad.ground_size_m)
        guesses = [g for e in edges if (g := r * r_i / e) <= params.fit_max_radius_px]
    if not guesses or min(guesses) > params.fit_max_radius_px:
        return Candidate((u, v), r, ring, reason=reason), None
    fit = fit_pad(gray, center, guesses, pad, params.fit)
    if not fit:
        return Candidate((u, v), r, ring, reason=f"{reason}; fit: {fit.reason}"), None
    passed = bool(
        fit.checks["diag_offset"] <= pad.center_tolerance
        and fit.checks["centroid_offset"] <= pad.center_tolerance
        and pad.area_ratio_min <= fit.checks["area_ratio"] <= pad.area_ratio_max
    )
    fitted_ring = _ring_of_fit(fit, pad)
    if passed and not _corners_in_view(fit.corners_uv, gray.shape):
        return Candidate((u, v), r, fitted_ring, reason="fit: H corner on the frame's edge"), None
    info = Candidate((u, v), r, fitted_ring, fit.checks, passed, "" if passed else "fit checks")
    if not passed:
        return info, None
    lo, hi = fit.corners_uv.min(axis=0), fit.corners_uv.max(axis=0)
    bbox = (float(lo[0]), float(lo[1]), float(hi[0] - lo[0]), float(hi[1] - lo[1]))
    det = Detection(
        fit.center_uv,
        fit.inner_radius_px,
        fit.corners_uv,
        fit.checks,
        fit.half_turn,
        bbox,
        fitted_ring,
    )
    return info, det


def _ring_of_fit(fit: PadFit, pad: PadSpec) -> Ring:
    """The ring's inner-edge ellipse implied by a fitted pad (pad metres -> pixels affine)."""
    u, sv, _ = np.linalg.svd(fit.affine[:, :2])
    angle = float(np.degrees(np.arctan2(u[1, 0], u[0, 0])))
    axes = (float(sv[0] * pad.ring_inner_radius_m), float(sv[1] * pad.ring_inner_radius_m))
    return Ring(
        fit.center_uv.copy(), axes, angle, float(np.sqrt(sv[0] * sv[1]) * pad.ring_outer_radius_m)
    )


def detect(
    image: NDArray[np.uint8],
    pad: PadSpec,
    params: DetectParams = DetectParams(),
    *,
    radius_hint_px: float | None = None,
) -> Detection:
    """Find the helipad in a full frame (paper section 2; module docstring).

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, 3), uint8
        Grey or BGR frame.
    pad : PadSpec
        The pad design; its tolerances and area-ratio range are the checks'.
    params : DetectParams
    radius_hint_px : float, optional
        Expected radius of the ring in pixels (e.g. from altitude, focal
        length and ``pad.ring_outer_radius_m``); bounds the Hough search.

    Returns
    -------
    Detection
        Falsy when no candidate passes; ``candidates`` lists what was tried.
    """
    if not isinstance(pad, PadSpec):
        raise ValueError(f"pad must be a PadSpec, got {type(pad).__name__}")
    from helipad.appearance import pad_gray  # any pad: its H and ring become bright

    image = pad_gray(image, pad)
    gray = to_gray(image, min_side_px=MIN_FRAME_SIDE_PX)
    stages = _stages(gray.shape, params, radius_hint_px)
    cache: dict[float, NDArray[np.uint8]] = {}
    tried: list[Candidate] = []
    found: list[Detection] = []
    for bands in stages:
        # Each stage examines its own strongest circles (a small pad's ring votes
        # less than a large clutter disc's, so one ranking over all stages would
        # never reach it).
        clear_pass = False
        for cand in _strongest_circles(_pyramid(gray, bands, params, cache), params):
            if any(
                np.hypot(cand[0] - d.center_uv[0], cand[1] - d.center_uv[1]) < 0.3 * d.radius_px
                for d in found
            ):
                continue  # the same ring from another octave
            info, det = _examine(gray, cand, pad, params)
            tried.append(info)
            if det is None:
                continue
            found.append(det)
            clear_pass = _score(det.checks, pad) <= params.early_exit_score
            if clear_pass:
                break  # weaker candidates cannot matter (step 7)
        if clear_pass:
            break
    if not found:
        return Detection.none(tried)
    best = min(found, key=lambda d: (_score(d.checks, pad), -d.radius_px))
    return Detection(
        best.center_uv,
        best.radius_px,
        best.corners_uv,
        best.checks,
        best.half_turn,
        best.bbox_uv,
        best.ring,
        tried,
    )


def detection_to_dict(det: Detection) -> dict[str, Any]:
    """JSON-ready fields of a detection (``found``, ``center_uv``, ...)."""
    if not det:
        return {
            "found": False,
            "center_uv": None,
            "radius_px": None,
            "corners_uv": None,
            "checks": {},
        }
    return {
        "found": True,
        "center_uv": [round(float(x), 3) for x in det.center_uv],
        "radius_px": round(float(det.radius_px), 3),
        "corners_uv": [[round(float(x), 3) for x in p] for p in det.corners_uv],
        "checks": {k: round(float(v), 5) for k, v in det.checks.items()},
        "half_turn": bool(det.half_turn),
        "bbox_uv": [round(float(x), 2) for x in det.bbox_uv],
    }
