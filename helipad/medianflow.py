"""Median Flow: box tracking by forward-backward-checked Lucas-Kanade flow.

Kalal, Mikolajczyk & Matas, "Forward-Backward Error: Automatic Detection of
Tracking Failures" (ICPR 2010), the tracker the paper uses between detections
(paper section 4). opencv-python-headless has no Median Flow (only the contrib
wheel does), so it is built here on ``cv2.calcOpticalFlowPyrLK``:

1. a regular grid of points in the box of the previous frame;
2. pyramidal LK forward (previous -> next) and backward (next -> previous);
   the forward-backward (FB) error of a point is the distance between where it
   started and where the backward track ends. The backward track starts from
   the forward flow's median shift and runs on two pyramid levels only (the
   forward track searched the whole margin already); each point still finds its
   own way back, so the FB error keeps its meaning. Given a guess of the motion
   (the tracker's constant-velocity one), the forward track also starts there
   on two levels, and the whole search runs only if that step fails;
3. normalised cross-correlation (NCC) of the patches around each matched pair;
4. of the points both directions tracked, keep those no worse than the median
   FB error *and* no worse than the median NCC (the better half by each);
5. the box scales by the median ratio of pairwise point distances and its
   centre moves by the median of the kept points' votes for it (each point's
   match minus its scaled, rotated offset from the centre; with no scale or
   rotation change this is Kalal's median displacement, without the bias
   off-centre points give it under zoom). The median change of pairwise
   directions is the in-plane rotation; the box ignores it (it stays
   axis-aligned). On the paper's pad it is biased towards zero: the ring is
   rotation invariant and LK sees no motion along it, so the tracker measures
   the rotation from the corners instead (``helipad.track``);
6. failure: too few points survive, the median FB error is too large, the
   matched patches do not correlate, the kept points disagree with the
   estimated motion (Kalal's failure test), the scale step is implausible, or
   the box leaves the frame.

The flow runs at the finest pyramid level where the box is at most
``max_box_px`` wide (close to the pad, full resolution windows see only flat
paint; see ``MedianFlowParams``).

Each frame's image pyramid is built once by ``build_frame`` and used for both
directions and again as the "previous" frame of the next step. OpenCV's Python
binding cannot take a prebuilt pyramid in ``calcOpticalFlowPyrLK`` (opencv/opencv#4777
and opencv/opencv#7236: the levels must be ROI views of one padded buffer, which
numpy arrays are not), so the coarse-to-fine loop is run here, one
``maxLevel=0`` LK call per level on crops around the points, with the flow of
each level as the initial guess of the next finer one -- the same scheme OpenCV
runs inside, without rebuilding any pyramid. Cropping also keeps the per-call
derivative computation proportional to the box, not to the frame: only the
coarsest level's crop spans the whole search region.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray


@dataclass(frozen=True)
class MedianFlowParams:
    """Median Flow settings. Defaults are measured, not inherited (see notes).

    Attributes
    ----------
    grid_points : int
        Points per side of the grid placed in the box (Kalal 2010: 10x10).
    win_size_px : int
        Side of the LK integration window at each pyramid level. OpenCV
        contrib's Median Flow uses 3x3, which on the paper's pad (large flat
        black and white areas, texture only at edges) loses most points;
        9x9 keeps enough of them at a fraction of the cost of 15x15 (measured
        on rendered sequences in ``tests/unit/test_medianflow.py``).
    max_level : int
        Highest pyramid level (0 = no pyramid). Rendered flights need three
        (1 m/s sideways at 1 m is about 18 px per frame at 30 fps), but the
        real mat frames jump 20 to 650 px from one to the next; five levels
        (x32) with the 120 px margin carry many more of them at little cost
        (docs/tracking.md).
    lk_iterations : int
        LK iteration limit per level.
    lk_epsilon_px : float
        LK convergence threshold per level.
    min_eig_threshold : float
        LK rejects a point whose window's spatial gradient matrix has a
        minimum eigenvalue below this (OpenCV's normalised units). Flat
        interior of the pad and ground carries no flow, so points there are
        dropped before they can vote.
    ncc_patch_px : int
        Side of the patch compared by NCC around a matched pair (odd).
    max_median_fb_px : float
        Failure if the median FB error of the kept points exceeds this.
    max_median_residual_px : float
        Kalal's failure test: failure if the median distance of the kept
        points from where the estimated motion puts them exceeds this.
        Contrib uses 10 px; the pad and the ground around it are one plane
        seen nearly head-on, so true matches fit the similarity to about a
        pixel, while LK's wrong convergences scatter by several.
    min_median_ncc : float
        Failure if the median NCC of the kept pairs is below this: LK from
        too far away can converge to a wrong spot both ways with a small
        FB error, but the patches then do not match.
    min_points : int
        Failure if fewer points survive the filters.
    max_scale_step : float
        Failure if the scale changes by more than this factor in one step
        (a 5 -> 1 m descent at 1 m/s changes scale by at most 3.5 %/frame).
    min_box_px : float
        Failure if the box gets smaller than this on either side.
    min_inside_fraction : float
        Failure if less than this fraction of the box's area lies inside the
        image (the box is leaving the frame).
    search_margin_px : float
        How far a point may move between frames (plus room for the largest
        scale step), level-0 pixels; motion beyond it is lost. Only the
        coarsest level's crop spans it, so it costs little.
    max_box_px : float
        Median Flow works at the finest pyramid level at which the box is at
        most this wide. Close to the pad (a 380 px box at 1 m) a grid point's
        window at full resolution mostly sees flat paint, where LK slides
        along edges; one level up the same window spans twice the detail, at
        a quarter of the cost. Sub-pixel LK keeps the error near 0.2 px.
    """

    grid_points: int = 10
    win_size_px: int = 9
    max_level: int = 5
    lk_iterations: int = 20
    lk_epsilon_px: float = 0.03
    min_eig_threshold: float = 1e-4
    ncc_patch_px: int = 11
    max_median_fb_px: float = 2.0
    max_median_residual_px: float = 3.0
    min_median_ncc: float = 0.5
    min_points: int = 8
    max_scale_step: float = 1.25
    min_box_px: float = 8.0
    min_inside_fraction: float = 0.6
    search_margin_px: float = 120.0
    max_box_px: float = 128.0

    def __post_init__(self) -> None:
        if self.grid_points < 3:
            raise ValueError(f"grid_points must be >= 3, got {self.grid_points}")
        if self.win_size_px < 3:
            raise ValueError(f"win_size_px must be >= 3, got {self.win_size_px}")
        if self.max_level < 0:
            raise ValueError(f"max_level must be >= 0, got {self.max_level}")
        if self.ncc_patch_px < 3 or self.ncc_patch_px % 2 == 0:
            raise ValueError(f"ncc_patch_px must be odd and >= 3, got {self.ncc_patch_px}")
        if self.min_points < 2:
            raise ValueError(f"min_points must be >= 2, got {self.min_points}")
        if self.max_scale_step <= 1.0:
            raise ValueError(f"max_scale_step must be > 1, got {self.max_scale_step}")
        if self.max_box_px < 4 * self.win_size_px:
            raise ValueError(f"max_box_px must be >= 4 windows, got {self.max_box_px}")
        if self.search_margin_px < 0:
            raise ValueError(f"search_margin_px must be >= 0, got {self.search_margin_px}")
        if not 0.0 < self.min_inside_fraction <= 1.0:
            raise ValueError(
                f"min_inside_fraction must be in (0, 1], got {self.min_inside_fraction}"
            )


@dataclass(frozen=True)
class FlowFrame:
    """One grey frame and its LK pyramid, built once and reused.

    Attributes
    ----------
    levels : tuple of ndarray, uint8
        ``levels[0]`` is the frame (H, W); ``levels[k]`` is ``cv2.pyrDown``
        applied k times, so a pixel ``uv`` of level 0 is ``uv / 2**k`` there.
    """

    levels: tuple[NDArray[np.uint8], ...] = field(repr=False)

    @property
    def gray(self) -> NDArray[np.uint8]:
        """The full-resolution frame, (H, W) uint8."""
        return self.levels[0]

    @property
    def max_level(self) -> int:
        """Highest pyramid level held."""
        return len(self.levels) - 1

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)`` of the frame."""
        return (int(self.gray.shape[0]), int(self.gray.shape[1]))


@dataclass(frozen=True)
class MedianFlowResult:
    """Outcome of one Median Flow step; falsy on failure.

    Attributes
    ----------
    ok : bool
        Whether the step succeeded (also the truth value).
    reason : str
        Why it failed ("" on success).
    box_xywh : ndarray, shape (4,), float64
        The box in the next frame, pixels (the input box on failure).
    shift_uv : ndarray, shape (2,)
        Displacement of the box centre, pixels (the median of the kept
        points' votes, see ``median_flow``).
    scale : float
        Median ratio of pairwise distances (next / previous).
    rotation_rad : float
        Median change of pairwise directions, positive from u towards v
        (clockwise on screen).
    median_fb_px : float
        Median forward-backward error of the kept points.
    n_points : int
        Points kept after the FB and NCC filters.
    points_prev_uv, points_next_uv : ndarray, shape (n_points, 2)
        The kept matches.
    """

    ok: bool
    reason: str
    box_xywh: NDArray[np.float64]
    shift_uv: NDArray[np.float64]
    scale: float = 1.0
    rotation_rad: float = 0.0
    median_fb_px: float = float("nan")
    n_points: int = 0
    points_prev_uv: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)))
    points_next_uv: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)))

    def __bool__(self) -> bool:
        return self.ok

    def similarity(self, rotation_rad: float | None = None) -> NDArray[np.float64]:
        """2x3 similarity mapping previous-frame pixels to next-frame pixels.

        Scale and rotation about the previous box centre, then ``shift_uv``:
        the motion model the estimate assumes (identity on failure). A given
        ``rotation_rad`` stands in for the estimated one (a tracker's own).
        """
        if not self.ok:
            return np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
        c_next = self.box_xywh[:2] + 0.5 * self.box_xywh[2:]
        c_prev = c_next - self.shift_uv
        rotation = self.rotation_rad if rotation_rad is None else float(rotation_rad)
        A = _scaled_rotation(self.scale, rotation)
        return np.column_stack([A, c_next - A @ c_prev])


