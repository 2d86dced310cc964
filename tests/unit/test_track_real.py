"""Detector + tracker over the real mat frames of the heliport-landing data set, in order."""

from __future__ import annotations

import pytest

from services.bench.track import track_real_frames
from tests.datasets import HELIPORT_LANDING

DATASET = HELIPORT_LANDING


@pytest.mark.skipif(not (DATASET / "labels.csv").exists(), reason="dataset not present")
def test_real_frames_tracked_fraction_and_handbacks_are_reported():
    report = track_real_frames(str(DATASET), profile="mat")
    statuses = report.pop("statuses")
    report.pop("reasons")
    print(f"real frames: {report}")
    assert report["frames"] == len(statuses) == 100
    assert set(statuses) <= {"searching", "tracking", "lost"}
    # Sane bounds only: the detector starts tracks, the tracker follows some
    # frames, and never tracks a pad on frames where there is none.
    assert report["detections"] >= 1
    assert 0.0 < report["tracked_pad_fraction"] <= 1.0
    assert report["tracked_none_frames"] == 0
    handbacks = report["handbacks"]
    assert handbacks["total"] == handbacks["check"] + handbacks["flow"] + handbacks["corners"]
    assert handbacks["total"] <= report["detections"]
