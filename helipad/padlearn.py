"""Derive a ``PadSpec`` from one top-down photo of a user's own pad.

The photo is looked at the way the paper's detector looks at a pad (section
2.1: a bright circle around a bright H on a dark ground), but with no
acceptance ranges to pass, since those are what is being learnt, and with no
assumption about the pad's colours:

0. Views: the photo is turned into a few grey images in which the H and ring
   may be the bright part: its grey levels, their inverse (a dark marking on
   a light disc), and, for a colour photo, the projections along the
   difference of each ordered pair of its main colours (k-means in BGR). Each
   view is thresholded at Otsu's level and at the two levels of a
   three-class Otsu (marking, disc, surroundings: an orange disc on grey
   concrete). Steps 1-4 run on each in turn until one gives a pad.
1. The ring is the largest bright component that is a circle with a
   concentric circular hole.
2. The H is the largest bright component inside that hole, near its centre.
3. The H is turned upright (``minAreaRect``) and measured from its fill
   profiles: the two bars are the columns filled over most of the height,
   the crossbar the rows filled across the gap. Its stroke comes from its
   pixel area (a sum over thousands of pixels, less sensitive to the edge
   than a run length).
4. The disc is the dark region holding the ring: a square or a round sheet
   (when the photo shows its edges; otherwise it is taken as the ring's
   outer diameter).
5. Appearance: the grey levels and BGR colours of H, ring and disc (medians
   away from their edges); for a coloured pad, the colour projection that
   best separates H and ring from the disc, fitted on those pixels
   (``helipad.appearance.fit_projection``).
6. Pixels become metres from one known length, and the acceptance ranges
   come from ``helipad.pad.acceptance_from_geometry``, so a learnt pad and
   the built-in profiles are checked the same way.

Only ratios are measured, so the photo must be close to top-down: an
ellipticity over ``max_ellipticity`` is refused rather than mis-measured.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from helipad.appearance import fit_projection, project, projection_from_colors
from helipad.image import check_frame, to_gray
from helipad.pad import AREA_RATIO_MARGIN, PadSpec, acceptance_from_geometry

#: What ``size_m`` measures in ``learn_pad`` ("square" and "disc" are the same
#: length: the side of a square disc or the diameter of a round one).
SIZE_OF = ("ring", "square", "disc")

_WORK_MAX_SIDE_PX = 1600  # larger photos are reduced first: precision is plenty there
#: A colour whose channels spread over more than this (0-255) is chromatic:
#: such a pad gets a colour projection; a grey one keeps the grey levels.
_CHROMA_MIN = 25
_N_COLOURS = 4  # k-means clusters: marking, disc, and up to two of the surroundings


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
        ring radii and centre, H height, width, stroke, crossbar, disc side,
        the H's area ratio and its centre offset; and the view the pad was
        found in (``view``) with the projection's separation ``d'``.
    """

    pad: PadSpec | None
    reason: str = ""
    measured_px: dict[str, Any] = field(default_factory=dict)

    def __bool__(self) -> bool:
        return self.pad is not None


@dataclass(frozen=True)
class _Found:
    """Steps 1-4 on one view: the masks and pixel measurements."""

    view: NDArray[np.uint8]
    white: NDArray[np.uint8]
    labels: NDArray[np.int32]
    ring_label: int
    h_label: int
    h_mask: NDArray[np.uint8]
    center: NDArray[np.float64]
    r_out: float
    r_in: float
    h: tuple[float, float, float, float, NDArray[np.float64]]