def _scaled_rotation(scale: float, rotation_rad: float) -> NDArray[np.float64]:
    c, s = scale * np.cos(rotation_rad), scale * np.sin(rotation_rad)
    return np.array([[c, -s], [s, c]])


def build_frame(gray: ArrayLike, params: MedianFlowParams = MedianFlowParams()) -> FlowFrame:
    """Build the LK pyramid of a grey frame once, for every step that uses it.

    Parameters
    ----------
    gray : array_like, shape (H, W), uint8
        The frame (grey; convert colour frames before calling).
    params : MedianFlowParams
        Window and pyramid depth.

    Returns
    -------
    FlowFrame
    """
    img = np.asarray(gray)
    if img.ndim != 2 or img.dtype != np.uint8:
        raise ValueError(f"gray must be a (H, W) uint8 array, got {img.shape} {img.dtype}")
    if min(img.shape) < 2 * params.win_size_px:
        raise ValueError(f"gray is too small for the LK window: {img.shape}")
    levels = [np.ascontiguousarray(img)]
    for _ in range(params.max_level):
        if min(levels[-1].shape) // 2 < 2 * params.win_size_px:
            break  # a level smaller than two windows carries no usable flow
        levels.append(cv2.pyrDown(levels[-1]))
    return FlowFrame(tuple(levels))


