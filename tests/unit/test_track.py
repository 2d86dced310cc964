"""The tracker's states, catch-up, label continuity and input checks, on short renders."""

from __future__ import annotations

import numpy as np
import pytest

from helipad.corners import half_turn_relabel
from helipad.detect import detect
from helipad.medianflow import build_frame
from helipad.pad import PAPER
from helipad.track import (
    LOSS_KINDS,
    LOST,
    LOST_BY_CHECK,
    LOST_BY_CORNERS,
    LOST_BY_FLOW,
    SEARCHING,
    TRACKING,
    Tracker,
    TrackParams,
    TrackResult,
    box_from_corners,
    track_step,
)
from services.bench.track import render_flight


@pytest.fixture(scope="module")
def sweep():
    """The first 40 frames of the 2.5 m sweep (up to 1 m/s, yawing 45 deg/s)."""
    frames = []
    for f in render_flight("sweep", seed=4):
        frames.append(f)
        if len(frames) == 40:
            break
    return frames


def corner_error_px(corners: np.ndarray | None, truth: np.ndarray) -> float:
    """Largest corner error under the better of the H's two symmetric labellings."""
    assert corners is not None
    return min(
        float(np.max(np.linalg.norm(corners - truth, axis=1))),
        float(np.max(np.linalg.norm(corners - half_turn_relabel(truth), axis=1))),
    )


class Truth:
    """A perfect detection: the renderer's corners."""

    def __init__(self, corners_uv):
        self.corners_uv = np.asarray(corners_uv, dtype=np.float64)


def test_searches_until_a_detection_then_tracks(sweep):
    tracker = Tracker(PAPER)
    res = tracker.on_frame(sweep[0].seq, sweep[0].stamp_ns, sweep[0].image)
    assert res.status == SEARCHING and not res
    assert res.corners_uv is None and res.reason
    det = detect(sweep[0].image, PAPER)
    assert det
    started = tracker.on_detection(det, sweep[0].seq)
    assert started and started.status == TRACKING
    assert started.detection_seq == sweep[0].seq
    for f in sweep[1:10]:
        res = tracker.on_frame(f.seq, f.stamp_ns, f.image)
        assert res.status == TRACKING, res.reason
        assert res.seq == f.seq and res.stamp_ns == f.stamp_ns
        assert res.detection_seq == sweep[0].seq
        assert corner_error_px(res.corners_uv, f.corners_uv) < 2.0
        assert 0.2 <= res.area_ratio <= 0.4


def test_box_is_the_ring_outer_extent_from_the_corners(sweep):
    f = sweep[5]
    box = box_from_corners(f.corners_uv, PAPER)
    np.testing.assert_allclose(box[:2] + box[2:] / 2, f.center_uv, atol=0.5)
    assert box[2] / 2 == pytest.approx(f.radius_px, rel=0.02)


def test_catch_up_from_a_detection_nine_frames_late(sweep):
    tracker = Tracker(PAPER)
    late = 9  # 300 ms at 30 fps
    for f in sweep[: 11 + late]:
        assert tracker.on_frame(f.seq, f.stamp_ns, f.image).status == SEARCHING
    det = detect(sweep[10].image, PAPER)
    assert det
    res = tracker.on_detection(det, sweep[10].seq)  # its cost is measured by bench track
    newest = sweep[10 + late]
    assert res is not None and res.status == TRACKING, res
    assert res.seq == newest.seq and res.stamp_ns == newest.stamp_ns
    assert res.detection_seq == sweep[10].seq
    assert corner_error_px(res.corners_uv, newest.corners_uv) < 2.0
    # ...and tracking simply continues from there.
    nxt = sweep[11 + late]
    res = tracker.on_frame(nxt.seq, nxt.stamp_ns, nxt.image)
    assert res.status == TRACKING
    assert corner_error_px(res.corners_uv, nxt.corners_uv) < 2.0
    assert tracker.stats.catchup_frames == late


def test_detection_older_than_the_buffer_is_ignored_and_counted(sweep):
    tracker = Tracker(PAPER, TrackParams(buffer_frames=5))
    for f in sweep[:12]:
        tracker.on_frame(f.seq, f.stamp_ns, f.image)
    assert tracker.buffered_seqs == [f.seq for f in sweep[7:12]]
    assert tracker.on_detection(Truth(sweep[3].corners_uv), sweep[3].seq) is None
    assert tracker.stats.detections_stale == 1
    assert tracker.status == SEARCHING
    # A frame the tracker never saw is not a stale one, but is ignored too.
    assert tracker.on_detection(Truth(sweep[3].corners_uv), 999) is None
    assert tracker.stats.detections_unknown_frame == 1
    # The oldest buffered frame still works.
    res = tracker.on_detection(Truth(sweep[7].corners_uv), sweep[7].seq)
    assert res and res.seq == sweep[11].seq


