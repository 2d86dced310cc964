"""Capture-time frame stamps of the bebop backend against the fake Bebop's truth.

The fake sends its video 200 ms after capture, on a clock seconds ahead of the
bridge's, and keeps each frame's RTP timestamp with its capture on its own (monotonic)
clock. The backend's clock is the wall clock advanced by the same monotonic clock, so
the truth on the backend's clock is the fake's capture plus ``clock_ns() -
monotonic_ns()``, read together.
"""

from __future__ import annotations

import json
import time
from typing import Any

import numpy as np
import pytest

from helipad.sim.video import VideoLinkParams
from services.bebop_bridge.bebop import BebopBackend, BebopOptions
from services.fake_bebop import FakeBebop, FakeConfig

pytestmark = pytest.mark.integration

LATENCY = VideoLinkParams(latency_s=0.2)


def _errors_ms(fake: FakeBebop, backend: BebopBackend) -> tuple[list[float], list[str]]:
    """Each delivered frame's stamp minus its capture on the backend's clock, ms."""
    offset_ns = backend.clock_ns() - time.monotonic_ns()
    truth = {c.rtp_timestamp: c.t_s for c in fake.captures}
    errors, kinds = [], []
    for rtp, stamp_ns, kind in backend.stamp_log:
        if rtp in truth:
            errors.append((stamp_ns - (round(truth[rtp] * 1e9) + offset_ns)) * 1e-6)
            kinds.append(kind)
    return errors, kinds


def _fly_video(fake: FakeBebop, seconds: float) -> tuple[BebopBackend, dict[str, Any]]:
    """Poll the backend's frames for ``seconds``; the backend and its clock sync at the end."""
    backend = BebopBackend(BebopOptions(ip="127.0.0.1", discovery_port=fake.discovery_port))
    backend.start()
    try:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            backend.poll()
            time.sleep(0.03)
        return backend, backend.clock_stats()
    finally:
        backend.stop()


@pytest.mark.timeout(60)
def test_frames_are_stamped_at_capture_across_a_clock_offset_not_at_arrival():
    config = FakeConfig(render=False, video_link=LATENCY, clock_offset_s=7.5)
    with FakeBebop(config) as fake:
        backend, sync = _fly_video(fake, 4.0)
        errors, kinds = _errors_ms(fake, backend)
    capture = [abs(e) for e, k in zip(errors, kinds, strict=True) if k == "capture"]
    median_ms = float(np.median(capture))
    p95_ms = float(np.percentile(capture, 95))
    clocks_ms = (backend.clock_ns() - time.monotonic_ns()) * 1e-6  # ours minus the fake's
    figures = {
        "frames": len(errors),
        "capture_stamped": len(capture),
        "median_abs_err_ms": round(median_ms, 3),
        "p95_abs_err_ms": round(p95_ms, 3),
        "clock_sync": sync,
    }
    print(json.dumps(figures))
    assert len(capture) > 60 and len(capture) >= len(errors) - 3  # synced before the video
    assert sync["synced"] and sync["rtcp_bad"] == 0
    # The drone's clock minus ours: the fake's 7.5 s minus (our clock minus the fake's).
    assert sync["clock_delta_ms"] == pytest.approx(7500.0 - clocks_ms, abs=1.0)
    assert median_ms < 2.0 and p95_ms < 5.0  # within a few ms of the truth; arrival: 200


@pytest.mark.timeout(60)
def test_a_drone_without_rtcp_gets_arrival_stamps_that_are_its_latency_late():
    config = FakeConfig(render=False, video_link=LATENCY, rtcp=False, clock_offset_s=3.0)
    with FakeBebop(config) as fake:
        backend, sync = _fly_video(fake, 2.0)
        errors, kinds = _errors_ms(fake, backend)
    assert len(errors) > 20 and set(kinds) == {"arrival"}
    assert not sync["synced"] and sync["stamps"]["capture"] == 0
    assert sync["stamps"]["arrival"] > 20
    assert 195.0 <= float(np.median(errors)) < 300.0  # the link's 200 ms, never less
