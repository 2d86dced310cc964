"""Tracking between detections (paper section 4), with label continuity and catch-up.

The detector runs rarely (and maybe on the ground); between its answers the
tracker follows the pad frame by frame and hands the IBVS 12 ordered corners:

1. Median Flow moves the pad's box from the previous frame to this one
   (``helipad.medianflow``), its search started at the pad centre's last
   measured motion (constant velocity; the whole search if that fails).
2. Inside the box the H is extracted and its 12 corners found and labelled by
   the detector's own code (``helipad.corners.find_h_corners``). Departure from
   the paper, for the on-board budget: the H's component is still extracted on
   every frame (its area feeds the check), but when ``cornerSubPix`` started at
   the predicted corners moves none of them more than
   ``TrackParams.refine_max_move_px``, those refined corners are taken
   (``helipad.corners.refine_h_corners``) and the Shi-Tomasi search, the
   contour redraw and the labelling are skipped; otherwise the full extraction
   runs, its labels taken from the prediction when unambiguous
   (``helipad.corners.match_expected``).
3. The paper's per-frame safeguard: the area check of section 2.4 (H area over
   circle area within the profile's range, ``helipad.detect.area_check``), with
   the circle taken from the tracked box. If Median Flow reports failure or the
   check fails, the track is lost and detection takes over.
4. Label continuity: the labeller is canonical per frame, so as the drone
   yaws its order flips (the H's half-turn symmetry, the +-pi cut of the angle
   sort). The corners are relabelled to the previous frame's corners moved by
   the predicted motion (``helipad.corners.relabel_consistent``); at a fresh
   detection, to the IBVS reference when one is given.

Decisions the paper leaves open (each tested in ``tests/unit/test_track*.py``):

* The box is re-anchored on the corners every frame: centre at the mean of
  the 12 corners (the pad centre, by the H's symmetry) and side the ring's
  outer diameter at the scale the outer quadrilateral gives. Median Flow alone
  drifts (several px and a few % of scale over a few hundred frames); the
  corners do not.
* The corners are predicted with Median Flow's shift and scale and the
  rotation the corners themselves showed over the previous frame (constant
  yaw rate): Median Flow's own rotation is biased towards zero on this pad
  (the ring is rotation invariant), 1.5 deg/frame at 45 deg/s, 5 px at the
  corners seen from 1 m. A measured corner set more than
  ``TrackParams.max_corner_residual_px`` from the prediction ends the track:
  it is some other H (clutter) or a corner locked onto an occluder.
* Catch-up (docs/architecture.md §1.2): a detection names the frame it was computed
  on; the tracker keeps the last ``buffer_frames`` frames with their
  pyramids, initialises on the named one and re-tracks forward to the newest.
  On the frames in between only Median Flow runs, moving the corners by its
  similarity; the full step (corners, check, relabelling) runs on the newest
  frame, so catching up 9 frames costs one full step plus 8 Median Flow steps.
  The propagated corners carry Median Flow's rotation bias (up to 8 x 1.5 deg),
  far inside the 90 deg that relabelling tolerates, so the labels are right,
  but the residual test is skipped on that step.
* While tracking, further detections are ignored (counted): the detector only
  sees frames sent while searching, so they are older than the track.

Pure library: no clocks; time comes from the frames' ``stamp_ns``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from itertools import pairwise
from typing import Protocol

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from helipad.appearance import pad_gray
from helipad.corners import (
    CornerParams,
    HCorners,
    Labelling,
    find_h_corners,
    refine_h_corners,
    relabel_consistent,
)
from helipad.detect import area_check
from helipad.fit import fit_pad
from helipad.medianflow import FlowFrame, MedianFlowParams, build_frame, median_flow
from helipad.pad import PadSpec
from helipad.reference import rotation_between

SEARCHING = "searching"
TRACKING = "tracking"
LOST = "lost"
STATUSES = (SEARCHING, TRACKING, LOST)
#: What a track was lost by: Median Flow, the corner search (or its residual test),
#: the area check.
LOST_BY_FLOW, LOST_BY_CORNERS, LOST_BY_CHECK = "flow", "corners", "check"
LOSS_KINDS = (LOST_BY_FLOW, LOST_BY_CORNERS, LOST_BY_CHECK)

_NEXT_OF_4 = np.array([1, 2, 3, 0])


class DetectionLike(Protocol):
    """What the tracker needs of a detection (``helipad.detect.Detection`` has it)."""

    @property
    def corners_uv(self) -> NDArray[np.float64]: ...


@dataclass(frozen=True)
class TrackParams:
    """Settings of the tracking step and the tracker.

    Attributes
    ----------
    flow : MedianFlowParams
        Median Flow settings.
    corners : CornerParams
        The detector's corner-extraction settings (paper section 3: 228 px).
    buffer_frames : int
        Frames kept for catch-up: 30 is 1 s at 30 fps, so a detection up to
        1 s late can still start a track.
    keep_radius_frac : float or None
        Radius of the disc the H is looked for in, as a fraction of the box's
        half side (the outer ring radius). Default: half way between the H's
        half diagonal and the ring's inner edge, from the pad's geometry, so
        the ring (a larger bright component than the H) is masked off.
    max_corner_residual_px : float
        Largest distance allowed between a measured corner and where the flow
        moved it from the previous frame.
    fit_max_radius_px : float
        When the box's ring (inner edge) is at most this and the corners
        cannot be extracted, they are read off the fitted pad model instead
        (``helipad.fit``, as the detector does on small pads).
    refine_max_move_px : float
        The predicted corners refined by ``cornerSubPix``
        (``helipad.corners.refine_h_corners``) are taken when none moves more
        than this; else the full extraction runs (0: always). Half a pixel:
        on the rendered flights a refined corner moves less than 1 px and is as
        near the truth as the extracted one; on the real mat frames rounded
        corners let it slide 2-4 px along an edge (docs/tracking.md).
    """

    flow: MedianFlowParams = field(default_factory=MedianFlowParams)
    corners: CornerParams = field(default_factory=CornerParams)
    buffer_frames: int = 30
    keep_radius_frac: float | None = None
    max_corner_residual_px: float = 6.0
    fit_max_radius_px: float = 36.0
    refine_max_move_px: float = 0.5

    def __post_init__(self) -> None:
        if self.buffer_frames < 1:
            raise ValueError(f"buffer_frames must be >= 1, got {self.buffer_frames}")
        if self.keep_radius_frac is not None and not 0 < self.keep_radius_frac <= 1:
            raise ValueError(f"keep_radius_frac must be in (0, 1], got {self.keep_radius_frac}")
        if self.refine_max_move_px < 0:
            raise ValueError(f"refine_max_move_px must be >= 0, got {self.refine_max_move_px}")
        if self.max_corner_residual_px <= 0:
            raise ValueError(
                f"max_corner_residual_px must be positive, got {self.max_corner_residual_px}"
            )


@dataclass(frozen=True)
class TrackResult:
    """The tracker's answer for one frame; truthy while tracking.

    Attributes
    ----------
    status : str
        ``searching`` (no track: frames should go to the detector),
        ``tracking``, or ``lost`` (the track failed on this frame; the next
        frame is ``searching``).
    reason : str
        Why the track was lost, or what the tracker is waiting for.
    bbox_uv : ndarray, shape (4,), or None
        The pad's box ``(x, y, w, h)`` in pixels (the ring's outer extent).
    corners_uv : ndarray, shape (12, 2), or None
        The 12 corners in label order, pixels (None unless tracking).
    seq, stamp_ns : int
        The frame this result is for.
    detection_seq : int or None
        Frame seq of the detection that started the current track.
    area_ratio : float
        The area check's H / circle area ratio (NaN when not measured).
    lost_by : str
        With ``lost``, what lost the track (one of :data:`LOSS_KINDS`); else "".
    """

    status: str
    reason: str
    bbox_uv: NDArray[np.float64] | None
    corners_uv: NDArray[np.float64] | None
    seq: int
    stamp_ns: int
    detection_seq: int | None = None
    area_ratio: float = float("nan")
    lost_by: str = ""

    def __bool__(self) -> bool:
        return self.status == TRACKING


@dataclass(frozen=True)
class StepResult:
    """Outcome of ``track_step``; falsy on failure (``reason`` says why, ``lost_by`` which
    of :data:`LOSS_KINDS` failed)."""

    ok: bool
    reason: str
    bbox_uv: NDArray[np.float64]
    corners_uv: NDArray[np.float64] | None = None
    area_ratio: float = float("nan")
    lost_by: str = ""

    def __bool__(self) -> bool:
        return self.ok


@dataclass
class TrackerStats:
    """Counters a service reports (frames seen, how tracks started and ended)."""

    frames: int = 0
    tracked_frames: int = 0
    tracks_started: int = 0
    tracks_lost: int = 0
    lost_by_flow: int = 0
    lost_by_check: int = 0
    lost_by_corners: int = 0
    detections_used: int = 0
    detections_stale: int = 0
    detections_unknown_frame: int = 0
    detections_while_tracking: int = 0
    catchup_frames: int = 0


def _as_corners(corners: ArrayLike, name: str) -> NDArray[np.float64]:
    arr = np.asarray(corners, dtype=np.float64)
    if arr.shape != (12, 2) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be a finite (12, 2) array, got shape {arr.shape}")
    return arr


def box_from_corners(corners_uv: ArrayLike, pad: PadSpec) -> NDArray[np.float64]:
    """The pad's box (the ring's outer extent) from its 12 labelled corners.

    Centre: the mean of the corners (the pad centre, by the H's half-turn
    symmetry). Half side: the ring's outer radius at the image scale of the
    outer quadrilateral (labels 0-3), whose metric area is ``h_width * h_height``.

    Parameters
    ----------
    corners_uv : array_like, shape (12, 2)
    pad : PadSpec

    Returns
    -------
    ndarray, shape (4,)
        ``(x, y, w, h)`` pixels.
    """
    c = _as_corners(corners_uv, "corners_uv")
    q = c[:4]
    q_next = q[_NEXT_OF_4]  # np.roll(q, -1, axis=0)
    area_px = 0.5 * abs(float(np.dot(q[:, 0], q_next[:, 1]) - np.dot(q[:, 1], q_next[:, 0])))
    px_per_m = np.sqrt(area_px / (pad.h_width_m * pad.h_height_m))
    r = pad.ring_outer_radius_m * px_per_m
    u, v = _mean_uv(c).tolist()
    return np.array([u - r, v - r, 2 * r, 2 * r])


def _keep_frac(pad: PadSpec, params: TrackParams) -> float:
    if params.keep_radius_frac is not None:
        return params.keep_radius_frac
    half_diag = 0.5 * float(np.hypot(pad.h_width_m, pad.h_height_m))
    return 0.5 * (half_diag + pad.ring_inner_radius_m) / pad.ring_outer_radius_m


def corners_in_box(
    gray: NDArray[np.uint8],
    box_xywh: ArrayLike,
    pad: PadSpec,
    params: TrackParams,
    *,
    expected_uv: ArrayLike | None = None,
) -> HCorners:
    """Extract and label the 12 corners of the H inside the pad's box (paper section 3).

    The patch is the box clipped to the image (its true offset is kept); the H
    is looked for inside a disc within the ring so the ring itself cannot be
    taken for the H. With ``expected_uv`` (the predicted corners) the labels are
    taken from it when that is unambiguous within ``params.max_corner_residual_px``
    (``helipad.corners.match_expected``: the labels the residual test would accept).
    """
    x, y, w, h = np.asarray(box_xywh, dtype=np.float64).tolist()
    H, W = gray.shape
    x0, y0 = max(0, math.floor(x)), max(0, math.floor(y))
    x1, y1 = min(W, math.ceil(x + w)), min(H, math.ceil(y + h))
    if x1 - x0 < 8 or y1 - y0 < 8:
        return HCorners.failed("box too small or outside the image")
    patch = gray[y0:y1, x0:x1]
    cu, cv = x + 0.5 * w, y + 0.5 * h
    keep = np.zeros(patch.shape, np.uint8)
    radius = _keep_frac(pad, params) * 0.25 * (w + h)
    cv2.circle(keep, (round(cu - x0), round(cv - y0)), max(1, round(radius)), 255, -1)
    if expected_uv is not None and params.refine_max_move_px > 0:
        # The ring's outer diameter spans the box: the stroke's width at that scale.
        stroke_px = pad.h_stroke_m * 0.25 * (w + h) / pad.ring_outer_radius_m
        refined = refine_h_corners(
            patch,
            expected_uv,
            stroke_px,
            params.corners,
            origin_uv=(x0, y0),
            keep=keep,
            max_px=params.refine_max_move_px,
        )
        if refined:
            return refined
    found = find_h_corners(
        patch,
        params.corners,
        origin_uv=(x0, y0),
        center_uv=(cu, cv),
        keep=keep,
        expected_uv=expected_uv,
        max_expected_px=params.max_corner_residual_px,
    )
    r_in = 0.25 * (w + h) * pad.ring_inner_radius_m / pad.ring_outer_radius_m
    if found or r_in > params.fit_max_radius_px:
        return found
    # A small pad: the H's corners are read off the fitted pad model.
    fit = fit_pad(gray, (cu, cv), r_in, pad)
    if not fit:
        return HCorners.failed(f"{found.reason}; fit: {fit.reason}", found.area_px)
    area_px = fit.checks["area_ratio"] * math.pi * fit.inner_radius_px**2  # the paint measured
    lo, hi = fit.corners_uv.min(axis=0), fit.corners_uv.max(axis=0)
    bbox = (float(lo[0]), float(lo[1]), float(hi[0] - lo[0]), float(hi[1] - lo[1]))
    stroke_px = pad.h_stroke_m * fit.inner_radius_px / pad.ring_inner_radius_m
    return HCorners(
        fit.corners_uv,
        Labelling(fit.corners_uv, fit.half_turn),
        area_px,
        fit.center_uv,
        bbox,
        stroke_px,
    )


def _mean_uv(points_uv: NDArray[np.float64]) -> NDArray[np.float64]:
    """``points_uv.mean(axis=0)`` (the same arithmetic) without its overhead."""
    return np.add.reduce(points_uv, axis=0) / len(points_uv)


def _predict(
    corners_uv: NDArray[np.float64], similarity: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Points moved by a 2x3 affine map."""
    return corners_uv @ similarity[:, :2].T + similarity[:, 2]


