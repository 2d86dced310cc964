"""Sim backend over Wi-Fi: frames stamped at capture and delivered late, burst losses,
and velocity commands that reach the simulated drone late or not at all."""

from __future__ import annotations

import numpy as np
import pytest

from helipad.pad import get_profile
from helipad.pcmd import Pcmd
from services.bebop_bridge.sim import SimBackend
from tests.timing import SteppedClock

EPOCH_NS = 1_000_000_000_000
FRAME_S = 1.0 / 30.0


def _backend(scenario: str, seed: int, clock: SteppedClock, **kw: object) -> SimBackend:
    backend = SimBackend(
        get_profile("paper"), scenario, seed, monotonic_ns=clock.ns, epoch_ns=lambda: EPOCH_NS, **kw
    )
    backend.start()
    return backend


def _run(backend: SimBackend, clock: SteppedClock, seconds: float, step_s: float = 0.005):
    """Poll for ``seconds``: what was published, as (kind, stamp_ns, seq, poll time s)."""
    out = []
    for _ in range(round(seconds / step_s)):
        clock.advance(step_s)
        tel = backend.poll()
        t_s = clock.t_s
        out += [("altitude", a.stamp_ns, a.seq, t_s) for a in tel.altitudes]
        out += [("truth", m.stamp_ns, m.seq, t_s) for m in tel.truth]
        out += [("frame", f.stamp_ns, f.seq, t_s) for f in tel.frames]
    return out


def test_a_late_video_keeps_capture_stamps_and_reaches_the_bridge_that_much_later():
    clock = SteppedClock()
    backend = _backend("static", 3, clock, video_latency_ms=150.0)
    try:
        published = _run(backend, clock, 1.5)
    finally:
        backend.stop()
    frames = [(stamp, seq, t) for kind, stamp, seq, t in published if kind == "frame"]
    assert len(frames) > 30 and [seq for _, seq, _ in frames] == list(range(len(frames)))
    for stamp, _, t_s in frames:
        capture_s = (stamp - EPOCH_NS) * 1e-9
        # the capture is a due frame instant; it arrives 150 ms on (+ one poll at most)
        assert capture_s / FRAME_S == pytest.approx(round(capture_s / FRAME_S), abs=1e-6)
        assert 0.150 - 1e-6 <= t_s - capture_s <= 0.150 + 0.005 + 1e-6
    # ground truth crosses no Wi-Fi: each frame's truth was out at its capture
    truth_at = {seq: t for kind, _, seq, t in published if kind == "truth"}
    assert all(truth_at[seq] < t_s - 0.1 for _, seq, t_s in frames)
    # every altitude stamped at or before a frame was published before it
    newest_frame = -1
    for kind, stamp, _, _ in published:
        if kind == "frame":
            newest_frame = max(newest_frame, stamp)
        elif kind == "altitude":
            assert stamp > newest_frame


def test_with_an_ideal_link_a_frame_is_out_in_the_poll_that_captures_it():
    clock = SteppedClock()
    backend = _backend("static", 3, clock)
    try:
        published = _run(backend, clock, 0.5, step_s=FRAME_S / 2)
    finally:
        backend.stop()
    frames = [(stamp, t) for kind, stamp, _, t in published if kind == "frame"]
    assert len(frames) >= 14
    # the first is due at the start, before the first poll; every other one is out at once
    assert all(abs(t - (stamp - EPOCH_NS) * 1e-9) < 1e-6 for stamp, t in frames[1:])


def test_the_bebop_scenario_loses_frames_in_bursts_and_numbers_only_those_delivered():
    clock = SteppedClock()
    backend = _backend("bebop", 2, clock)
    try:
        published = _run(backend, clock, 8.0, step_s=FRAME_S)
    finally:
        backend.stop()
    frames = [(stamp, seq) for kind, stamp, seq, _ in published if kind == "frame"]
    assert backend.frames_lost > 0
    assert [seq for _, seq in frames] == list(range(len(frames)))  # no gap for a lost one
    gaps = np.diff([stamp for stamp, _ in frames]) * 1e-9 / FRAME_S
    assert np.max(gaps) >= 2 - 1e-6  # a capture instant with no frame: a loss
    captured = len(frames) + backend.frames_lost + backend.frames_skipped
    assert captured >= round(8.0 / FRAME_S) - round(0.26 / FRAME_S) - 1  # the rest in flight


def _hovering(backend: SimBackend) -> None:
    drone = backend._require_world().drone
    drone.state.position_m[2] = 2.0
    drone.state.flying_state = "hovering"


def test_an_ideal_command_link_flies_a_command_at_once():
    clock = SteppedClock()
    backend = _backend("static", 4, clock)
    try:
        _hovering(backend)
        backend.send_pcmd(Pcmd(1, 0, 20, 0, 0))
        assert backend._require_world().drone.pcmd == Pcmd(1, 0, 20, 0, 0)
    finally:
        backend.stop()


def test_the_bebop_command_link_delays_commands_and_loses_some():
    clock = SteppedClock()
    backend = _backend("bebop", 4, clock)  # a seed whose link loses some
    try:
        _hovering(backend)
        drone = backend._require_world().drone
        lags_s, sent = [], 120
        for k in range(sent):  # 6 s of 20 Hz commands, each a different one
            pcmd = Pcmd(1, 0, 1 + k % 50, k // 50, 0)
            sent_s = clock.t_s
            backend.send_pcmd(pcmd)
            for _ in range(25):  # 50 ms in 2 ms polls
                if drone.pcmd == pcmd:
                    lags_s.append(clock.t_s - sent_s)
                    break
                clock.advance(0.002)
                backend.poll()
        assert backend.pcmds_lost > 0
        assert len(lags_s) + backend.pcmds_lost >= sent - 3  # the few later than 50 ms
        # 20 ms of Wi-Fi, then the next physics step (1/240 s) and the next 2 ms poll
        assert np.mean(lags_s) == pytest.approx(0.020 + 0.004, abs=0.005)
        assert min(lags_s) < 0.012 < 0.028 < max(lags_s)  # jitter
    finally:
        backend.stop()


def test_the_bebop_scenario_publishes_the_decoded_frames_and_loses_them_after_the_encoder():
    from helipad.h264 import VideoCodec

    clock = SteppedClock()
    backend = _backend("bebop", 2, clock)
    static = _backend("static", 2, clock)
    static.stop()
    assert backend.codec is not None and static.codec is None
    sent: list[tuple[np.ndarray, bool]] = []
    send = backend.codec.send
    backend.codec.send = lambda image, delivered: (
        sent.append((image, delivered)) or send(image, delivered)
    )
    published = []
    try:
        for _ in range(round(3.0 / FRAME_S)):
            clock.advance(FRAME_S)
            published += backend.poll().frames
    finally:
        backend.stop()
    assert any(not d for _, d in sent) and backend.frames_lost > 0  # losses reach the codec
    # an independent decoder fed the same frames, lost where the link lost them, makes the
    # very pictures the bridge got: they are the decoded frames, not the renders
    replay = VideoCodec(856, 480)
    decoded = [out for image, d in sent if (out := replay.send(image, d)) is not None]
    assert len(published) > 60 and len(decoded) >= len(published)
    for frame, picture in zip(published, decoded, strict=False):
        assert np.array_equal(frame.image, picture)
    rendered = [image for image, d in sent if d]
    assert not any(np.array_equal(f.image, r) for f, r in zip(published, rendered, strict=False))
