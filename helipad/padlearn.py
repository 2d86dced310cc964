"""Derive a ``PadSpec`` from one top-down photo of a user's own pad.

The photo is looked at the way the paper's detector looks at a pad (section
2.1: a bright circle around a bright H on a dark ground), but with no
acceptance ranges to pass, since those are what is being learnt:

1. Otsu threshold; the ring is the largest bright component that is a
   circle with a concentric circular hole.
2. The H is the largest bright component inside that hole, near its centre.
3. The H is turned upright (``minAreaRect``) and measured from its fill
   profiles: the two bars are the columns filled over most of the height,
   the crossbar the rows filled across the gap. Its stroke comes from its
   pixel area (a sum over thousands of pixels, less sensitive to the edge
   than a run length).
4. The dark square is the dark region holding the ring (when the photo
   shows its edges; otherwise it is taken as the ring's outer diameter).
5. Pixels become metres from one known length, and the acceptance ranges
   come from ``helipad.pad.acceptance_from_geometry``, so a learnt pad and
   the built-in profiles are checked the same way.

Only ratios are measured, so the photo must be close to top-down: an
ellipticity over ``max_ellipticity`` is refused rather than mis-measured.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from helipad.pad import AREA_RATIO_MARGIN, PadSpec, acceptance_from_geometry

#: What ``size_m`` measures in ``learn_pad``.
SIZE_OF = ("ring", "square")

_WORK_MAX_SIDE_PX = 1600  # larger photos are reduced first: precision is plenty there


@dataclass(frozen=True)
class LearnedPad:
    """Result of ``learn_pad``: falsy with a ``reason`` when no pad was found.

    Attributes
    ----------
    pad : PadSpec or None
        The learnt profile.
    reason : str
        Why learning failed ("" on success).
    measured_px : dict
        What was measured, in pixels of the (possibly reduced) working image:
        ring radii and centre, H height, width, stroke, crossbar, square side,
        the H's area ratio and its centre offset.
    """

    pad: PadSpec | None
    reason: str = ""
    measured_px: dict[str, float] = field(default_factory=dict)

    def __bool__(self) -> bool:
        return self.pad is not None


def learn_pad(
    image: NDArray[np.uint8],
    *,
    size_m: float,
    size_of: str = "ring",
    name: str = "custom",
    margin: float = AREA_RATIO_MARGIN,
    max_ellipticity: float = 0.06,
) -> LearnedPad:
    """Measure a pad's geometry, grey levels and acceptance ranges from a photo.

    Parameters
    ----------
    image : ndarray, (H, W) uint8 or (H, W, 3) uint8 BGR
        A top-down photo with the whole ring in view.
    size_m : float
        One known length, metres: the ring's outer diameter (``size_of="ring"``)
        or the side of the dark square (``size_of="square"``).
    size_of : {"ring", "square"}
        Which length ``size_m`` is.
    name : str
        Name of the new profile.
    margin : float
        Relative margin of the area-ratio range (``acceptance_from_geometry``).
    max_ellipticity : float
        Largest accepted ``1 - minor / major`` of the ring: beyond it the
        photo is too oblique to measure ratios from.

    Returns
    -------
    LearnedPad
        Truthy with ``.pad`` on success, falsy with ``.reason`` otherwise.
    """
    gray = _check_image(image)
    if not (isinstance(size_m, int | float) and math.isfinite(size_m) and size_m > 0):
        raise ValueError(f"size_m must be a positive length in metres, got {size_m!r}")
    if size_of not in SIZE_OF:
        raise ValueError(f"size_of must be one of {', '.join(SIZE_OF)}, got {size_of!r}")
    if not isinstance(name, str) or not name:
        raise ValueError(f"name must be a non-empty string, got {name!r}")

    scale = _WORK_MAX_SIDE_PX / max(gray.shape)
    if scale < 1:
        gray = np.asarray(cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA))
    if float(gray.std()) < 8:
        return LearnedPad(None, "the image has no contrast")

    thresh, white_ = cv2.threshold(gray, 0, 1, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    white: NDArray[np.uint8] = np.asarray(white_, dtype=np.uint8)
    n, labels_, stats_, _ = cv2.connectedComponentsWithStats(white, connectivity=8)
    labels, stats = np.asarray(labels_, dtype=np.int32), np.asarray(stats_, dtype=np.int32)
    ring = _find_ring(labels, stats, n, gray.shape, max_ellipticity)
    if isinstance(ring, str):
        return LearnedPad(None, ring)
    ring_label, center, r_out, r_in = ring

    h_label = _find_h(labels, stats, n, ring_label, center, r_in)
    if h_label is None:
        return LearnedPad(None, "no bright H inside the ring")
    h_mask = (labels == h_label).astype(np.uint8)
    h_area = float(h_mask.sum())
    h = _measure_h(h_mask, h_area)
    if isinstance(h, str):
        return LearnedPad(None, h)
    height, width, stroke, crossbar, h_center = h
    offset = float(np.hypot(*(h_center - center))) / r_in

    side = _square_side(gray, thresh, labels, ring_label, h_label, r_out)
    ring_mask = labels == ring_label
    grays = {
        "h_gray": _robust_level(gray, h_mask.astype(bool)),
        "ring_gray": _robust_level(gray, ring_mask),
        "ground_gray": _robust_level(gray, _dark_annulus(gray.shape, center, r_in, white)),
    }
    m_per_px = size_m / (2 * r_out) if size_of == "ring" else size_m / side
    measured = {
        "ring_center_u": float(center[0]),
        "ring_center_v": float(center[1]),
        "ring_outer_radius": r_out,
        "ring_inner_radius": r_in,
        "h_height": height,
        "h_width": width,
        "h_stroke": stroke,
        "h_crossbar": crossbar,
        "square_side": side,
        "area_ratio": h_area / (math.pi * r_in**2),
        "h_center_offset": offset,
        "work_scale": min(scale, 1.0),
    }
    geometry = {
        "ring_outer_radius_m": r_out * m_per_px,
        "ring_inner_radius_m": r_in * m_per_px,
        "h_height_m": height * m_per_px,
        "h_width_m": width * m_per_px,
        "h_stroke_m": stroke * m_per_px,
        "h_crossbar_m": crossbar * m_per_px,
    }
    geometry = {k: round(v, 4) for k, v in geometry.items()}
    ground_size_m = round(max(side * m_per_px, 2 * geometry["ring_outer_radius_m"]), 4)
    try:
        acceptance = acceptance_from_geometry(
            geometry["ring_inner_radius_m"],
            geometry["h_height_m"],
            geometry["h_width_m"],
            geometry["h_stroke_m"],
            geometry["h_crossbar_m"],
            margin=margin,
        )
        pad = PadSpec.from_dict(
            {"name": name, **geometry, "ground_size_m": ground_size_m, **grays}
            | acceptance.as_dict()
        )
    except ValueError as exc:
        return LearnedPad(None, f"measured geometry is not a valid pad: {exc}", measured)
    return LearnedPad(pad, "", measured)


def _check_image(image: Any) -> NDArray[np.uint8]:
    if not isinstance(image, np.ndarray):
        raise ValueError(f"image must be a numpy array, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise ValueError(f"image must be uint8, got {image.dtype}")
    if image.ndim == 3 and image.shape[2] == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    elif image.ndim != 2:
        raise ValueError(f"image must be (H, W) or (H, W, 3), got shape {image.shape}")
    if min(image.shape) < 32:
        raise ValueError(f"image must be at least 32x32 pixels, got {image.shape}")
    return np.ascontiguousarray(image)


def _find_ring(
    labels: NDArray[np.int32],
    stats: NDArray[np.int32],
    n: int,
    shape: tuple[int, ...],
    max_ellipticity: float,
) -> tuple[int, NDArray[np.float64], float, float] | str:
    """The largest bright component that is a circle with a concentric round hole."""
    min_area = 1e-3 * shape[0] * shape[1]
    order = sorted(range(1, n), key=lambda i: -stats[i, cv2.CC_STAT_AREA])
    seen_clipped = False
    for i in order:
        if stats[i, cv2.CC_STAT_AREA] < min_area:
            break
        x, y, w, h = stats[i, :4]
        if x == 0 or y == 0 or x + w == shape[1] or y + h == shape[0]:
            seen_clipped = True
            continue
        sub = (labels[y : y + h, x : x + w] == i).astype(np.uint8)
        contours, hierarchy = cv2.findContours(sub, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
        outer = [c for c, hh in zip(contours, hierarchy[0], strict=True) if hh[3] < 0]
        holes = [c for c, hh in zip(contours, hierarchy[0], strict=True) if hh[3] >= 0]
        if not holes or len(outer[0]) < 5:
            continue
        outer_c = max(outer, key=cv2.contourArea)
        hole = max(holes, key=cv2.contourArea)
        if len(hole) < 5 or not (_is_round(outer_c, max_ellipticity) and _is_round(hole, 0.1)):
            continue
        c_out = _centroid(outer_c)
        c_in = _centroid(hole)
        # equivalent-area radii; the contour runs through boundary pixel centres,
        # so the bright region reaches half a pixel beyond it
        r_out = math.sqrt(cv2.contourArea(outer_c) / math.pi) + 0.5
        r_in = math.sqrt(cv2.contourArea(hole) / math.pi) - 0.5
        if np.hypot(*(c_out - c_in)) > 0.05 * r_in or not 1.01 < r_out / r_in < 2.0:
            continue
        return i, c_in + np.array([x, y], dtype=np.float64), r_out, r_in
    if seen_clipped:
        return "no whole ring in view (a bright region touches the image edge)"
    return "no ring found (no bright circle with a round hole)"


def _is_round(contour: NDArray[np.int32], max_ellipticity: float) -> bool:
    area = cv2.contourArea(contour)
    perimeter = cv2.arcLength(contour, True)
    if area <= 0 or perimeter <= 0:
        return False
    (_, _), (a, b), _ = cv2.fitEllipse(contour)
    ellipticity = 1 - min(a, b) / max(a, b)
    return bool(4 * math.pi * area / perimeter**2 > 0.8 and ellipticity <= max_ellipticity)


def _centroid(contour: NDArray[np.int32]) -> NDArray[np.float64]:
    m = cv2.moments(contour)
    return np.array([m["m10"] / m["m00"], m["m01"] / m["m00"]])


def _find_h(
    labels: NDArray[np.int32],
    stats: NDArray[np.int32],
    n: int,
    ring_label: int,
    center: NDArray[np.float64],
    r_in: float,
) -> int | None:
    """The largest bright component inside the ring's hole and near its centre."""
    best, best_area = None, 0
    for i in range(1, n):
        if i == ring_label:
            continue
        x, y, w, h = stats[i, :4]
        corners = np.array([[x, y], [x + w, y], [x, y + h], [x + w, y + h]], dtype=np.float64)
        if np.any(np.hypot(*(corners - center).T) > 1.05 * r_in):
            continue
        box_center = np.array([x + w / 2, y + h / 2])
        if np.hypot(*(box_center - center)) > 0.15 * r_in:
            continue
        if stats[i, cv2.CC_STAT_AREA] > best_area:
            best, best_area = i, int(stats[i, cv2.CC_STAT_AREA])
    return best