def track_step(
    prev: FlowFrame,
    nxt: FlowFrame,
    box_xywh: ArrayLike,
    prev_corners_uv: ArrayLike,
    pad: PadSpec,
    params: TrackParams = TrackParams(),
    *,
    rotation_rad: float | None = None,
    check_residual: bool = True,
    shift_uv: ArrayLike | None = None,
) -> StepResult:
    """One tracking step (paper section 4): Median Flow, corners, area check, labels.

    Parameters
    ----------
    prev, nxt : FlowFrame
        The previous and the current frame.
    box_xywh : array_like, shape (4,)
        The pad's box in ``prev``, pixels.
    prev_corners_uv : array_like, shape (12, 2)
        The labelled corners in ``prev``; the labels of the result follow them.
    pad : PadSpec
        The pad profile (geometry and the area check's range).
    params : TrackParams
    rotation_rad : float, optional
        In-plane rotation from ``prev`` to ``nxt`` to predict the corners with
        (u towards v positive). Default: Median Flow's estimate, which is
        biased towards zero on this pad: the ring is rotation invariant, and
        LK sees no motion along it. The tracker passes the rotation it last
        measured from the corners (a constant yaw-rate model) instead.
    check_residual : bool
        Refuse corners farther than ``params.max_corner_residual_px`` from the
        prediction (off after a catch-up, whose prediction is coarse).
    shift_uv : array_like, shape (2,), optional
        The pad's expected motion from ``prev`` to ``nxt`` (pixels): Median
        Flow's forward search starts there (``median_flow``'s ``guess_shift_uv``).

    Returns
    -------
    StepResult
        Falsy with a reason (``median flow: ...``, ``corners: ...``,
        ``area check: ...``) when the track is lost on ``nxt``.
    """
    prev_c = _as_corners(prev_corners_uv, "prev_corners_uv")
    flow = median_flow(prev, nxt, box_xywh, params.flow, guess_shift_uv=shift_uv)
    if not flow:
        return StepResult(False, f"median flow: {flow.reason}", flow.box_xywh, lost_by=LOST_BY_FLOW)
    box = flow.box_xywh
    predicted = _predict(prev_c, flow.similarity(rotation_rad))
    found = corners_in_box(
        nxt.gray, box, pad, params, expected_uv=predicted if check_residual else None
    )
    if not found:
        return StepResult(False, f"corners: {found.reason}", box, lost_by=LOST_BY_CORNERS)
    # The circle is the tracked box's: a box that drifted off the pad or
    # changed scale wrongly fails here (the paper's reason for the check).
    inner_radius_px = 0.25 * (box[2] + box[3]) * pad.ring_inner_radius_m / pad.ring_outer_radius_m
    check = area_check(found.area_px, pad, inner_radius_px=inner_radius_px)
    if not check:
        return StepResult(
            False,
            f"area check: ratio {check.ratio:.3f} outside "
            f"{pad.area_ratio_min}-{pad.area_ratio_max}",
            box,
            area_ratio=check.ratio,
            lost_by=LOST_BY_CHECK,
        )
    corners = relabel_consistent(found.corners_uv, predicted)
    d = corners - predicted
    residual = math.sqrt(float(np.add.reduce(d * d, axis=1).max()))  # largest norm
    if check_residual and residual > params.max_corner_residual_px:
        return StepResult(
            False,
            f"corners: {residual:.1f} px from the flow prediction",
            box,
            area_ratio=check.ratio,
            lost_by=LOST_BY_CORNERS,
        )
    return StepResult(True, "", box_from_corners(corners, pad), corners, check.ratio)


