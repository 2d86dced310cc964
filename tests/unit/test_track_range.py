"""The tracker follows a small pad from 14 px of ring radius, with catch-up
(docs/architecture.md §7.3)."""

from __future__ import annotations

import math

import numpy as np

from helipad.camera import BEBOP2
from helipad.detect import detect
from helipad.geometry import CameraPose, PadPose
from helipad.pad import PAPER
from helipad.render import RenderConditions, make_background, render_view
from helipad.track import Tracker
from services.bench.range import scaled_pad

PAD = scaled_pad(PAPER)  # a 0.60 m ring: 14 px of radius at 11.5 m


def test_tracker_follows_a_pad_down_from_14_px_with_a_late_detection():
    rng = np.random.default_rng(1)
    ground = make_background(BEBOP2, rng, kind="concrete", size_m=12.0, px_per_m=30.0)
    tracker = Tracker(PAD)
    z0, late = PAD.ring_outer_radius_m * BEBOP2.fx_px / 14.0, 3
    frames = []
    for k in range(14):
        t = k / 30
        pose = CameraPose(
            0.3 * math.sin(t), 0.2 * math.cos(0.7 * t), z0 - 1.5 * t, 0.3 + math.radians(30) * t
        )
        frames.append(
            render_view(
                PAD,
                BEBOP2,
                pose,
                PadPose(0.0, 0.0, 0.0),
                rng,
                RenderConditions(noise_sigma=2.0, jpeg_quality=85),
                background=ground,
            ).image
        )
    det = detect(frames[0], PAD)
    assert det and 13.0 < det.radius_px * PAD.ring_outer_radius_m / PAD.ring_inner_radius_m < 15
    for k, image in enumerate(frames):
        result = tracker.on_frame(k, k * 33_333_333, image)
        if k == late:  # the detection of frame 0 arrives 3 frames late: catch-up
            result = tracker.on_detection(det, 0)
            assert result is not None
        if k >= late:
            assert result, result.reason
    assert tracker.stats.tracks_started == 1 and tracker.stats.tracks_lost == 0