def _validate_box(box_xywh: ArrayLike) -> NDArray[np.float64]:
    box = np.asarray(box_xywh, dtype=np.float64)
    if box.shape != (4,) or not np.all(np.isfinite(box)):
        raise ValueError(f"box_xywh must be 4 finite numbers (x, y, w, h), got {box_xywh!r}")
    if box[2] <= 0 or box[3] <= 0:
        raise ValueError(f"box_xywh must have a positive width and height, got {box}")
    return box


def grid_points(box_xywh: ArrayLike, n: int) -> NDArray[np.float32]:
    """``n x n`` points at the centres of a regular grid of cells over the box.

    Returns
    -------
    ndarray, shape (n * n, 2), float32
        Pixel coordinates ``(u, v)``.
    """
    return _grid(_validate_box(box_xywh), n)


@lru_cache(maxsize=8)
def _cell_centres(n: int) -> NDArray[np.float64]:
    """Fractions ``(k + 0.5) / n`` of the box side at the grid's points, shape (n * n, 2).

    Row by row, u varying fastest.
    """
    f = (np.arange(n) + 0.5) / n
    return np.column_stack([np.tile(f, n), np.repeat(f, n)])


def _grid(box: NDArray[np.float64], n: int) -> NDArray[np.float32]:
    """``grid_points`` of a validated box: row by row, u varying fastest."""
    # Each coordinate is x + f * w as a float64, then cast to float32.
    return (_cell_centres(n) * box[2:] + box[:2]).astype(np.float32)


