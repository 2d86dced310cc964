"""A library bug met on one message costs that message, never the service."""

from __future__ import annotations

import numpy as np
import pytest

from helipad.camera import BEBOP2
from helipad.geometry import CameraPose, PadPose
from helipad.pad import get_profile
from helipad.render import RenderConditions, render_view
from schemas import CameraImage
from services.common.testing import FakeNode
from services.detector import service as detector_service
from services.tracker import service as tracker_service

PAD = get_profile("paper")


def _frame(seq: int) -> CameraImage:
    r = render_view(
        PAD,
        BEBOP2,
        CameraPose(0.0, 0.0, 2.0, 0.0),
        PadPose(),
        np.random.default_rng(seq),
        RenderConditions.clean(),
    )
    return CameraImage.from_array(r.image, seq * 33_000_000, seq)


def test_detector_survives_an_unexpected_exception_and_keeps_serving(monkeypatch):
    real = detector_service.detect_frame
    calls = {"n": 0}

    def flaky(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 1:
            raise IndexError("index 0 is out of bounds")  # the kind of bug replay once met
        return real(*args, **kwargs)

    monkeypatch.setattr(detector_service, "detect_frame", flaky)
    node = FakeNode("detector")
    node.feed("camera/image", _frame(0)).advance(0.05).feed("camera/image", _frame(1))
    detector_service.run(node, detector_service.DetectorSettings(source="image"))
    published = node.published("detection")
    assert [d.seq for d in published] == [1] and published[0].found
    assert node.library_errors == 1
    assert "library_errors=1" in node.status_line()


def test_tracker_survives_an_unexpected_exception(monkeypatch):
    def broken(self, seq, stamp_ns, image):
        raise ZeroDivisionError("boom")

    monkeypatch.setattr(tracker_service.Tracker, "on_frame", broken)
    node = FakeNode("tracker")
    node.feed("camera/image", _frame(0)).advance(0.05).feed("camera/image", _frame(1))
    tracker_service.run(node, tracker_service.TrackerSettings())
    assert node.library_errors == 2
    assert node.published("track") == []


@pytest.mark.parametrize("n", [1, 3])
def test_library_errors_are_counted_and_logged_rate_limited(n, caplog):
    node = FakeNode("probe")
    for _ in range(n):
        try:
            raise RuntimeError("bug")
        except RuntimeError:
            node.library_error("probe step")
    assert node.library_errors == n
    lines = [r for r in caplog.records if "probe step failed unexpectedly" in r.getMessage()]
    assert len(lines) == 1 and "RuntimeError: bug" in lines[0].getMessage()