def test_detections_while_tracking_are_ignored_and_counted(sweep):
    tracker = Tracker(PAPER)
    tracker.on_frame(sweep[0].seq, sweep[0].stamp_ns, sweep[0].image)
    assert tracker.on_detection(Truth(sweep[0].corners_uv), sweep[0].seq)
    tracker.on_frame(sweep[1].seq, sweep[1].stamp_ns, sweep[1].image)
    assert tracker.on_detection(Truth(sweep[1].corners_uv), sweep[1].seq) is None
    assert tracker.stats.detections_while_tracking == 1
    assert tracker.status == TRACKING


def test_lost_for_one_frame_then_searching_with_the_reason(sweep):
    tracker = Tracker(PAPER)
    tracker.on_frame(sweep[0].seq, sweep[0].stamp_ns, sweep[0].image)
    assert tracker.on_detection(Truth(sweep[0].corners_uv), sweep[0].seq)
    blank = np.full_like(sweep[1].image, 90)
    res = tracker.on_frame(sweep[1].seq, sweep[1].stamp_ns, blank)
    assert res.status == LOST and not res
    assert res.reason.startswith("median flow") and res.lost_by == LOST_BY_FLOW
    assert res.corners_uv is None and res.bbox_uv is not None
    res = tracker.on_frame(sweep[2].seq, sweep[2].stamp_ns, sweep[2].image)
    assert res.status == SEARCHING and "after loss" in res.reason and res.lost_by == ""
    assert res.bbox_uv is None
    assert tracker.stats.tracks_lost == 1 and tracker.stats.lost_by_flow == 1


def test_a_wrong_initial_box_is_handed_back_by_the_checks(sweep):
    tracker = Tracker(PAPER)
    tracker.on_frame(sweep[0].seq, sweep[0].stamp_ns, sweep[0].image)
    # A "detection" 60 px off the pad: ground texture, no H in the box.
    wrong = Truth(sweep[0].corners_uv + np.array([0.0, -90.0]))
    res = tracker.on_detection(wrong, sweep[0].seq)
    assert res is not None
    res = tracker.on_frame(sweep[1].seq, sweep[1].stamp_ns, sweep[1].image)
    assert res.status == LOST
    assert res.lost_by in LOSS_KINDS
    counts = (
        tracker.stats.lost_by_flow,
        tracker.stats.lost_by_corners,
        tracker.stats.lost_by_check,
    )
    assert counts[LOSS_KINDS.index(res.lost_by)] == 1 and sum(counts) == 1


def test_labels_follow_the_reference_at_a_fresh_detection(sweep):
    f0, f1 = sweep[0], sweep[1]
    for reference in (f0.corners_uv, half_turn_relabel(f0.corners_uv)):
        tracker = Tracker(PAPER, reference_uv=reference + np.array([15.0, -10.0]))
        tracker.on_frame(f0.seq, f0.stamp_ns, f0.image)
        # The detection comes in the other labelling; the reference decides.
        res = tracker.on_detection(Truth(half_turn_relabel(reference)), f0.seq)
        assert res and res.corners_uv is not None
        np.testing.assert_allclose(res.corners_uv, reference)
        res = tracker.on_frame(f1.seq, f1.stamp_ns, f1.image)
        expected = f1.corners_uv if reference is f0.corners_uv else half_turn_relabel(f1.corners_uv)
        assert res.corners_uv is not None
        assert np.max(np.linalg.norm(res.corners_uv - expected, axis=1)) < 2.0


def test_labels_stay_with_the_previous_frame_not_the_canonical_order(sweep):
    # Start from the half turn of the canonical labels: each step must keep it.
    tracker = Tracker(PAPER)
    f0 = sweep[0]
    tracker.on_frame(f0.seq, f0.stamp_ns, f0.image)
    tracker.on_detection(Truth(half_turn_relabel(f0.corners_uv)), f0.seq)
    for f in sweep[1:8]:
        res = tracker.on_frame(f.seq, f.stamp_ns, f.image)
        assert res and res.corners_uv is not None, res.reason
        err = np.linalg.norm(res.corners_uv - half_turn_relabel(f.corners_uv), axis=1)
        assert err.max() < 2.0