def _measure_h(
    h_mask: NDArray[np.uint8], h_area: float
) -> tuple[float, float, float, float, NDArray[np.float64]] | str:
    """Height, width, stroke, crossbar (pixels) and centre of an H mask."""
    contours, _ = cv2.findContours(h_mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    contour = max(contours, key=cv2.contourArea)
    (cx, cy), (rw, rh), angle = cv2.minAreaRect(contour)
    center = np.array([cx, cy])
    for turn in (0.0, 90.0):  # the H's bars may lie along either side of its box
        upright = _upright(h_mask, center, angle + turn, max(rw, rh))
        measured = _profiles(upright, h_area)
        if measured is not None:
            return (*measured, center)
    return "the shape inside the ring is not an H (no two bars and a crossbar)"


_UPSAMPLE = 4


def _upright(
    mask: NDArray[np.uint8], center: NDArray[np.float64], angle_deg: float, extent: float
) -> NDArray[np.float32]:
    """The mask rotated by ``angle_deg`` about ``center``, upsampled, as coverage."""
    side = math.ceil(extent * 1.6 * _UPSAMPLE) | 1
    M = np.asarray(
        cv2.getRotationMatrix2D((float(center[0]), float(center[1])), angle_deg, _UPSAMPLE),
        dtype=np.float64,
    )
    M[:, 2] += (side - 1) / 2 - np.asarray(center, dtype=np.float64)
    out = cv2.warpAffine(mask.astype(np.float32), M, (side, side), flags=cv2.INTER_LINEAR)
    return np.asarray(out, dtype=np.float32)


def _runs(flags: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """Start and end (exclusive) of each run of True."""
    padded = np.concatenate([[False], flags, [False]])
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))


