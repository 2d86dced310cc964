"""Tracking over rendered flights (856x480, 30 fps, Bebop 2 camera, ``paper`` pad).

The detector runs on every frame while the tracker is searching, as the
detector service does on ``camera/search``; the tracker does the rest.
"""

from __future__ import annotations

import numpy as np
import pytest

from helipad.camera import BEBOP2
from helipad.corners import half_turn_relabel, label_corners
from helipad.detect import detect
from helipad.geometry import PadPose, project_pad_points
from helipad.pad import PAPER
from helipad.track import LOST, SEARCHING, TRACKING, Tracker, TrackResult
from services.bench.track import FlightFrame, flight_poses, render_flight


def fly(frames: list[FlightFrame], tracker: Tracker) -> list[TrackResult]:
    """Feed frames in order; while searching, detect on the frame and hand it over."""
    out = []
    for f in frames:
        res = tracker.on_frame(f.seq, f.stamp_ns, f.image)
        if res.status == SEARCHING:
            det = detect(f.image, PAPER)
            if det:
                res = tracker.on_detection(det, f.seq) or res
        out.append(res)
    return out


def labelled_errors(results, frames):
    """Corner errors under the labelling fixed at the first tracked frame.

    Returns the per-frame max error (NaN where not tracking) and whether any
    tracked frame fitted the other (half-turn) labelling better: a label jump.
    """
    perm = None
    errs, jumped = [], False
    for res, f in zip(results, frames, strict=True):
        if res.status != TRACKING:
            errs.append(np.nan)
            continue
        e_id = np.linalg.norm(res.corners_uv - f.corners_uv, axis=1)
        e_ht = np.linalg.norm(res.corners_uv - half_turn_relabel(f.corners_uv), axis=1)
        if perm is None:
            perm = "id" if e_id.max() < e_ht.max() else "ht"
        mine, other = (e_id, e_ht) if perm == "id" else (e_ht, e_id)
        jumped |= bool(other.max() < mine.max())
        errs.append(mine)
    return errs, jumped


@pytest.mark.parametrize(
    ("flight", "seed"), [("descent", 1), ("sweep", 2), ("low", 3), ("fast", 6)]
)
def test_flight_is_tracked_accurately_without_label_jumps(flight, seed):
    frames = list(render_flight(flight, seed))
    assert all(f.fully_visible for f in frames)
    tracker = Tracker(PAPER)
    results = fly(frames, tracker)
    first = next(i for i, r in enumerate(results) if r.status == TRACKING)
    assert first <= 2, "the detector should find the pad in clean view at once"
    tracked = np.mean([r.status == TRACKING for r in results[first:]])
    errs, jumped = labelled_errors(results, frames)
    corner_err = np.concatenate([e for e in errs if not np.isscalar(e)])
    p95 = float(np.percentile(corner_err, 95))
    print(
        f"{flight}: tracked {tracked:.4f} of {len(frames) - first} frames, corner error "
        f"p50 {np.median(corner_err):.2f} p95 {p95:.2f} max {corner_err.max():.2f} px, "
        f"{tracker.stats}"
    )
    assert tracked >= 0.995
    assert p95 <= 2.0
    assert not jumped


def test_canonical_labels_would_jump_during_the_descent_yaw():
    # What the tracker's continuity guards against: the labeller's per-frame
    # canonical order flips as the drone turns through a full circle.
    flips, prev = 0, None
    for pose in flight_poses("descent")[::3]:
        truth = project_pad_points(BEBOP2, pose, PadPose(), PAPER.corners_m())
        center = project_pad_points(BEBOP2, pose, PadPose(), np.zeros((1, 2)))[0]
        lab = label_corners(truth, center)
        assert lab
        same = np.allclose(lab.corners, truth)
        assert same or np.allclose(lab.corners, half_turn_relabel(truth))
        flips += prev is not None and same != prev
        prev = same
    assert flips >= 1


def test_loss_is_reported_within_three_frames_when_the_pad_leaves_the_view():
    frames = list(render_flight("leave", 3))
    tracker = Tracker(PAPER)
    results = fly(frames[:45], tracker)
    hidden = next(i for i, f in enumerate(frames) if f.corners_hidden())
    lost = next(i for i, r in enumerate(results) if r.status == LOST)
    print(f"first corner out of view at frame {hidden}, lost at {lost}: {results[lost].reason}")
    assert results[0].status == TRACKING
    assert lost <= hidden + 3
    errs, jumped = labelled_errors(results[:lost], frames[:lost])
    assert all(np.max(e) < 2.0 for e in errs if not np.isscalar(e))
    assert not jumped
    # Nothing is tracked once the H is out of view.
    assert all(r.status != TRACKING for r in results[hidden + 3 :])


def test_loss_when_covered_and_reacquired_after_the_next_detection():
    frames = list(render_flight("sweep", 5, occluder=(30, 4, 50)))[:75]
    tracker = Tracker(PAPER)
    results = fly(frames, tracker)
    hidden = next(i for i, f in enumerate(frames) if f.corners_hidden())
    lost = next(i for i, r in enumerate(results) if r.status == LOST)
    back = next(i for i, r in enumerate(results) if i > lost and r.status == TRACKING)
    print(f"covered at {hidden}, lost at {lost} ({results[lost].reason}), re-acquired at {back}")
    assert results[hidden - 1].status == TRACKING
    assert hidden <= lost <= hidden + 3
    assert all(r.status != TRACKING for r in results[lost:51])
    assert back <= 52  # the first clear frame is 51: detected there, tracked from there
    assert results[back].detection_seq == frames[back].seq
    errs, _ = labelled_errors(results[back:], frames[back:])
    assert all(np.max(e) < 2.0 for e in errs if not np.isscalar(e))
    assert np.mean([r.status == TRACKING for r in results[back:]]) == 1.0
    assert tracker.stats.tracks_started == 2 and tracker.stats.tracks_lost == 1