def test_track_step_reports_each_failure_kind(sweep):
    params = TrackParams()
    f0, f1 = build_frame(sweep[0].image), build_frame(sweep[1].image)
    box = box_from_corners(sweep[0].corners_uv, PAPER)
    ok = track_step(f0, f1, box, sweep[0].corners_uv, PAPER, params)
    assert ok and ok.corners_uv is not None and ok.lost_by == ""
    # Nothing to follow: Median Flow fails.
    blank = build_frame(np.full_like(sweep[1].image, 90))
    lost = track_step(f0, blank, box, sweep[0].corners_uv, PAPER, params)
    assert not lost and lost.lost_by == LOST_BY_FLOW and lost.reason.startswith("median flow")
    # Labels far from the flow prediction (a different H): refused.
    shifted = sweep[0].corners_uv + np.array([8.0, 0.0])
    bad = track_step(f0, f1, box, shifted, PAPER, params)
    assert not bad and bad.reason.startswith("corners") and bad.lost_by == LOST_BY_CORNERS
    # The area check, with a pad profile whose range the paper pad is outside.
    from dataclasses import replace

    strict = replace(PAPER, area_ratio_min=0.5, area_ratio_max=0.6)
    res = track_step(f0, f1, box, sweep[0].corners_uv, strict, params)
    assert not res and res.reason.startswith("area check") and res.lost_by == LOST_BY_CHECK
    assert res.area_ratio == pytest.approx(ok.area_ratio)


def test_frame_stream_restart_drops_the_track(sweep):
    tracker = Tracker(PAPER)
    for f in sweep[:3]:
        tracker.on_frame(f.seq + 100, f.stamp_ns, f.image)
    tracker.on_detection(Truth(sweep[2].corners_uv), sweep[2].seq + 100)
    assert tracker.status == TRACKING
    res = tracker.on_frame(0, 0, sweep[3].image)
    assert res.status == SEARCHING and "restarted" in res.reason
    assert tracker.buffered_seqs == [0]


def test_colour_frames_are_accepted(sweep):
    import cv2

    tracker = Tracker(PAPER)
    bgr = cv2.cvtColor(sweep[0].image, cv2.COLOR_GRAY2BGR)
    tracker.on_frame(0, 0, bgr)
    assert tracker.on_detection(Truth(sweep[0].corners_uv), 0)
    res = tracker.on_frame(1, 1, cv2.cvtColor(sweep[1].image, cv2.COLOR_GRAY2BGR))
    assert res.status == TRACKING


@pytest.mark.parametrize(
    "image",
    [np.zeros((480, 856), np.float32), np.zeros((480, 856, 4), np.uint8), np.zeros(10, np.uint8)],
)
def test_bad_frames_raise_value_error(image):
    with pytest.raises(ValueError, match="image"):
        Tracker(PAPER).on_frame(0, 0, image)


def test_bad_detection_and_reference_raise_value_error(sweep):
    tracker = Tracker(PAPER)
    tracker.on_frame(0, 0, sweep[0].image)
    with pytest.raises(ValueError, match="corners_uv"):
        tracker.on_detection(Truth(np.zeros((11, 2))), 0)
    with pytest.raises(ValueError, match="corners_uv"):
        tracker.on_detection(Truth(np.full((12, 2), np.nan)), 0)
    with pytest.raises(ValueError, match="corners_uv"):
        tracker.on_detection(object(), 0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="reference_uv"):
        Tracker(PAPER, reference_uv=np.zeros((4, 2)))
    with pytest.raises(ValueError, match="pad"):
        Tracker("paper")  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "kwargs",
    [
        {"buffer_frames": 0},
        {"keep_radius_frac": 0.0},
        {"keep_radius_frac": 1.5},
        {"max_corner_residual_px": 0.0},
    ],
)
def test_invalid_track_params_are_rejected(kwargs):
    with pytest.raises(ValueError):
        TrackParams(**kwargs)


def test_track_result_is_truthy_only_while_tracking():
    for status, truth in ((TRACKING, True), (LOST, False), (SEARCHING, False)):
        assert bool(TrackResult(status, "", None, None, 0, 0)) is truth