def learn_pad(
    image: NDArray[np.uint8],
    *,
    size_m: float,
    size_of: str = "ring",
    name: str = "custom",
    margin: float = AREA_RATIO_MARGIN,
    max_ellipticity: float = 0.06,
) -> LearnedPad:
    """Measure a pad's geometry, appearance and acceptance ranges from a photo.

    Parameters
    ----------
    image : ndarray, (H, W) uint8 or (H, W, 3) uint8 BGR
        A top-down photo with the whole ring in view, on any ground.
    size_m : float
        One known length, metres: the ring's outer diameter (``size_of="ring"``)
        or the disc's side or diameter (``size_of="square"`` or ``"disc"``).
    size_of : {"ring", "square", "disc"}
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
        Truthy with ``.pad`` on success, falsy with ``.reason`` otherwise
        (the reason of the view that got furthest).
    """
    gray, bgr = _check_image(image)
    if not (isinstance(size_m, int | float) and math.isfinite(size_m) and size_m > 0):
        raise ValueError(f"size_m must be a positive length in metres, got {size_m!r}")
    if size_of not in SIZE_OF:
        raise ValueError(f"size_of must be one of {', '.join(SIZE_OF)}, got {size_of!r}")
    if not isinstance(name, str) or not name:
        raise ValueError(f"name must be a non-empty string, got {name!r}")

    scale = _WORK_MAX_SIDE_PX / max(gray.shape)
    if scale < 1:
        gray = np.asarray(cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA))
        if bgr is not None:
            bgr = np.asarray(
                cv2.resize(bgr, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
            )
    chroma = 0.0 if bgr is None else float(np.std(bgr.astype(np.float32), axis=(0, 1)).max())
    if float(gray.std()) < 8 and chroma < 8:
        return LearnedPad(None, "the image has no contrast")

    best_reason, best_stage = "", -1
    for view_name, view in _views(gray, bgr):
        for thresh in _thresholds(view):
            result = _find_pad(view, thresh, max_ellipticity)
            if isinstance(result, _Found):
                return _profile(result, gray, bgr, view_name, scale, size_m, size_of, name, margin)
            stage, reason = result
            if stage > best_stage:
                best_stage, best_reason = stage, reason
    return LearnedPad(None, best_reason)


def _profile(
    f: _Found,
    gray: NDArray[np.uint8],
    bgr: NDArray[np.uint8] | None,
    view_name: str,
    scale: float,
    size_m: float,
    size_of: str,
    name: str,
    margin: float,
) -> LearnedPad:
    """Steps 5 and 6: appearance, metres and acceptance ranges of a found pad."""
    height, width, stroke, crossbar, h_center = f.h
    h_area = float(f.h_mask.sum())
    offset = float(np.hypot(*(h_center - f.center))) / f.r_in
    h_region = f.h_mask.astype(bool)
    ring_region = f.labels == f.ring_label
    disc_region = _dark_annulus(gray.shape, f.center, f.r_in, f.white)
    disc_px, round_disc = _disc_size(
        _disc_like(gray, bgr, disc_region), f.labels, f.ring_label, f.h_label, f.r_out
    )
    appearance: dict[str, Any] = {
        "h_gray": _robust_level(gray, h_region),
        "ring_gray": _robust_level(gray, ring_region),
        "ground_gray": _robust_level(gray, disc_region),
        "ground_shape": "round" if round_disc else "square",
    }
    measured: dict[str, Any] = {
        "ring_center_u": float(f.center[0]),
        "ring_center_v": float(f.center[1]),
        "ring_outer_radius": f.r_out,
        "ring_inner_radius": f.r_in,
        "h_height": height,
        "h_width": width,
        "h_stroke": stroke,
        "h_crossbar": crossbar,
        "square_side": disc_px,
        "area_ratio": h_area / (math.pi * f.r_in**2),
        "h_center_offset": offset,
        "work_scale": min(scale, 1.0),
        "view": view_name,
    }
    if bgr is not None:
        colours = {
            part: _robust_colour(bgr, region)
            for part, region in (
                ("h_bgr", h_region),
                ("ring_bgr", ring_region),
                ("ground_bgr", disc_region),
            )
        }
        appearance |= colours
        if max(max(c) - min(c) for c in colours.values()) > _CHROMA_MIN:
            marks = _interior(h_region | ring_region)
            weights, d_prime = fit_projection(bgr[marks], bgr[_interior(disc_region)])
            appearance["projection_bgr"] = tuple(round(w, 4) for w in weights)
            measured["projection_d_prime"] = round(d_prime, 2)
    m_per_px = size_m / (2 * f.r_out) if size_of == "ring" else size_m / disc_px
    geometry = {
        "ring_outer_radius_m": f.r_out * m_per_px,
        "ring_inner_radius_m": f.r_in * m_per_px,
        "h_height_m": height * m_per_px,
        "h_width_m": width * m_per_px,
        "h_stroke_m": stroke * m_per_px,
        "h_crossbar_m": crossbar * m_per_px,
    }
    geometry = {k: round(v, 4) for k, v in geometry.items()}
    ground_size_m = round(max(disc_px * m_per_px, 2 * geometry["ring_outer_radius_m"]), 4)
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
            {"name": name, **geometry, "ground_size_m": ground_size_m, **appearance}
            | acceptance.as_dict()
        )
    except ValueError as exc:
        return LearnedPad(None, f"measured pad is not a valid pad: {exc}", measured)
    return LearnedPad(pad, "", measured)