def patch_ncc(
    img_a: NDArray[np.uint8],
    pts_a: NDArray[np.floating],
    img_b: NDArray[np.uint8],
    pts_b: NDArray[np.floating],
    patch_px: int,
) -> NDArray[np.float64]:
    """NCC of the square patches around matched points (nearest pixel centres).

    Parameters
    ----------
    img_a, img_b : ndarray, shape (H, W), uint8
    pts_a, pts_b : ndarray, shape (N, 2)
        Matched pixel coordinates in each image.
    patch_px : int
        Patch side (odd). Patches cut by the border are clamped to it.

    Returns
    -------
    ndarray, shape (N,)
        NCC in [-1, 1]; 0 where either patch is flat.
    """
    if len(pts_a) != len(pts_b):
        raise ValueError(f"pts_a and pts_b must match in length, got {len(pts_a)}, {len(pts_b)}")
    if len(pts_a) == 0:
        return np.zeros(0)
    r = patch_px // 2
    offsets = _patch_offsets(patch_px)

    def gather(img: NDArray[np.uint8], pts: NDArray[np.floating]) -> NDArray[np.uint8]:
        h, w = img.shape
        c = np.rint(pts).astype(np.intp)
        # Top-left corners of the patches, clamped inside the image; one fancy
        # index into the flat image copies all patches out, row by row.
        u0 = np.minimum(np.maximum(c[:, 0], r), w - 1 - r) - r
        v0 = np.minimum(np.maximum(c[:, 1], r), h - 1 - r) - r
        rows, cols = offsets
        return np.ravel(img)[(v0 * w + u0)[:, None] + (rows * w + cols)]  # (N, P * P)

    n = len(pts_a)
    # Both sets of patches in one float64 array of whole grey levels: the sums of
    # the values, of their squares and of the pairs' products are exact, so the
    # centred sums follow from them without a pass that removes each mean.
    p = np.empty((2 * n, patch_px * patch_px))
    p[:n] = gather(img_a, pts_a)
    p[n:] = gather(img_b, pts_b)
    area = p.shape[1]
    s = np.add.reduce(p, axis=1)
    sq = np.einsum("ij,ij->i", p, p) - s * s / area
    num = np.einsum("ij,ij->i", p[:n], p[n:]) - s[:n] * s[n:] / area
    den = np.sqrt(sq[:n] * sq[n:])
    return np.divide(num, den, out=np.zeros_like(num), where=den > 1e-9)


@lru_cache(maxsize=8)
def _patch_offsets(patch_px: int) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Row and column offsets of a ``patch_px`` square's pixels, row-major, shape (P * P,)."""
    k = np.arange(patch_px, dtype=np.intp)
    return np.repeat(k, patch_px), np.tile(k, patch_px)


@lru_cache(maxsize=128)
def _pair_indices(n: int) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """``np.triu_indices(n, 1)``, built once per point count (at most grid_points**2)."""
    i, j = np.triu_indices(n, k=1)
    return i, j


