"""Tracker and detector services on rendered frames, through the in-memory node."""

from __future__ import annotations

import numpy as np
import pytest

from helipad.camera import BEBOP2
from helipad.detect import DetectParams
from helipad.geometry import CameraPose, PadPose
from helipad.pad import get_profile
from helipad.render import RenderConditions, render_view
from schemas import Altitude, CameraImage, CameraInfo, SearchFrame
from services.common.runner import serve
from services.common.testing import FakeNode
from services.detector.service import DetectorService, DetectorSettings, detect_frame, radius_hint
from services.detector.service import run as run_detector
from services.tracker.service import TrackerService, TrackerSettings, search_frame
from services.tracker.service import run as run_tracker

PAD = get_profile("paper")
POSE = CameraPose(0.1, -0.05, 1.8, 0.4)
NS = 1_000_000_000


@pytest.fixture(scope="module")
def frames() -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(7)
    out = []
    for k in range(8):
        pose = CameraPose(POSE.x_m + 0.002 * k, POSE.y_m, POSE.z_m, POSE.yaw_rad)
        r = render_view(PAD, BEBOP2, pose, PadPose(), rng, RenderConditions(noise_sigma=1.0))
        out.append((r.image, r.corners_uv))
    return out


def test_detector_maps_a_downscaled_search_frame_back_to_full_frame_pixels(frames) -> None:
    image, corners = frames[0]
    msg = search_frame(image, 5, 123, scale=0.5, quality=90)
    assert msg is not None and msg.source_width_px == 856 and msg.width_px == 428
    node = FakeNode("detector").feed("camera/search", msg)
    run_detector(node, DetectorSettings())
    (det,) = node.published("detection")
    assert det.found and (det.seq, det.stamp_ns) == (5, 123)
    err = np.abs(det.corners_array() - corners).max()
    assert err < 4.0, f"corners {err:.1f} px off"


def test_detector_drops_a_jpeg_that_does_not_decode(frames) -> None:
    bad = SearchFrame(1, 1, 428, 240, 856, 480, "jpeg", b"\xff\xd8not really a jpeg")
    node = FakeNode("detector").feed("camera/search", bad).feed("camera/search", b"garbage")
    run_detector(node, DetectorSettings())
    assert node.published("detection") == []
    assert node.counters()["camera/search"].undecodable == 1


