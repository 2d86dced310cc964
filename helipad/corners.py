"""The 12 corners of the H: extraction from an image patch and the paper's labelling.

Paper section 3. Labels 0-3 are the outer H border (the largest convex
quadrilateral of the 12 points), 4-7 the inner H border (the largest of the
remaining 8: the four ends of the inner bar edges), 8-11 the crossbar. Within
each group the points are sorted by angle about the pad centre in (-pi, pi],
descending (counter-clockwise on screen, because v points down), then
cyclically shifted so that edge 0-1 is a short side of the outer and inner
groups and a long side of the crossbar: the edge 0-1 of every group lies on
the same side of the H (its "bottom", pad +y).

Decisions where the paper is ambiguous (each tested in tests/unit/test_corners.py):

* Groups are aligned to the outer group. Each group's own angle sort starts at
  its own ±pi cut, so sorting groups independently can label the inner group
  half a turn away from the outer one. The inner and crossbar groups are
  rotated so that label ``4 + k`` and ``8 + k`` lie in the same angular
  direction as label ``k``.
* The cyclic-shift rule is decided by all three groups together (summed
  normalised side-length differences), because one group can be square: the
  ``paper`` profile's crossbar is 0.09 m x 0.09 m, where the rule is undefined.
* Canonical half turn. The H maps onto itself under a half turn, so two
  labellings satisfy the rule. We choose the *upright* one: the H's down axis
  (from the midpoint of labels 2, 3 to that of labels 0, 1) points down the image
  (positive v; ties at exactly horizontal go to positive u). For a camera at
  the pad's yaw this is the pad's own label order (``PadSpec.corners_m``), so
  the IBVS never has to turn more than 90 degrees to match the reference.
  ``Labelling.half_turn`` is True when this differs from what the paper's
  literal rule (outer group started at its ±pi cut) would have given.
* Continuity between frames is not the labeller's job: ``relabel_consistent``
  picks, per group, whichever of the two symmetric orders is nearest a
  reference (the previous frame's corners).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import combinations

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

#: All 4-subsets of 12 and of 8 indices, built once (paper section 3: C(12,4), C(8,4)).
_COMBOS_12 = np.array(list(combinations(range(12), 4)), dtype=np.intp)  # (495, 4)
_COMBOS_8 = np.array(list(combinations(range(8), 4)), dtype=np.intp)  # (70, 4)
#: Triangles of a 4-subset: (a, b, c), (a, b, d), (a, c, d), (b, c, d).
_TRIANGLES = np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]], dtype=np.intp)
#: A 4-subset is in convex position when its largest triangle is less than this
#: fraction of its hull: excludes three collinear points and a point inside a triangle.
_CONVEX_TOL = 1.0 - 1e-6
#: A labelled corner may lie at most this fraction of sqrt(outer area) off its H edge line.
_MAX_OFF_LINE = 0.1
#: Below this total evidence the short/long rule cannot orient the H.
_MIN_ELONGATION = 0.05

#: Row k: the indices of a group of 4 cyclically rotated by k (``np.roll(g, -k)``).
_SHIFTS = (np.arange(4)[:, None] + np.arange(4)[None, :]) % 4
_NEXT = _SHIFTS[1]
#: The C(12,3) triangles of 12 points (ascending indices), and for each triple
#: ``i < j < k`` its row there. ``label_corners`` computes the 220 triangle areas
#: once and looks up every 4-subset's four triangles (of all 12 points and of the
#: 8 left after the outer group) instead of recomputing them per subset.
_TRIPLES_12 = np.array(list(combinations(range(12), 3)), dtype=np.intp)  # (220, 3)
_TRIPLE_ID = np.full((12, 12, 12), -1, dtype=np.intp)
_TRIPLE_ID[_TRIPLES_12[:, 0], _TRIPLES_12[:, 1], _TRIPLES_12[:, 2]] = np.arange(len(_TRIPLES_12))

#: Label slices of the outer border, the inner border and the crossbar.
GROUPS = (slice(0, 4), slice(4, 8), slice(8, 12))


@dataclass(frozen=True)
class Labelling:
    """Result of ``label_corners``; falsy when the points cannot be labelled.

    Attributes
    ----------
    corners : ndarray, shape (12, 2), float64
        The points in label order 0..11 (NaN when failed).
    half_turn : bool
        True when the canonical (upright) labelling is the half turn of the
        paper's literal one (outer group started at its ±pi cut).
    reason : str
        Why it failed, or how the orientation was decided.
    """

    corners: NDArray[np.float64]
    half_turn: bool = False
    reason: str = ""
    ok: bool = field(default=True)

    def __bool__(self) -> bool:
        return self.ok

    @classmethod
    def failed(cls, reason: str) -> Labelling:
        return cls(np.full((12, 2), np.nan), False, reason, ok=False)


def _as_points(points: ArrayLike, name: str, n: int) -> NDArray[np.float64]:
    arr = np.asarray(points, dtype=np.float64)
    if arr.shape != (n, 2):
        raise ValueError(f"{name} must have shape ({n}, 2), got {arr.shape}")
    return arr


def _cross(o: NDArray, a: NDArray, b: NDArray) -> NDArray:
    return (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1]) - (a[..., 1] - o[..., 1]) * (
        b[..., 0] - o[..., 0]
    )


def convex_quad_areas(points: NDArray[np.float64], combos: NDArray[np.intp]) -> NDArray:
    """Hull area of every 4-subset, ``-inf`` where the 4 are not in convex position.

    Vectorised over all subsets at once. Each subset's hull area is half the
    sum of its four triangle areas (true for both convex and non-convex
    position); it is a convex quadrilateral iff no triangle fills the hull.

    Parameters
    ----------
    points : ndarray, shape (N, 2)
    combos : ndarray, shape (M, 4)
        Index subsets into ``points``.

    Returns
    -------
    ndarray, shape (M,)
        Areas in squared input units.
    """
    quads = points[combos]  # (M, 4, 2)
    tri = quads[:, _TRIANGLES]  # (M, 4, 3, 2)
    return _hull_areas(0.5 * np.abs(_cross(tri[:, :, 0], tri[:, :, 1], tri[:, :, 2])))


def _hull_areas(t: NDArray[np.float64]) -> NDArray[np.float64]:
    """From the four triangle areas (M, 4) of 4-subsets: hull areas, ``-inf`` if not convex."""
    hull = 0.5 * t.sum(axis=1)
    convex = (t.max(axis=1) < _CONVEX_TOL * hull) & (hull > 0)
    return np.where(convex, hull, -np.inf)


def _subset_areas(tri_area: NDArray[np.float64], quads: NDArray[np.intp]) -> NDArray[np.float64]:
    """``convex_quad_areas`` of 4-subsets (ascending point indices, (M, 4)) of the 12
    points whose 220 triangle areas (rows of ``_TRIPLES_12``) are ``tri_area``.

    The same arithmetic per triangle as ``convex_quad_areas``, so the same values.
    """
    tri = quads[:, _TRIANGLES]  # (M, 4, 3) point indices, ascending within a triangle
    return _hull_areas(tri_area[_TRIPLE_ID[tri[..., 0], tri[..., 1], tri[..., 2]]])


#: The four triangles of each 4-subset of 12 points, as rows of ``_TRIPLES_12``.
_QUAD_TRIPLES_12 = _TRIPLE_ID[
    _COMBOS_12[:, _TRIANGLES][..., 0],
    _COMBOS_12[:, _TRIANGLES][..., 1],
    _COMBOS_12[:, _TRIANGLES][..., 2],
]


def _complements(combos: NDArray[np.intp], n: int) -> NDArray[np.intp]:
    """Row k: the sorted indices of ``range(n)`` not in ``combos[k]``."""
    keep = np.ones((len(combos), n), bool)
    keep[np.arange(len(combos))[:, None], combos] = False
    return np.nonzero(keep)[1].reshape(len(combos), n - combos.shape[1])


#: The points left by each outer 4-subset of 12, and by each inner 4-subset of 8.
_REST_12 = _complements(_COMBOS_12, 12)  # (495, 8)
_REST_8 = _complements(_COMBOS_8, 8)  # (70, 4)
#: For each outer 4-subset, the four triangles (rows of ``_TRIPLES_12``) of each
#: 4-subset of the 8 points it leaves (ascending indices, as ``convex_quad_areas``).
_INNER_QUADS = _REST_12[:, _COMBOS_8][:, :, _TRIANGLES]  # (495, 70, 4, 3)
_INNER_TRIPLES = _TRIPLE_ID[
    _INNER_QUADS[..., 0], _INNER_QUADS[..., 1], _INNER_QUADS[..., 2]
].astype(np.int16)  # (495, 70, 4)
del _INNER_QUADS


def _angles(points: NDArray, center: NDArray) -> NDArray:
    d = points - center
    a = np.arctan2(d[:, 1], d[:, 0])
    return np.where(a <= -np.pi, np.pi, a)  # the paper's domain is (-pi, pi]


def _sort_desc(group: NDArray, angles: NDArray) -> tuple[NDArray, NDArray]:
    """The group and its ``_angles`` sorted by angle, descending."""
    order = np.argsort(-angles, kind="stable")
    return group[order], angles[order]


def _align_to(group: NDArray, angles: NDArray, ref_angles: NDArray) -> NDArray:
    """Cyclic rotation of ``group`` whose points best share directions with a reference.

    ``angles`` and ``ref_angles`` (4,) are the ``_angles`` of the group and of
    the reference group.
    """
    diff = angles[_SHIFTS] - ref_angles[None, :]  # row k: the group rotated by k
    diff = (diff + np.pi) % (2 * np.pi) - np.pi  # wrapped to [-pi, pi)
    return group[_SHIFTS[int(np.argmin(np.sum(diff**2, axis=1)))]]


def _elongations(groups: NDArray) -> NDArray:
    """Per group of 4 ((G, 4, 2)): (sides 1-2, 3-0) minus (sides 0-1, 2-3), normalised.

    > 0 when side 0-1 is short; 0 for a degenerate group.
    """
    d = groups - groups[:, _NEXT]
    s = np.sqrt((d * d).sum(axis=2))  # side lengths, as np.linalg.norm
    a, b = s[:, 0] + s[:, 2], s[:, 1] + s[:, 3]
    total = a + b
    return np.where(total > 0, (b - a) / np.where(total > 0, total, 1.0), 0.0)


def _inside_convex(points: NDArray, quad: NDArray, tol: float) -> bool:
    """All ``points`` inside the convex, ordered ``quad`` by more than ``tol`` (length units)."""
    nxt = quad[_NEXT]
    orientation = np.sign(np.sum(quad[:, 0] * nxt[:, 1] - quad[:, 1] * nxt[:, 0]))  # shoelace
    edges = nxt - quad
    rel = points[:, None, :] - quad[None, :, :]
    side = edges[None, :, 0] * rel[..., 1] - edges[None, :, 1] * rel[..., 0]
    dist = orientation * side / np.sqrt((edges * edges).sum(axis=1))[None, :]
    return bool((dist > tol).all())


#: The H edge lines corners must lie on, in label order: corner ``_ON_LINE[k]`` on the
#: line through corners ``_LINE_A[k]`` and ``_LINE_B[k]``. The bar ends (labels 4, 5 and
#: 6, 7) lie on the outer top and bottom edges (0-1, 2-3), the crossbar corners (8, 11
#: and 9, 10) on the inner sides (7-4, 5-6).
_ON_LINE = np.array([4, 5, 6, 7, 8, 11, 9, 10])
_LINE_A = np.array([0, 0, 2, 2, 7, 7, 5, 5])
_LINE_B = np.array([1, 1, 3, 3, 4, 4, 6, 6])


def _off_h_lines(labelled: NDArray) -> float:
    """Largest distance of a corner of ``labelled`` (12, 2) from the H edge line it must lie on.

    Collinearity survives perspective, so this holds in any view.
    """
    a, b, p = labelled[_LINE_A], labelled[_LINE_B], labelled[_ON_LINE]
    d = b - a
    return float((np.abs(_cross(a, b, p)) / np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-12)).max())


def label_corners(points: ArrayLike, center: ArrayLike) -> Labelling:
    """Group and order 12 H corners into the paper's labels 0..11 (section 3).

    Parameters
    ----------
    points : array_like, shape (12, 2)
        The 12 corners in any order, pixels (or metres in the pad frame; any
        frame with y down like the image).
    center : array_like, shape (2,)
        The pad centre the angles are measured about (the paper's "centroid of
        the helipad"), same units.

    Returns
    -------
    Labelling
        Falsy (with ``reason``) when the points do not form an H: degenerate
        groups, inner points outside the outer border, no elongated group to
        orient by, or a corner off the H edge line it must lie on (the bar
        ends on the outer top/bottom edges, the crossbar corners on the inner
        sides: collinearity is kept by perspective).
    """
    pts = _as_points(points, "points", 12)
    c = np.asarray(center, dtype=np.float64)
    if c.shape != (2,):
        raise ValueError(f"center must have shape (2,), got {c.shape}")
    if not (np.all(np.isfinite(pts)) and np.all(np.isfinite(c))):
        return Labelling.failed("non-finite input")

    tri = pts[_TRIPLES_12]  # (220, 3, 2): every triangle's area once, shared below
    tri_area = 0.5 * np.abs(_cross(tri[:, 0], tri[:, 1], tri[:, 2]))
    areas12 = _hull_areas(tri_area[_QUAD_TRIPLES_12])
    best = int(np.argmax(areas12))
    if not np.isfinite(areas12[best]):
        return Labelling.failed("no convex outer quadrilateral")
    outer_idx = _COMBOS_12[best]
    rest = _REST_12[best]
    areas8 = _hull_areas(tri_area[_INNER_TRIPLES[best]])
    best8 = int(np.argmax(areas8))
    if not np.isfinite(areas8[best8]):
        return Labelling.failed("no convex inner quadrilateral")
    inner_idx = rest[_COMBOS_8[best8]]
    bar_idx = rest[_REST_8[best8]]

    angles = _angles(pts, c)
    outer, outer_angles = _sort_desc(pts[outer_idx], angles[outer_idx])
    scale = float(np.sqrt(areas12[best]))
    if not np.isfinite(_subset_areas(tri_area, bar_idx[None])[0]):
        return Labelling.failed("crossbar points not a convex quadrilateral")
    if not _inside_convex(pts[rest], outer, tol=-0.03 * scale):
        return Labelling.failed("inner points outside the outer border")
    inner = _align_to(*_sort_desc(pts[inner_idx], angles[inner_idx]), outer_angles)
    bar = _align_to(*_sort_desc(pts[bar_idx], angles[bar_idx]), outer_angles)

    # Cyclic-shift rule (paper section 3), decided jointly: edge 0-1 short for the
    # outer and inner groups, long for the crossbar ("the rule is inverted").
    e_outer, e_inner, e_bar = _elongations(np.stack((outer, inner, bar))).tolist()
    evidence = e_outer + e_inner - e_bar
    if abs(evidence) < _MIN_ELONGATION:
        return Labelling.failed("no elongated group: orientation undefined")
    shift = 0 if evidence > 0 else 1
    # The paper's literal start: outer group from its ±pi cut, shifted by the rule.
    literal = shift
    # Canonical half turn: the H's down axis (midpoint of edge 2-3 -> midpoint of
    # edge 0-1) points down the image.
    cand = outer[_SHIFTS[shift]]
    down = 0.5 * (cand[0] + cand[1] - cand[2] - cand[3])
    if down[1] < 0 or (down[1] == 0 and down[0] < 0):
        shift += 2
    labelled = np.concatenate([g[_SHIFTS[shift]] for g in (outer, inner, bar)])
    off = _off_h_lines(labelled) / scale
    if off > _MAX_OFF_LINE:
        return Labelling.failed(f"not an H: a corner lies {off:.2f} of the size off its edge")
    half_turn = (shift - literal) % 4 == 2
    reason = "upright: label 0-1 edge towards +v" + (
        " (half turn of the paper's ±pi-cut start)" if half_turn else ""
    )
    return Labelling(labelled, half_turn, reason)


def half_turn_relabel(corners: ArrayLike) -> NDArray[np.float64]:
    """The labelling the H's half-turn symmetry maps ``corners`` to, ``(12, 2)``."""
    pts = _as_points(corners, "corners", 12)
    return np.concatenate([np.roll(pts[g], -2, axis=0) for g in GROUPS])


def relabel_consistent(corners: ArrayLike, reference: ArrayLike) -> NDArray[np.float64]:
    """Relabel ``corners`` among its symmetric equivalents to best match ``reference``.

    For each group of 4 the two orders that satisfy the labelling rule are the
    given one and its half turn (the H's symmetry, or a group's own ±pi cut
    falling elsewhere); the one with the smaller summed squared distance to
    the reference group is kept, so labels stay continuous frame to frame.

    Parameters
    ----------
    corners, reference : array_like, shape (12, 2)
        Labelled corners, same units (pixels).

    Returns
    -------
    ndarray, shape (12, 2), float64
    """
    pts = _as_points(corners, "corners", 12)
    ref = _as_points(reference, "reference", 12)
    turned = pts[_HALF_TURN]
    # Per group, the sum of its 8 squared coordinate differences (np.sum's order).
    d_turned = ((turned - ref) ** 2).reshape(3, 8).sum(axis=1)
    d_given = ((pts - ref) ** 2).reshape(3, 8).sum(axis=1)
    flip = np.repeat(d_turned < d_given, 4)
    return np.where(flip[:, None], turned, pts)


#: Label k's partner under the half turn: each group of 4 rolled by 2.
_HALF_TURN = np.concatenate([np.roll(np.arange(12)[g], -2) for g in GROUPS])


def match_expected(
    points: ArrayLike, expected_uv: ArrayLike, max_px: float
) -> NDArray[np.float64] | None:
    """Label 12 points by the expected corners they lie nearest, when that is unambiguous.

    Each expected corner takes its nearest point; the result is accepted when
    that is one-to-one, every point is within ``max_px`` of its expected corner,
    and the expected corners are more than ``max_px`` plus that largest distance
    apart. Then any other assignment puts some point more than ``max_px`` from
    its expected corner, so this is the one labelling that ``relabel_consistent``
    of ``label_corners`` could give within ``max_px``.

    Parameters
    ----------
    points : array_like, shape (12, 2)
        The points in any order.
    expected_uv : array_like, shape (12, 2)
        Where the labelled corners are expected (same units).
    max_px : float
        Largest distance allowed between a point and its expected corner.

    Returns
    -------
    ndarray, shape (12, 2), or None
        The points in label order, or None when the match is ambiguous or too far.
    """
    pts = _as_points(points, "points", 12)
    exp = _as_points(expected_uv, "expected_uv", 12)
    d = pts[:, None, :] - exp[None, :, :]
    dist2 = np.add.reduce(d * d, axis=2)  # (point, expected corner)
    nearest = dist2.argmin(axis=0)
    if np.unique(nearest).size != 12:
        return None
    worst = float(np.sqrt(dist2[nearest, _LABELS].max()))
    e = exp[_PAIRS_I] - exp[_PAIRS_J]
    spacing = float(np.sqrt(np.add.reduce(e * e, axis=1).min()))
    if worst > max_px or spacing <= max_px + worst:
        return None
    return pts[nearest]


_LABELS = np.arange(12)
_PAIRS_I, _PAIRS_J = np.triu_indices(12, k=1)


# ---------------------------------------------------------------------------
# Corner extraction (paper sections 2.3 and 3)
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class CornerParams:
    """Parameters of the H extraction and Shi-Tomasi corner detection.

    Attributes
    ----------
    size_px : int
        Side the patch is resized to before extraction (paper section 2.3: 228).
        Every length below in "normalised px" is at this size.
    approx_eps_px : float
        ``approxPolyDP`` tolerance when smoothing the H contour, normalised px.
    blur_ksize : int
        Gaussian blur kernel applied to the redrawn H (paper: "redrawing the
        contours with blur"), normalised px, odd.
    quality_level : float
        Shi-Tomasi quality level relative to the strongest corner.
    min_distance_frac : float
        Minimum corner spacing as a fraction of the H's stroke width measured
        on the mask (docs/architecture.md §7.2: no fixed spacing at native resolution).
    block_size : int
        Shi-Tomasi structure-tensor window, normalised px.
    subpix : bool
        Refine each corner with ``cornerSubPix`` on the original grey patch.
    subpix_win_frac : float
        Half window of the refinement as a fraction of the stroke width in
        original pixels (smaller than a stroke so neighbouring corners stay out).
    min_h_area_px : float
        Smallest H component accepted, normalised px squared.
    """

    size_px: int = 228
    approx_eps_px: float = 2.0
    blur_ksize: int = 5
    quality_level: float = 0.01
    min_distance_frac: float = 0.5
    block_size: int = 5
    subpix: bool = True
    subpix_win_frac: float = 0.35
    min_h_area_px: float = 200.0

    def __post_init__(self) -> None:
        if self.size_px < 32:
            raise ValueError(f"size_px must be >= 32, got {self.size_px}")
        if self.blur_ksize < 1 or self.blur_ksize % 2 == 0:
            raise ValueError(f"blur_ksize must be odd and positive, got {self.blur_ksize}")
        if not 0 < self.quality_level < 1:
            raise ValueError(f"quality_level must be in (0, 1), got {self.quality_level}")
        if self.block_size < 3:
            raise ValueError(f"block_size must be >= 3, got {self.block_size}")


@dataclass(frozen=True)
class HCorners:
    """Result of ``find_h_corners``; falsy when no H with 12 corners was found.

    Attributes
    ----------
    corners_uv : ndarray, shape (12, 2)
        Labelled corners in the coordinates of the image the patch came from
        (patch pixels plus ``origin_uv``); NaN when failed.
    labelling : Labelling
        The labelling of those corners (``half_turn``, ``reason``).
    area_px : float
        Area of the H component, original pixels squared.
    centroid_uv : ndarray, shape (2,)
        Centroid of the H component.
    bbox_uv : tuple of float
        ``(x, y, w, h)`` around the H component.
    stroke_px : float
        Estimated stroke width of the H, original pixels.
    reason : str
        Why it failed (empty on success).
    """

    corners_uv: NDArray[np.float64]
    labelling: Labelling
    area_px: float
    centroid_uv: NDArray[np.float64]
    bbox_uv: tuple[float, float, float, float]
    stroke_px: float
    reason: str = ""

    def __bool__(self) -> bool:
        return not self.reason

    @classmethod
    def failed(cls, reason: str, area_px: float = 0.0) -> HCorners:
        nan2 = np.full(2, np.nan)
        return cls(
            np.full((12, 2), np.nan),
            Labelling.failed(reason),
            area_px,
            nan2,
            (0.0, 0.0, 0.0, 0.0),
            0.0,
            reason,
        )


def _check_patch(patch: NDArray, name: str) -> NDArray[np.uint8]:
    arr = np.asarray(patch)
    if arr.ndim != 2 or arr.dtype != np.uint8:
        raise ValueError(f"{name} must be a 2-D uint8 array, got {arr.dtype} {arr.shape}")
    if min(arr.shape) < 4:
        raise ValueError(f"{name} is too small: {arr.shape}")
    return arr


def _smooth_redraw(mask: NDArray[np.uint8], eps_px: float, ksize: int) -> NDArray[np.uint8]:
    """Paper section 2.3: approximate the H contour, redraw it filled, blur."""
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    out = np.zeros_like(mask)
    if not contours:
        return out
    contour = max(contours, key=cv2.contourArea)
    poly = cv2.approxPolyDP(contour, eps_px, True)
    cv2.fillPoly(out, [poly], 255, lineType=cv2.LINE_AA)
    return np.asarray(cv2.GaussianBlur(out, (ksize, ksize), 0), dtype=np.uint8)


def extract_h_mask(
    binary: NDArray[np.uint8], keep: NDArray[np.uint8] | None = None
) -> tuple[NDArray[np.uint8], NDArray[np.float64]]:
    """Keep the H: the largest bright component (paper section 2.3), within ``keep``.

    Parameters
    ----------
    binary : ndarray, shape (H, W), uint8
        0/255 image, bright = paint.
    keep : ndarray, shape (H, W), uint8, optional
        Region the H must lie in (the inside of the ring: docs/architecture.md §7.2: on a
        thin-stroke mat the ring is the largest component, so it is masked off
        first). Components touching the outside of ``keep`` are cut at its edge.

    Returns
    -------
    mask : ndarray, shape (H, W), uint8
        0/255 mask of the H component (all zero when there is none).
    stats : ndarray, shape (5,)
        ``x, y, w, h, area`` of that component (zeros when none).
    """
    src = binary if keep is None else cv2.bitwise_and(binary, keep)
    mask, stats, _ = _largest_component(np.asarray(src, np.uint8))
    return mask, stats


def _largest_component(
    src: NDArray[np.uint8],
) -> tuple[NDArray[np.uint8], NDArray[np.float64], NDArray[np.float64]]:
    """``extract_h_mask`` of an already masked image, and the component's centroid."""
    # BBDT (Grana 2010) rather than the default (Spaghetti): both scan 2x2 blocks
    # and number components in the same order, but BBDT with statistics is the
    # faster on the tracker's 228 px patches (docs/tracking.md).
    n, labels, stats, centroids = cv2.connectedComponentsWithStatsWithAlgorithm(
        src, 8, cv2.CV_32S, cv2.CCL_BBDT
    )
    if n < 2:
        return np.zeros_like(src), np.zeros(5), np.full(2, np.nan)
    best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    mask = np.multiply(labels == best, 255, dtype=np.uint8)
    return mask, stats[best].astype(np.float64), centroids[best].astype(np.float64)


def _stroke_width(mask: NDArray[np.uint8]) -> float:
    """Typical stroke width of a 0/255 mask: twice its median inner distance, px."""
    dist = cv2.distanceTransform(mask, cv2.DIST_L2, 3)
    top = dist.max()
    ridge = dist[dist >= 0.5 * top] if top > 0 else dist.ravel()
    n = ridge.size
    if n == 0:
        return 0.0
    # np.median (float32: the two middle values' float32 mean), by one partition.
    k = n // 2
    if n % 2:
        median = np.partition(ridge, k)[k]
    else:
        part = np.partition(ridge, (k - 1, k))
        median = (part[k - 1] + part[k]) / 2
    return float(2.0 * median)


def flatten_light(patch: NDArray[np.uint8], window_px: float) -> NDArray[np.uint8]:
    """The crop with the light across it taken out, before a threshold.

    The ground level under each pixel is the grey opening by a square wider than
    any stroke (a shadow's edge, a step, is kept by an opening as it is), the paint
    level the dilation by the same square; each pixel is put on the scale from the
    one to the other, with a floor of half the crop's largest such span (a dimmed
    half keeps its paint bright; the plain disc, far from any paint, stays dark).
    Departure from the paper, whose single threshold per crop split a hard shadow
    across a pad off as if it were paint, or the shadowed paint off as ground.
    """
    k = max(3, 2 * round(window_px / 2) + 1)
    square = cv2.getStructuringElement(cv2.MORPH_RECT, (k, k))
    ground = cv2.morphologyEx(patch, cv2.MORPH_OPEN, square)
    span = cv2.subtract(cv2.dilate(patch, square), ground).astype(np.float32)
    floor = max(0.5 * float(span.max()), 1.0)
    out = cv2.subtract(patch, ground).astype(np.float32) * (255 / np.maximum(span, floor))
    return np.clip(out, 0, 255).astype(np.uint8)


@dataclass(frozen=True)
class _HComponent:
    """The H's component at the normalised size (``_h_component``); ``mask`` None if none."""

    mask: NDArray[np.uint8] | None  # 0/255, cropped to its box plus a margin
    stats: NDArray[np.float64]  # x, y, w, h, area at the normalised size
    box_origin: NDArray[np.float64]  # normalised-size position of the mask's pixel (0, 0)
    area_px: float  # original pixels squared
    sx: float
    sy: float
    scale: float
    centroid: NDArray[np.float64]  # of the component, normalised size (its labelling's)


def _h_component(
    gray: NDArray[np.uint8],
    params: CornerParams,
    keep: NDArray[np.uint8] | None,
    threshold: float | None,
    *,
    upscale: bool = True,
) -> _HComponent:
    """Paper section 2.3 up to the H's mask: threshold, resize, largest component in ``keep``.

    ``upscale=False`` leaves a patch smaller than ``params.size_px`` at its own
    size (the smallest component accepted scaled to it): enough for the H's area.
    """
    h, w = gray.shape
    scale = params.size_px / max(h, w)
    min_area = params.min_h_area_px
    if scale > 1 and not upscale:
        min_area, scale = min_area / scale**2, 1.0
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    sx, sy = size[0] / w, size[1] / h  # cv2.resize maps pixel centres: u' = (u + .5) s - .5
    interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
    small = gray if scale == 1 else cv2.resize(gray, size, interpolation=interp)
    if threshold is None:
        _, binary = cv2.threshold(small, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
    else:
        _, binary = cv2.threshold(small, threshold, 255, cv2.THRESH_BINARY)
    # The rest works on the H's bounding box plus a margin wider than the blur and
    # the corner window: everything outside it is zero, so the results are those of
    # the whole patch at a fraction of the cost.
    margin = params.blur_ksize + params.block_size + 2
    keep_small = None
    rx0, ry0, rx1, ry1 = 0, 0, size[0], size[1]
    if keep is not None:
        keep_small = (
            keep
            if scale == 1
            else np.asarray(cv2.resize(keep, size, interpolation=cv2.INTER_NEAREST), np.uint8)
        )
        # Only the keep region can hold the H: components are labelled in its
        # bounding box plus that margin, which contains the H's box plus margin
        # below, so the mask and its statistics are those of the whole patch.
        kx, ky, kw, kh = cv2.boundingRect(keep_small)
        rx0, ry0 = max(kx - margin, 0), max(ky - margin, 0)
        rx1, ry1 = min(kx + kw + margin, size[0]), min(ky + kh + margin, size[1])
        keep_small = keep_small[ry0:ry1, rx0:rx1]
    crop = np.asarray(binary, np.uint8)[ry0:ry1, rx0:rx1]
    src = crop if keep_small is None else cv2.bitwise_and(crop, keep_small)
    mask, stats, centroid = _largest_component(np.asarray(src, np.uint8))
    area_small = float(stats[4])
    area_px = area_small / (sx * sy)
    if area_small < min_area:
        return _HComponent(None, stats, np.zeros(2), area_px, sx, sy, scale, centroid)
    stats[:2] += (rx0, ry0)
    centroid += (rx0, ry0)
    bx0, by0 = max(int(stats[0]) - margin, 0), max(int(stats[1]) - margin, 0)
    bx1 = min(int(stats[0] + stats[2]) + margin, size[0])
    by1 = min(int(stats[1] + stats[3]) + margin, size[1])
    mask = np.ascontiguousarray(mask[by0 - ry0 : by1 - ry0, bx0 - rx0 : bx1 - rx0])
    box_origin = np.array([bx0, by0], np.float64)
    return _HComponent(mask, stats, box_origin, area_px, sx, sy, scale, centroid)


def find_h_corners(
    patch: NDArray[np.uint8],
    params: CornerParams = CornerParams(),
    *,
    origin_uv: ArrayLike = (0.0, 0.0),
    center_uv: ArrayLike | None = None,
    keep: NDArray[np.uint8] | None = None,
    threshold: float | None = None,
    expected_uv: ArrayLike | None = None,
    max_expected_px: float = 6.0,
) -> HCorners:
    """Extract the H from a grey patch and return its 12 labelled corners.

    Pipeline (paper sections 2.3, 3): threshold (Otsu unless ``threshold`` is
    given), resize to ``params.size_px`` (isotropic: the longer side), keep the
    H component, approximate and redraw its contour with blur, Shi-Tomasi for
    12 corners, optional ``cornerSubPix`` on the original patch, label.

    With ``expected_uv`` (a tracker's prediction) the corners take the labels of
    the expected corners they lie nearest when ``match_expected`` finds that
    unambiguous; the section 3 labelling runs only otherwise. Where the labelling
    followed by ``relabel_consistent`` towards ``expected_uv`` gives corners within
    ``max_expected_px`` of it, this is the same answer at a fraction of the cost.

    Parameters
    ----------
    patch : ndarray, shape (H, W), uint8
        Grey (or 0/255 binary) region around the H, bright H on dark ground.
    params : CornerParams
    origin_uv : array_like, shape (2,)
        Image position of the patch's pixel (0, 0); corners are returned in
        image coordinates, so a patch cut at a frame edge keeps its true offset.
    center_uv : array_like, shape (2,), optional
        Pad centre for the angle sort (image coordinates); default the H
        centroid.
    keep : ndarray, same shape as ``patch``, uint8, optional
        Non-zero where the H may be (inside the ring).
    threshold : float, optional
        Grey level separating paint from ground; default Otsu on the patch.
    expected_uv : array_like, shape (12, 2), optional
        Where the labelled corners are expected, image coordinates.
    max_expected_px : float
        How far from ``expected_uv`` a corner labelled by it may lie.

    Returns
    -------
    HCorners
        Falsy with a reason when no H with 12 labellable corners is found.
    """
    gray = _check_patch(patch, "patch")
    if keep is not None and np.asarray(keep).shape != gray.shape:
        raise ValueError(f"keep must have the patch's shape {gray.shape}, got {keep.shape}")
    origin = np.asarray(origin_uv, dtype=np.float64).reshape(2)
    comp = _h_component(gray, params, keep, threshold)
    mask, box_origin, area_px = comp.mask, comp.box_origin, comp.area_px
    if mask is None:
        return HCorners.failed("no H component", area_px)
    sx, sy, scale = comp.sx, comp.sy, comp.scale
    stroke_small = _stroke_width(mask)
    smooth = _smooth_redraw(mask, params.approx_eps_px, params.blur_ksize)
    min_dist = max(2.0, params.min_distance_frac * stroke_small)
    found = cv2.goodFeaturesToTrack(
        smooth, 12, params.quality_level, min_dist, blockSize=params.block_size
    )
    if found is None or len(found) < 12:
        return HCorners.failed(f"{0 if found is None else len(found)} corners, need 12", area_px)
    pts_small = found.reshape(-1, 2).astype(np.float64) + box_origin
    pts = np.column_stack([(pts_small[:, 0] + 0.5) / sx - 0.5, (pts_small[:, 1] + 0.5) / sy - 0.5])
    stroke_px = stroke_small / scale
    if params.subpix and min(gray.shape) >= 9:
        win = int(np.clip(round(params.subpix_win_frac * stroke_px), 2, 15))
        win = min(win, (min(gray.shape) - 5) // 2)
        crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
        refined = cv2.cornerSubPix(
            gray, pts.astype(np.float32).reshape(-1, 1, 2), (win, win), (-1, -1), crit
        ).reshape(-1, 2)
        # A corner that wanders more than a stroke has locked onto something else.
        moved = np.linalg.norm(refined - pts, axis=1)
        pts = np.where((moved < 0.5 * stroke_px)[:, None], refined, pts)
    centroid, bbox = _centroid_bbox(comp, origin)
    if expected_uv is not None:
        matched = match_expected(pts + origin, expected_uv, max_expected_px)
        if matched is not None:
            lab = Labelling(matched, False, "labelled by the expected corners")
            return HCorners(matched, lab, area_px, centroid + origin, bbox, stroke_px)
    center = centroid if center_uv is None else np.asarray(center_uv, float).reshape(2) - origin
    lab = label_corners(pts, center)
    if not lab:
        return HCorners.failed(f"labelling: {lab.reason}", area_px)
    return HCorners(lab.corners + origin, lab, area_px, centroid + origin, bbox, stroke_px)


def _centroid_bbox(
    comp: _HComponent, origin: NDArray[np.float64], *, moments: bool = True
) -> tuple[NDArray[np.float64], tuple[float, float, float, float]]:
    """The component's centroid (patch pixels) and its box (image pixels).

    The centroid from the mask's moments (the detector's, as ever), or with
    ``moments=False`` the one the component labelling gave (equal to rounding).
    """
    assert comp.mask is not None
    if moments:
        m = cv2.moments(comp.mask, binaryImage=True)
        centroid_small = np.array([m["m10"] / m["m00"], m["m01"] / m["m00"]]) + comp.box_origin
    else:
        centroid_small = comp.centroid
    centroid = (centroid_small + 0.5) / np.array([comp.sx, comp.sy]) - 0.5
    bx, by, bw, bh = comp.stats[:4]
    bbox = (bx / comp.sx + origin[0], by / comp.sy + origin[1], bw / comp.sx, bh / comp.sy)
    return centroid, bbox


def refine_h_corners(
    patch: NDArray[np.uint8],
    expected_uv: ArrayLike,
    stroke_px: float,
    params: CornerParams = CornerParams(),
    *,
    origin_uv: ArrayLike = (0.0, 0.0),
    keep: NDArray[np.uint8] | None = None,
    max_px: float = 0.5,
) -> HCorners:
    """The H's 12 corners refined from where a tracker expects them, and the H's area.

    The H's component is extracted as by ``find_h_corners`` (threshold, resize,
    largest component in ``keep``: its area feeds the area check; a patch smaller
    than ``params.size_px`` is not enlarged, the area needs no more), but the
    corners are not searched for: ``cornerSubPix`` on the grey patch starts at
    the expected corners, which keep their labels. Departure from the paper
    (section 4 runs the section 3 extraction on every tracked frame): the
    Shi-Tomasi search, the contour redraw and the labelling are what a tracker
    already knows to a few pixels; ``find_h_corners`` gives the same sub-pixel
    corners from Shi-Tomasi's starting points instead.

    Falsy when there is no H component, an expected corner is too near the
    patch's edge, a corner moves more than ``max_px`` or half a stroke (the
    expectation was off, or the corner is rounded and ``cornerSubPix`` slides
    along its edge: the full extraction is the better judge then), a
    refined corner is not on the component's edge (under an occluder, in flat
    paint or ground), or off the H edge line it must lie on.

    Parameters
    ----------
    patch : ndarray, shape (H, W), uint8
    expected_uv : array_like, shape (12, 2)
        Labelled corners expected, image coordinates.
    stroke_px : float
        The H's stroke width in patch pixels (sets the refinement window).
    params : CornerParams
    origin_uv : array_like, shape (2,)
        Image position of the patch's pixel (0, 0).
    keep : ndarray, same shape as ``patch``, uint8, optional
        Non-zero where the H may be.
    max_px : float
        Largest move of a corner from where it was expected, patch pixels.
    """
    gray = _check_patch(patch, "patch")
    if keep is not None and np.asarray(keep).shape != gray.shape:
        raise ValueError(f"keep must have the patch's shape {gray.shape}, got {keep.shape}")
    origin = np.asarray(origin_uv, dtype=np.float64).reshape(2)
    exp = _as_points(expected_uv, "expected_uv", 12) - origin
    comp = _h_component(gray, params, keep, None, upscale=False)
    if comp.mask is None:
        return HCorners.failed("no H component", comp.area_px)
    h, w = gray.shape
    win = min(max(round(params.subpix_win_frac * stroke_px), 2), 15)
    u0, v0 = exp.min(axis=0).tolist()
    u1, v1 = exp.max(axis=0).tolist()
    if u0 < win + 1 or v0 < win + 1 or u1 > w - 2 - win or v1 > h - 2 - win:
        return HCorners.failed("an expected corner is at the patch's edge", comp.area_px)
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
    refined = cv2.cornerSubPix(
        gray, exp.astype(np.float32).reshape(-1, 1, 2), (win, win), (-1, -1), crit
    ).reshape(-1, 2)
    pts = refined.astype(np.float64)
    d = pts - exp
    moved = float(np.sqrt(np.add.reduce(d * d, axis=1).max()))
    if moved > min(max_px, 0.5 * stroke_px):
        return HCorners.failed(f"a corner moved {moved:.1f} px from where expected", comp.area_px)
    if not _on_component_edge(
        comp, pts, max(1, round(params.subpix_win_frac * stroke_px * comp.scale))
    ):
        return HCorners.failed("a corner is not on the H's edge", comp.area_px)
    q = pts[:4]
    q_next = q[_NEXT]
    outer_area = 0.5 * abs(float(np.dot(q[:, 0], q_next[:, 1]) - np.dot(q[:, 1], q_next[:, 0])))
    off = _off_h_lines(pts) / max(np.sqrt(outer_area), 1e-9)
    if off > _MAX_OFF_LINE:
        return HCorners.failed(f"not an H: a corner lies {off:.2f} of the size off its edge")
    centroid, bbox = _centroid_bbox(comp, origin, moments=False)
    corners = pts + origin
    lab = Labelling(corners, False, "refined from the expected corners")
    return HCorners(corners, lab, comp.area_px, centroid + origin, bbox, float(stroke_px))


def _on_component_edge(comp: _HComponent, pts: NDArray[np.float64], r: int) -> bool:
    """Whether every point has both H and not-H pixels of the component's mask within ``r``."""
    assert comp.mask is not None
    mask = comp.mask
    mh, mw = mask.shape
    small = (pts + 0.5) * np.array([comp.sx, comp.sy]) - 0.5 - comp.box_origin
    c = np.rint(small).astype(np.intp)
    if c.min() < 0 or c[:, 0].max() >= mw or c[:, 1].max() >= mh:
        return False
    k = np.arange(-r, r + 1)
    # Each point's square window, clamped to the mask (as a slice would be).
    rows = np.minimum(np.maximum(c[:, 1, None] + k, 0), mh - 1)[:, :, None]
    cols = np.minimum(np.maximum(c[:, 0, None] + k, 0), mw - 1)[:, None, :]
    win = mask[rows, cols].reshape(len(c), -1)
    return bool(((win.min(axis=1) == 0) & (win.max(axis=1) == 255)).all())