def _profiles(
    upright: NDArray[np.float32], h_area: float
) -> tuple[float, float, float, float] | None:
    """Measure an upright H from its column and row fill, or None if it is not one."""
    s = float(_UPSAMPLE)
    col = upright.sum(axis=0) / s
    row = upright.sum(axis=1) / s
    cols = np.flatnonzero(col > 0.25)
    rows = np.flatnonzero(row > 0.25)
    if len(cols) < 3 or len(rows) < 3:
        return None
    # extents from the coverage sums: exact for straight edges, unlike a pixel count
    width = float(row.max())  # the crossbar row spans the whole width
    height = float(col.max())  # a bar column spans the whole height
    bars = _runs(col > 0.7 * height)
    if len(bars) != 2:
        return None
    bar_widths = [(e - b) / s for b, e in bars]
    if min(bar_widths) < 0.5 * max(bar_widths):
        return None
    stroke_runs = float(np.mean(bar_widths))
    gap = width - 2 * stroke_runs
    cross = _runs(row > 2 * stroke_runs + 0.5 * gap)
    if len(cross) != 1 or gap <= 0:
        return None
    b, e = cross[0]
    mid = (rows[0] + rows[-1]) / 2
    if abs((b + e) / 2 - mid) > 0.2 * (rows[-1] - rows[0]):
        return None
    # refine the crossbar by its area (row fill beyond the two bars), then the
    # stroke by the whole H's area: area = 2 s h + (w - 2 s) c
    band = slice(max(b - 2 * _UPSAMPLE, 0), e + 2 * _UPSAMPLE)
    crossbar = float(np.sum(np.clip(row[band] - 2 * stroke_runs, 0, None)) / s / gap)
    stroke = (h_area - width * crossbar) / (2 * (height - crossbar))
    if not 0.5 * stroke_runs < stroke < 1.5 * stroke_runs:
        stroke = stroke_runs
    return height, width, stroke, crossbar