def test_tracker_sends_rate_limited_search_frames_then_tracks_after_a_detection(frames) -> None:
    node = FakeNode("tracker")
    for k, (image, _) in enumerate(frames[:4]):  # 0.1 s apart: search at 5 Hz takes 0 and 2
        node.feed("camera/image", CameraImage.from_array(image, k * NS // 10, k))
    det = detect_frame(frames[1][0], PAD, DetectParams(), NS // 10, 1)
    assert det.found
    node.feed("detection", det)
    for k in range(4, 8):
        node.feed("camera/image", CameraImage.from_array(frames[k][0], k * NS // 10, k))
    run_tracker(node, TrackerSettings(search_hz=5.0))
    assert [s.seq for s in node.published("camera/search")] == [0, 2]
    tracks = node.published("track")
    assert [t.status for t in tracks[:4]] == ["searching"] * 4
    assert tracks[-1].status == "tracking" and tracks[-1].seq == 7
    assert tracks[-1].detection_seq == 1  # initialised on the frame the detection named
    err = np.abs(tracks[-1].corners_array() - frames[7][1]).max()
    assert err < 3.0, f"tracked corners {err:.1f} px off"


def test_tracker_counts_garbage_frames_and_keeps_going(frames) -> None:
    node = FakeNode("tracker")
    node.feed("camera/image", b"\x81\xa6schema\xa3bad")
    node.feed("camera/image", CameraImage.from_array(frames[0][0], 0, 0))
    run_tracker(node, TrackerSettings())
    assert node.counters()["camera/image"].undecodable == 1
    assert [t.seq for t in node.published("track")] == [0]


def test_bad_tracker_settings_are_a_clear_error() -> None:
    with pytest.raises(ValueError, match="search_scale"):
        TrackerSettings(search_scale=0.0)


def test_detector_finds_a_dark_marked_pad_in_a_colour_search_frame() -> None:
    # The search JPEG keeps its colour, so a profile's appearance reaches the detector.
    pad = get_profile("print")
    rng = np.random.default_rng(3)
    r = render_view(
        pad, BEBOP2, POSE, PadPose(), rng, RenderConditions(noise_sigma=1.0), color=True
    )
    msg = search_frame(r.image, 9, 456, scale=0.5, quality=90)
    assert msg is not None
    node = FakeNode("detector").feed("camera/search", msg)
    run_detector(node, DetectorSettings(pad="print"))
    (det,) = node.published("detection")
    assert det.found
    assert np.abs(det.corners_array() - r.corners_uv).max() < 4.0


def test_detector_bounds_its_search_by_the_newest_altitude(frames) -> None:
    # The hint is fx * ring radius / z in the search frame's pixels: a true altitude keeps the
    # pad found; one 4x too high hides it (the band searched misses the ring), so it is used;
    # a stale one, a garbage one or none gives the full search.
    image, corners = frames[0]
    info = CameraInfo.from_intrinsics(BEBOP2, 0, "sim")

    def run_with(*altitudes: Altitude | bytes, hint: bool = True) -> list:
        msg = search_frame(image, 5, 2 * NS, scale=0.5, quality=90)
        node = FakeNode("detector").feed("camera/info", info)
        for alt in altitudes:
            node.feed("altitude", alt)
        run_detector(node.feed("camera/search", msg), DetectorSettings(altitude_hint=hint))
        return node.published("detection")

    (det,) = run_with(Altitude(2 * NS - NS // 10, 1, POSE.z_m, "sim"))
    assert det.found and np.abs(det.corners_array() - corners).max() < 4.0
    assert not run_with(Altitude(2 * NS, 1, 4 * POSE.z_m, "sim"))[0].found
    assert run_with(Altitude(0, 1, 4 * POSE.z_m, "sim"))[0].found  # 2 s old: ignored
    assert run_with(b"garbage")[0].found
    assert run_with(Altitude(2 * NS, 1, 4 * POSE.z_m, "sim"), hint=False)[0].found  # off


def test_detector_radius_hint_needs_altitude_and_intrinsics_and_follows_the_frame_width():
    info = CameraInfo.from_intrinsics(BEBOP2, 0, "sim")
    alt = Altitude(NS, 1, 10.0, "sim")
    full = radius_hint(alt, info, PAD, NS, 856, 1.0)
    assert full == pytest.approx(BEBOP2.fx_px * PAD.ring_outer_radius_m / 10.0)
    assert radius_hint(alt, info, PAD, NS, 428, 1.0) == pytest.approx(full / 2)
    assert radius_hint(None, info, PAD, NS, 856, 1.0) is None
    assert radius_hint(alt, None, PAD, NS, 856, 1.0) is None
    assert radius_hint(Altitude(NS, 1, 0.2, "sim"), info, PAD, NS, 856, 1.0) is None
    with pytest.raises(ValueError, match="altitude_max_age_s"):
        DetectorSettings(altitude_max_age_s=0.0)


def test_the_tracker_class_answers_each_handler_with_its_messages(frames) -> None:
    node = FakeNode("tracker")
    tracker = TrackerService(node, TrackerSettings(search_hz=0.0))
    for k in range(3):
        tracker.on_camera_image(CameraImage.from_array(frames[k][0], k * NS // 10, k))
    assert [t.status for t in node.published("track")] == ["searching"] * 3
    assert node.published("camera/search") == []  # search_hz 0: no search frames
    tracker.on_detection(detect_frame(frames[1][0], PAD, DetectParams(), NS // 10, 1))
    started = node.published("track")[-1]  # at once, caught up to the newest frame
    assert (started.status, started.seq, started.detection_seq) == ("tracking", 2, 1)
    not_found = detect_frame(np.full_like(frames[0][0], 90), PAD, DetectParams(), 0, 0)
    tracker.on_detection(not_found)
    assert len(node.published("track")) == 4  # a miss changes nothing


@pytest.mark.parametrize(
    ("settings", "wanted"),
    [
        (DetectorSettings(), ("camera/search",)),
        (DetectorSettings(source="image"), ("camera/image",)),
        (DetectorSettings(altitude_hint=True), ("camera/search", "altitude", "camera/info")),
    ],
)
def test_the_detector_subscribes_only_what_its_settings_use(settings, wanted) -> None:
    node = FakeNode("detector")
    service = DetectorService(node, settings)
    assert service.inputs() == wanted
    serve(node, service, DetectorService.IO)
    assert set(node.counters()) == {*wanted, "detection"}