def _check_image(image: Any) -> tuple[NDArray[np.uint8], NDArray[np.uint8] | None]:
    """The photo as grey, and as BGR when it has colour."""
    frame = check_frame(image, min_side_px=32)
    bgr = np.ascontiguousarray(frame) if frame.ndim == 3 else None
    return to_gray(frame), bgr


def _views(
    gray: NDArray[np.uint8], bgr: NDArray[np.uint8] | None
) -> Iterator[tuple[str, NDArray[np.uint8]]]:
    """Step 0: grey images in which the marking may be the bright part, likeliest first."""
    yield "gray", gray
    yield "inverted gray", np.asarray(cv2.bitwise_not(gray))
    if bgr is None:
        return
    sample = bgr.reshape(-1, 3)[:: max(1, bgr.shape[0] * bgr.shape[1] // 20000)]
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 20, 1.0)
    cv2.setRNGSeed(0)  # k-means++ seeding: the same photo always gives the same views
    _, labels, centers = cv2.kmeans(
        sample.astype(np.float32), _N_COLOURS, None, criteria, 3, cv2.KMEANS_PP_CENTERS
    )
    counts = np.bincount(labels.ravel(), minlength=_N_COLOURS)
    order = np.argsort(-counts)
    for i in order:
        for j in order:
            if i == j or np.abs(centers[i] - centers[j]).max() < 20:
                continue
            w = projection_from_colors(centers[i], centers[j])
            yield (
                f"colour {np.round(centers[i]).astype(int).tolist()} over "
                f"{np.round(centers[j]).astype(int).tolist()}",
                project(bgr, w),
            )


def _thresholds(view: NDArray[np.uint8]) -> list[float]:
    """Otsu's level, then both levels of a three-class Otsu (step 0)."""
    otsu, _ = cv2.threshold(view, 0, 1, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    out = [float(otsu)]
    for t in _otsu3(view):
        if all(abs(t - o) > 8 for o in out):
            out.append(t)
    return out


def _otsu3(view: NDArray[np.uint8]) -> tuple[float, float]:
    """The two thresholds that maximise the between-class variance of three classes."""
    hist = np.bincount(view.ravel(), minlength=256).astype(np.float64)
    p = hist / hist.sum()
    levels = np.arange(256, dtype=np.float64)
    w = np.cumsum(p)
    m = np.cumsum(p * levels)
    total = m[-1]
    t1, t2 = np.meshgrid(np.arange(256), np.arange(256), indexing="ij")
    valid = t1 < t2
    w0, m0 = w[t1], m[t1]
    w1, m1 = w[t2] - w[t1], m[t2] - m[t1]
    w2, m2 = 1 - w[t2], total - m[t2]
    with np.errstate(divide="ignore", invalid="ignore"):
        score = m0**2 / w0 + m1**2 / w1 + m2**2 / w2
    score = np.where(valid & (w0 > 0) & (w1 > 0) & (w2 > 0), score, -np.inf)
    a, b = np.unravel_index(int(np.argmax(score)), score.shape)
    return float(a), float(b)


def _find_pad(
    view: NDArray[np.uint8], thresh: float, max_ellipticity: float
) -> _Found | tuple[int, str]:
    """Steps 1-4 on one thresholded view, or how far it got and why it stopped."""
    white = (view > thresh).astype(np.uint8)
    n, labels_, stats_, _ = cv2.connectedComponentsWithStats(white, connectivity=8)
    labels, stats = np.asarray(labels_, dtype=np.int32), np.asarray(stats_, dtype=np.int32)
    ring = _find_ring(labels, stats, n, view.shape, max_ellipticity)
    if isinstance(ring, str):
        return (0 if "edge" in ring else 1), ring
    ring_label, center, r_out, r_in = ring
    h_label = _find_h(labels, stats, n, ring_label, center, r_in)
    if h_label is None:
        return 2, "a ring but no H inside it"
    h_mask = (labels == h_label).astype(np.uint8)
    h = _measure_h(h_mask, float(h_mask.sum()))
    if isinstance(h, str):
        return 3, h
    return _Found(view, white, labels, ring_label, h_label, h_mask, center, r_out, r_in, h)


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


def _disc_size(
    disc_like: NDArray[np.bool_],
    labels: NDArray[np.int32],
    ring_label: int,
    h_label: int,
    r_out: float,
) -> tuple[float, bool]:
    """Side (or diameter) of the disc under the ring, pixels, and whether it is round.

    The disc is the region of the disc's own colour holding the ring (the
    ring and H filled in). The ring's diameter and "square" when its edge is
    not in view or not measurable.
    """
    shape = disc_like.shape
    painted = ((labels == ring_label) | (labels == h_label)).astype(np.uint8)
    # grown by 2 px over the blended edge pixels, which are neither paint nor disc
    painted = cv2.dilate(painted, np.ones((5, 5), np.uint8))
    pad_mask = (disc_like | painted.astype(bool)).astype(np.uint8)
    pad_mask = cv2.morphologyEx(pad_mask, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    _, lab = cv2.connectedComponents(pad_mask, connectivity=4)
    ys, xs = np.nonzero(labels == ring_label)
    region = lab == np.bincount(lab[ys, xs]).argmax()
    rx, ry = np.nonzero(region.any(axis=0))[0], np.nonzero(region.any(axis=1))[0]
    touches_edge = rx[0] == 0 or ry[0] == 0 or rx[-1] == shape[1] - 1 or ry[-1] == shape[0] - 1
    diameter = 2 * r_out
    if touches_edge:
        return diameter, False
    contours, _ = cv2.findContours(
        region.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE
    )
    contour = max(contours, key=cv2.contourArea)
    area = cv2.contourArea(contour)
    if _is_round(contour, 0.06) and 4 * math.pi * area / cv2.arcLength(contour, True) ** 2 > 0.85:
        # +1: the contour runs through pixel centres
        return max(2 * math.sqrt(area / math.pi) + 1.0, diameter), True
    (_, _), (w, h), _ = cv2.minAreaRect(contour)
    area_side = math.sqrt(area)
    # a square: its area and its box agree; anything else (dark ground all
    # around, shadows) is not a square we can measure
    if abs(w - h) > 0.1 * max(w, h) or abs(area_side - (w + h) / 2) > 0.1 * area_side:
        return diameter, False
    return max(area_side + 1.0, diameter), False


def _disc_like(
    gray: NDArray[np.uint8], bgr: NDArray[np.uint8] | None, annulus: NDArray[np.bool_]
) -> NDArray[np.bool_]:
    """Pixels of the disc's colour: within 3 spreads (at least 40 levels) of its median."""
    values = gray.astype(np.float32)[..., None] if bgr is None else bgr.astype(np.float32)
    samples = values[_interior(annulus)]
    if len(samples) < 8:
        return np.zeros(gray.shape, bool)
    centre = np.median(samples, axis=0)
    dist = np.linalg.norm(samples - centre, axis=1)
    limit = max(3.0 * float(np.percentile(dist, 90)), 40.0)
    return np.asarray(np.linalg.norm(values - centre, axis=-1) < limit)


def _dark_annulus(
    shape: tuple[int, ...], center: NDArray[np.float64], r_in: float, white: NDArray[np.uint8]
) -> NDArray[np.bool_]:
    """Dark pixels between the H and the ring: the pad's ground."""
    v, u = np.mgrid[0 : shape[0], 0 : shape[1]]
    r = np.hypot(u - center[0], v - center[1])
    mask = (r > 0.75 * r_in) & (r < 0.92 * r_in) & (white == 0)
    return np.asarray(mask)


def _interior(mask: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """A region without its edge pixels (the whole region when nothing is left)."""
    eroded = cv2.erode(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    return eroded if eroded.any() else mask


def _robust_level(gray: NDArray[np.uint8], mask: NDArray[np.bool_]) -> int:
    """Median grey level of a region away from its edges."""
    values = gray[_interior(mask)]
    return int(np.median(values)) if values.size else 0


def _robust_colour(bgr: NDArray[np.uint8], mask: NDArray[np.bool_]) -> tuple[int, int, int]:
    """Median BGR colour of a region away from its edges."""
    values = bgr[_interior(mask)]
    if not values.size:
        return (0, 0, 0)
    b, g, r = (int(v) for v in np.median(values, axis=0))
    return (b, g, r)