@dataclass(frozen=True)
class _Buffered:
    seq: int
    stamp_ns: int
    frame: FlowFrame


class Tracker:
    """Frame-by-frame tracking with a ring buffer for late detections.

    Feed every camera frame to ``on_frame`` and every detection to
    ``on_detection``; both return the ``TrackResult`` to publish (for
    ``on_detection``, the result on the newest buffered frame, or None when
    the detection was ignored).

    Parameters
    ----------
    pad : PadSpec
        The pad profile being tracked.
    params : TrackParams
    reference_uv : array_like, shape (12, 2), optional
        The IBVS reference features in pixels; a fresh track's labels are made
        consistent with it (of the H's two symmetric labellings, the one
        nearer the reference).
    """

    def __init__(
        self,
        pad: PadSpec,
        params: TrackParams = TrackParams(),
        *,
        reference_uv: ArrayLike | None = None,
    ) -> None:
        if not isinstance(pad, PadSpec):
            raise ValueError(f"pad must be a PadSpec, got {type(pad).__name__}")
        self.pad = pad
        self.params = params
        self.reference_uv = (
            None if reference_uv is None else _as_corners(reference_uv, "reference_uv")
        )
        self.stats = TrackerStats()
        self._buffer: deque[_Buffered] = deque(maxlen=params.buffer_frames)
        self._status = SEARCHING
        self._reason = "waiting for a detection"
        self._lost_by = ""
        self._box: NDArray[np.float64] | None = None
        self._corners: NDArray[np.float64] | None = None
        self._detection_seq: int | None = None
        self._area_ratio = float("nan")
        self._rate_rad = 0.0  # last measured in-plane rotation per frame
        #: Last measured motion of the pad centre per frame (None: not measured yet).
        self._velocity_uv: NDArray[np.float64] | None = None

    @property
    def status(self) -> str:
        """Current state: ``searching``, ``tracking`` or ``lost``."""
        return self._status

    @property
    def buffered_seqs(self) -> list[int]:
        """Seqs of the frames held for catch-up, oldest first."""
        return [b.seq for b in self._buffer]

    def reset(self, reason: str = "reset") -> None:
        """Drop the track and the buffer."""
        self._buffer.clear()
        self._drop_track(reason, SEARCHING)

    def on_frame(self, seq: int, stamp_ns: int, image: NDArray[np.uint8]) -> TrackResult:
        """Track into a new camera frame.

        Parameters
        ----------
        seq : int
            Frame number; must increase (a smaller one means the stream
            restarted: the buffer and track are dropped).
        stamp_ns : int
            Capture time of the frame.
        image : ndarray, (H, W) uint8 grey or (H, W, 3) uint8 BGR

        Returns
        -------
        TrackResult
        """
        gray = pad_gray(image, self.pad)  # checked there, H and ring bright
        seq, stamp_ns = int(seq), int(stamp_ns)
        if self._buffer and (
            seq <= self._buffer[-1].seq or gray.shape != self._buffer[-1].frame.shape
        ):
            self.reset("frame stream restarted")
        frame = build_frame(gray, self.params.flow)
        prev = self._buffer[-1] if self._buffer else None
        self._buffer.append(_Buffered(seq, stamp_ns, frame))
        self.stats.frames += 1
        if self._status == LOST:
            self._drop_track(f"searching after loss ({self._reason})", SEARCHING)
        if self._status == TRACKING and prev is not None:
            self._advance(prev.frame, frame)
        return self._result(seq, stamp_ns)

    def on_detection(self, detection: DetectionLike, frame_seq: int) -> TrackResult | None:
        """Start a track from a detection computed on buffered frame ``frame_seq``.

        The detection's corners initialise the track on that frame, which is
        then re-tracked forward to the newest buffered frame (catch-up).

        Parameters
        ----------
        detection : Detection-like
            Has ``corners_uv`` (12, 2) in label order, pixels of frame
            ``frame_seq``.
        frame_seq : int
            The frame the detection was computed on.

        Returns
        -------
        TrackResult or None
            The result on the newest frame, or None when the detection was
            ignored: its frame is no longer (or not yet) buffered, or a track
            is already running (see ``stats``).
        """
        raw = getattr(detection, "corners_uv", None)
        if raw is None:
            raise ValueError("detection must have corners_uv (12, 2)")
        corners = _as_corners(raw, "detection.corners_uv")
        frame_seq = int(frame_seq)
        if self._status == TRACKING:
            self.stats.detections_while_tracking += 1
            return None
        seqs = self.buffered_seqs
        if not seqs or frame_seq < seqs[0]:
            self.stats.detections_stale += 1
            return None
        if frame_seq not in seqs:
            self.stats.detections_unknown_frame += 1
            return None
        if self.reference_uv is not None:
            corners = relabel_consistent(corners, self.reference_uv)
        self.stats.detections_used += 1
        self.stats.tracks_started += 1
        start = seqs.index(frame_seq)
        self._status, self._reason, self._lost_by = TRACKING, "", ""
        self._detection_seq = frame_seq
        self._corners = corners
        self._box = box_from_corners(corners, self.pad)
        self._rate_rad, self._velocity_uv = 0.0, None
        buffered = list(self._buffer)
        self._catch_up(buffered[start:])
        newest = buffered[-1]
        return self._result(newest.seq, newest.stamp_ns)

    # -- internals ---------------------------------------------------------------

    def _catch_up(self, frames: list[_Buffered]) -> None:
        """Median Flow through the frames in between, the full step on the newest."""
        assert self._box is not None and self._corners is not None
        start_corners = self._corners
        for prev, nxt in pairwise(frames[:-1]):
            flow = median_flow(prev.frame, nxt.frame, self._box, self.params.flow)
            self.stats.catchup_frames += 1
            if not flow:
                self._lose(f"median flow: {flow.reason}", LOST_BY_FLOW)
                return
            self._box = flow.box_xywh
            self._corners = _predict(self._corners, flow.similarity())
        if len(frames) >= 2:
            self.stats.catchup_frames += 1
            # The propagated corners are only good to the flow's rotation bias:
            # enough to pick the labelling (within 90 deg), not for the residual test.
            self._advance(frames[-2].frame, frames[-1].frame, catching_up=True)
            if self._status == TRACKING and self._corners is not None:
                self._rate_rad = rotation_between(start_corners, self._corners) / (len(frames) - 1)

    def _advance(self, prev: FlowFrame, nxt: FlowFrame, *, catching_up: bool = False) -> None:
        assert self._box is not None and self._corners is not None
        step = track_step(
            prev,
            nxt,
            self._box,
            self._corners,
            self.pad,
            self.params,
            rotation_rad=None if catching_up else self._rate_rad,
            check_residual=not catching_up,
            shift_uv=None if catching_up else self._velocity_uv,
        )
        if not step:
            self._lose(step.reason, step.lost_by)
            return
        assert step.corners_uv is not None
        if not catching_up:
            self._rate_rad = rotation_between(self._corners, step.corners_uv)
        self._velocity_uv = _mean_uv(step.corners_uv) - _mean_uv(self._corners)
        self._box, self._corners = step.bbox_uv, step.corners_uv
        self._area_ratio = step.area_ratio

    def _lose(self, reason: str, lost_by: str) -> None:
        if lost_by not in LOSS_KINDS:
            raise ValueError(f"lost_by: must be one of {LOSS_KINDS}, got {lost_by!r}")
        self.stats.tracks_lost += 1
        if lost_by == LOST_BY_FLOW:
            self.stats.lost_by_flow += 1
        elif lost_by == LOST_BY_CHECK:
            self.stats.lost_by_check += 1
        else:
            self.stats.lost_by_corners += 1
        self._status, self._reason, self._lost_by = LOST, reason, lost_by
        self._corners, self._area_ratio = None, float("nan")  # the box stays: where it was lost

    def _drop_track(self, reason: str, status: str) -> None:
        self._status, self._reason, self._lost_by = status, reason, ""
        self._box, self._corners, self._detection_seq = None, None, None
        self._rate_rad = 0.0
        self._velocity_uv = None
        self._area_ratio = float("nan")

    def _result(self, seq: int, stamp_ns: int) -> TrackResult:
        tracking = self._status == TRACKING
        if tracking:
            self.stats.tracked_frames += 1
        return TrackResult(
            self._status,
            self._reason,
            None if self._box is None else self._box.copy(),
            None if not tracking or self._corners is None else self._corners.copy(),
            seq,
            stamp_ns,
            self._detection_seq,
            self._area_ratio,
            self._lost_by if self._status == LOST else "",
        )