def _square_side(
    gray: NDArray[np.uint8],
    thresh: float,
    labels: NDArray[np.int32],
    ring_label: int,
    h_label: int,
    r_out: float,
) -> float:
    """Side of the dark square under the ring, pixels (the ring's diameter if unseen)."""
    pad_mask = ((gray <= thresh) | (labels == ring_label) | (labels == h_label)).astype(np.uint8)
    pad_mask = cv2.morphologyEx(pad_mask, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    _, lab = cv2.connectedComponents(pad_mask, connectivity=4)
    ys, xs = np.nonzero(labels == ring_label)
    region = lab == np.bincount(lab[ys, xs]).argmax()
    rx, ry = np.nonzero(region.any(axis=0))[0], np.nonzero(region.any(axis=1))[0]
    touches_edge = (
        rx[0] == 0 or ry[0] == 0 or rx[-1] == gray.shape[1] - 1 or ry[-1] == (gray.shape[0] - 1)
    )
    diameter = 2 * r_out
    if touches_edge:
        return diameter
    contours, _ = cv2.findContours(
        region.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE
    )
    contour = max(contours, key=cv2.contourArea)
    (_, _), (w, h), _ = cv2.minAreaRect(contour)
    area_side = math.sqrt(cv2.contourArea(contour))
    # a square: its area and its box agree; anything else (dark ground all
    # around, shadows) is not a square we can measure
    if abs(w - h) > 0.1 * max(w, h) or abs(area_side - (w + h) / 2) > 0.1 * area_side:
        return diameter
    return max(area_side + 1.0, diameter)  # +1: the contour runs through pixel centres


def _dark_annulus(
    shape: tuple[int, ...], center: NDArray[np.float64], r_in: float, white: NDArray[np.uint8]
) -> NDArray[np.bool_]:
    """Dark pixels between the H and the ring: the pad's ground."""
    v, u = np.mgrid[0 : shape[0], 0 : shape[1]]
    r = np.hypot(u - center[0], v - center[1])
    mask = (r > 0.75 * r_in) & (r < 0.92 * r_in) & (white == 0)
    return np.asarray(mask)


def _robust_level(gray: NDArray[np.uint8], mask: NDArray[np.bool_]) -> int:
    """Median grey level of a region away from its edges."""
    eroded = cv2.erode(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    values = gray[eroded] if eroded.any() else gray[mask]
    return int(np.median(values)) if values.size else 0