def _pairwise(
    a: NDArray[np.float64], b: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Lengths and directions of the vectors between all point pairs i < j of two matched sets.

    Returns
    -------
    lengths, directions : ndarray, shape (n * (n - 1) / 2, 2)
        Column 0 for ``a``, column 1 for ``b``.
    """
    i, j = _pair_indices(len(a))
    ab = np.concatenate((a, b), axis=1)  # rows (u_a, v_a, u_b, v_b): one gather per end
    d = np.take(ab, j, axis=0) - np.take(ab, i, axis=0)
    return np.hypot(d[:, 0::2], d[:, 1::2]), np.arctan2(d[:, 1::2], d[:, 0::2])


def _median(x: NDArray[np.float64]) -> float:
    """``np.median`` of a non-empty 1-D array without its overhead (a few dozen values).

    The mean of the two middle values for an even count, as ``np.median``
    (``0.5 * (a + b)`` is bit-identical to its ``(a + b) / 2``).
    """
    n = len(x)
    m = n // 2
    if n % 2:
        return float(np.partition(x, m)[m])
    s = np.partition(x, (m - 1, m))
    return 0.5 * (float(s[m - 1]) + float(s[m]))


def _inside_fraction(box: NDArray[np.float64], shape: tuple[int, int]) -> float:
    x, y, w, h = box.tolist()
    ix = max(0.0, min(x + w, shape[1]) - max(x, 0.0))
    iy = max(0.0, min(y + h, shape[0]) - max(y, 0.0))
    return float(ix * iy / (w * h))


def _search_margin_px(box: NDArray[np.float64], params: MedianFlowParams) -> float:
    """How far (level-0 px) a point may have moved: the margin plus the largest zoom."""
    _, _, w, h = box.tolist()
    return params.search_margin_px + 0.5 * (params.max_scale_step - 1.0) * max(w, h)


def _f32(x: float) -> float:
    """``x`` rounded to float32, as numpy's float32 arithmetic rounds each result."""
    return float(np.float32(x))


def _extent(pts: NDArray[np.float32]) -> list[float]:
    """``[u_min, v_min, u_max, v_max]`` of float32 points (exact)."""
    return pts.min(axis=0).tolist() + pts.max(axis=0).tolist()


def _crop(
    p_ext: list[float], g_ext: list[float], margin: float, shape: tuple[int, ...]
) -> tuple[int, int, int, int]:
    """LK crop ``(x0, y0, x1, y1)`` holding both extents plus ``margin``, inside ``shape``.

    In Python floats but rounded as float32 arrays would be (the crop is bit for bit
    the one computed with numpy, where the margin is cast to float32 first).
    """
    m = _f32(margin)
    x0 = max(0, int(_f32(min(p_ext[0], g_ext[0]) - m)))
    y0 = max(0, int(_f32(min(p_ext[1], g_ext[1]) - m)))
    x1 = min(shape[1], int(_f32(max(p_ext[2], g_ext[2]) + m)) + 2)
    y1 = min(shape[0], int(_f32(max(p_ext[3], g_ext[3]) + m)) + 2)
    return x0, y0, x1, y1


def _lk(
    src: FlowFrame,
    dst: FlowFrame,
    pts_uv: NDArray[np.float32],
    search_px: float,
    params: MedianFlowParams,
    finest: int = 0,
    init_uv: NDArray[np.float32] | None = None,
) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """Coarse-to-fine pyramidal LK of ``pts_uv`` from ``src`` to ``dst`` on stored levels.

    Each level runs ``maxLevel=0`` LK on a crop, seeded with the flow of the
    level above (OpenCV's own scheme, Bouguet 2000), down to level ``finest``;
    only that level decides the status, as inside OpenCV a coarse-level miss
    just skips that refinement. The coarsest level's crop holds the points
    plus ``search_px`` (scaled); each finer level's crop only the points and
    their current guesses plus a window, so a wide search costs little.
    With ``init_uv`` (initial guesses good to a few pixels at level ``finest``)
    the search starts one level above ``finest`` from those guesses instead.
    Points in and out are level-0 pixels.
    """
    win = params.win_size_px
    crit = (
        cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS,
        params.lk_iterations,
        params.lk_epsilon_px,
    )
    pts_uv = np.asarray(pts_uv, dtype=np.float32)
    # Scaling by a power of two is exact in float32, so the points' extent at a
    # level is their level-0 extent scaled: computed once, not per level.
    pts_ext = _extent(pts_uv)
    span = max(_f32(pts_ext[2] - pts_ext[0]), _f32(pts_ext[3] - pts_ext[1])) + 2 * search_px
    top = min(src.max_level, dst.max_level)
    while top > finest and span / 2**top < 2 * win:
        top -= 1  # a search region under two windows at this level carries no flow
    guess: NDArray[np.float32] | None = None
    if init_uv is not None:
        top = min(top, finest + 1)
        guess = np.asarray(init_uv, dtype=np.float32) / np.float32(2**top)
    status = np.zeros(len(pts_uv), dtype=bool)
    for level in range(top, finest - 1, -1):
        s = float(2**level)
        a = src.levels[level]
        p = pts_uv / s  # float32
        p_ext = [e / s for e in pts_ext]
        if guess is None:
            g, margin, g_ext = p, search_px / s + win, p_ext
        else:
            g, margin = guess, win + 4.0  # a finer level refines by a pixel or two
            g_ext = _extent(g)
        lx0, ly0, lx1, ly1 = _crop(p_ext, g_ext, margin, a.shape)
        off = np.array([lx0, ly0], dtype=np.float32)
        g_out, st, _ = cv2.calcOpticalFlowPyrLK(
            a[ly0:ly1, lx0:lx1],
            dst.levels[level][ly0:ly1, lx0:lx1],
            p - off,
            g - off,
            winSize=(win, win),
            maxLevel=0,
            criteria=crit,
            flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
            minEigThreshold=params.min_eig_threshold,
        )
        guess = np.asarray(g_out, dtype=np.float32)  # a new array of LK's: ours to update
        guess += off
        # A point that ran off beyond the search region is not followed further
        # (np.clip's result, without its overhead).
        reach = np.float32(search_px / s + win)
        np.maximum(guess, p - reach, out=guess)
        np.minimum(guess, p + reach, out=guess)
        if level > finest:
            guess *= np.float32(2.0)
        else:
            status = st.ravel() == 1
    assert guess is not None
    if finest:
        guess *= np.float32(2**finest)
    return guess, status


def flow_level(box_xywh: ArrayLike, params: MedianFlowParams, max_level: int) -> int:
    """The pyramid level Median Flow works at for this box (see ``max_box_px``)."""
    _, _, w, h = np.asarray(box_xywh, dtype=np.float64).tolist()
    side = max(w, h)
    level = 0
    while level < max_level and side / 2**level > params.max_box_px:
        level += 1
    return level


def median_flow(
    prev: FlowFrame,
    nxt: FlowFrame,
    box_xywh: ArrayLike,
    params: MedianFlowParams = MedianFlowParams(),
    *,
    guess_shift_uv: ArrayLike | None = None,
) -> MedianFlowResult:
    """One Median Flow step: where did the box in ``prev`` go in ``nxt``?

    Parameters
    ----------
    prev, nxt : FlowFrame
        Consecutive frames from ``build_frame`` with the same ``params``.
    box_xywh : array_like, shape (4,)
        Axis-aligned box ``(x, y, w, h)`` in ``prev``, pixels.
    params : MedianFlowParams
    guess_shift_uv : array_like, shape (2,), optional
        A prediction of the motion (a tracker's constant-velocity guess, pixels).
        The forward LK then starts there on two pyramid levels, not on the whole
        search; if that step fails, the whole search runs as without a guess.

    Returns
    -------
    MedianFlowResult
        Falsy with a ``reason`` when the step fails.
    """
    box = _validate_box(box_xywh)
    if not isinstance(prev, FlowFrame) or not isinstance(nxt, FlowFrame):
        raise ValueError("prev and nxt must be FlowFrame objects from build_frame")
    if prev.shape != nxt.shape:
        raise ValueError(f"prev and nxt differ in size: {prev.shape} vs {nxt.shape}")
    if guess_shift_uv is not None:
        guess = np.asarray(guess_shift_uv, dtype=np.float64)
        if guess.shape != (2,) or not np.all(np.isfinite(guess)):
            raise ValueError(f"guess_shift_uv must be 2 finite numbers, got {guess_shift_uv!r}")
        seeded = _median_flow(prev, nxt, box, params, guess.astype(np.float32))
        if seeded:
            return seeded
    return _median_flow(prev, nxt, box, params, None)


def _median_flow(
    prev: FlowFrame,
    nxt: FlowFrame,
    box: NDArray[np.float64],
    params: MedianFlowParams,
    guess_shift_uv: NDArray[np.float32] | None,
) -> MedianFlowResult:
    """``median_flow`` on checked arguments, its forward LK seeded when a guess is given."""

    def fail(reason: str, median_fb_px: float = np.nan, n_points: int = 0) -> MedianFlowResult:
        return MedianFlowResult(
            False, reason, box.copy(), np.zeros(2), median_fb_px=median_fb_px, n_points=n_points
        )

    if _inside_fraction(box, prev.shape) < params.min_inside_fraction:
        return fail("box outside the frame")

    p0 = _grid(box, params.grid_points)
    search = _search_margin_px(box, params)
    finest = flow_level(box, params, min(prev.max_level, nxt.max_level))
    init = None if guess_shift_uv is None else p0 + guess_shift_uv
    p1, ok = _lk(prev, nxt, p0, search, params, finest, init_uv=init)
    n_ok = int(np.count_nonzero(ok))
    if n_ok < params.min_points:
        return fail(f"too few points tracked forward ({n_ok})")
    p0, p1 = p0[ok], p1[ok]
    # Backward from the forward flow's median shift, not from each point's own start
    # (which would make the FB error vanish): two levels, not the whole search.
    d = (p1 - p0).astype(np.float64)
    back = p1 - np.asarray([_median(d[:, 0]), _median(d[:, 1])], dtype=np.float32)
    p0b, st2 = _lk(nxt, prev, p1, search, params, finest, init_uv=back)
    h, w = prev.shape
    ok = st2 & (p1[:, 0] >= 0) & (p1[:, 0] < w) & (p1[:, 1] >= 0) & (p1[:, 1] < h)
    n_ok = int(np.count_nonzero(ok))
    if n_ok < params.min_points:
        return fail(f"too few points tracked back ({n_ok})")
    a = p0[ok].astype(np.float64)
    b = p1[ok].astype(np.float64)
    d = a - p0b[ok]
    fb = np.sqrt(np.add.reduce(d * d, axis=1))  # np.linalg.norm(d, axis=1)'s arithmetic
    s = 2.0**-finest
    ncc = patch_ncc(prev.levels[finest], a * s, nxt.levels[finest], b * s, params.ncc_patch_px)
    # Kalal 2010: keep the better half by FB error and the better half by NCC.
    keep = (fb <= _median(fb)) & (ncc >= _median(ncc))
    a, b, fb, ncc = a[keep], b[keep], fb[keep], ncc[keep]
    n = len(a)
    if n < params.min_points:
        return fail(f"too few points survive the FB/NCC filter ({n})", n_points=n)
    med_fb = _median(fb)
    if med_fb > params.max_median_fb_px:
        return fail(f"median FB error {med_fb:.2f} px too large", median_fb_px=med_fb, n_points=n)
    ncc_med = _median(ncc)
    if ncc_med < params.min_median_ncc:
        return fail(f"median NCC {ncc_med:.2f} too low", median_fb_px=med_fb, n_points=n)
    lengths, directions = _pairwise(a, b)
    usable = lengths[:, 0] > 1.0  # near-coincident pairs give meaningless ratios and angles
    if not usable.any():
        return fail("points collapsed", median_fb_px=med_fb, n_points=n)
    lengths, directions = lengths[usable], directions[usable]
    scale = _median(lengths[:, 1] / lengths[:, 0])
    dtheta = (directions[:, 1] - directions[:, 0] + np.pi) % (2 * np.pi) - np.pi
    rotation = _median(dtheta)
    if not 1.0 / params.max_scale_step <= scale <= params.max_scale_step:
        return fail(f"scale step {scale:.3f} implausible", median_fb_px=med_fb, n_points=n)
    # Kalal moves the box by the median displacement, which is biased under a
    # scale or rotation change when the kept points are not centred in the box.
    # Each point instead votes for where the box centre went given the
    # estimated scale and rotation; with neither, this is Kalal's median shift.
    c = box[:2] + 0.5 * box[2:]
    A = _scaled_rotation(scale, rotation)
    votes = b - (a - c) @ A.T
    shift = np.array([_median(votes[:, 0]), _median(votes[:, 1])]) - c
    d = votes - c - shift
    residual = _median(np.sqrt(np.add.reduce(d * d, axis=1)))  # np.linalg.norm(d, axis=1)
    if residual > params.max_median_residual_px:
        return fail(f"displacements disagree ({residual:.1f} px)", median_fb_px=med_fb, n_points=n)
    nw, nh = box[2] * scale, box[3] * scale
    new_box = np.array([c[0] + shift[0] - 0.5 * nw, c[1] + shift[1] - 0.5 * nh, nw, nh])
    if min(nw, nh) < params.min_box_px:
        return fail(f"box shrank to {nw:.1f}x{nh:.1f} px", median_fb_px=med_fb, n_points=n)
    if _inside_fraction(new_box, nxt.shape) < params.min_inside_fraction:
        return fail("box left the frame", median_fb_px=med_fb, n_points=n)
    return MedianFlowResult(True, "", new_box, shift, scale, rotation, med_fb, n, a, b)
