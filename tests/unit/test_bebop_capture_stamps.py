"""The bebop backend's frame stamps: capture when the receiver knows it, arrival before,
never backwards; and the receiver's refusal of an implausible capture time."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from services.bebop_bridge.bebop import BebopBackend, BebopOptions
from services.bebop_bridge.rtcp import ClockSample, SenderReport, build_sr
from services.bebop_bridge.video import AccessUnit, VideoFrame, VideoReceiver

IMAGE = np.zeros((4, 4), np.uint8)


def _unit(arrival_ns: int, rtp: int = 0, ssrc: int = 7) -> AccessUnit:
    return AccessUnit(b"\x00\x00\x00\x01\x65", rtp, arrival_ns, arrival_ns + 1, True, ssrc)


def _frame(arrival_ns: int, capture_ns: int | None) -> VideoFrame:
    return VideoFrame(IMAGE, 0, 0, arrival_ns, arrival_ns + 1, arrival_ns + 2, capture_ns)


def test_frames_take_their_capture_stamp_and_never_go_back(caplog: pytest.LogCaptureFixture):
    backend = BebopBackend(BebopOptions(ip="127.0.0.1"))
    caplog.set_level(logging.INFO, "services.bebop_bridge.bebop")
    ms = 1_000_000
    # Before the sync: arrival stamps; then capture stamps 200 ms older than arrival.
    for k, capture in enumerate([None, None, 2_800 * ms, 2_833 * ms, 2_866 * ms, 3_066 * ms]):
        arrival = (3_000 + 33 * k) * ms
        backend._on_unit(_unit(arrival), _frame(arrival, capture))
    stamps = [(stamp, kind) for _, _, stamp, kind in backend._frames]
    # 2_800 and 2_833 ms are before the last arrival stamp (3_033 ms): dropped.
    assert stamps[-2:] == [(3_033 * ms, "arrival"), (3_066 * ms, "capture")]
    assert backend.frames_stamp_back == 3 and backend.stamp_counts == {"capture": 1, "arrival": 2}
    units = [u.stamp_ns for u in backend._units]  # a unit carries its frame's stamp
    assert units[2] == 2_800 * ms and len(units) == 6
    text = caplog.text
    assert text.count("frame stamps are arrival times") == 1
    assert text.count("frame stamps are capture times") == 1


def test_the_receiver_refuses_a_capture_after_arrival_or_ages_before_it():
    now = [10_000_000_000]
    with VideoReceiver(None, control_port=0, clock_ns=lambda: now[0]) as rx:
        assert rx._rtcp is not None
        sync = rx._rtcp._sync
        # The drone's clock is ours + 1 s; an SR at our 10 s: RTP 0 = drone 11 s.
        sync.on_datagram(build_sr(SenderReport(7, 11_000_000, 0, 0, 0)), 10_000_000)
        for _ in range(3):
            sync.estimator.add(ClockSample(1_000_000.0, 100, 10_000_000))
        assert rx.clock_synced
        # Captured at RTP 9000 = our 10.1 s; arriving at 10.3 s: 200 ms old, taken.
        assert rx._capture_ns(_unit(10_300_000_000, rtp=9_000)) == 10_100_000_000
        assert rx._capture_ns(_unit(10_050_000_000, rtp=9_000)) is None  # after arrival
        assert rx._capture_ns(_unit(20_000_000_000, rtp=9_000)) is None  # 9.9 s old
        assert rx._capture_ns(_unit(10_300_000_000, rtp=9_000, ssrc=8)) is None  # other stream
        assert rx.captures_refused == 2


def test_the_fakes_clock_offset_flag_reaches_its_config_and_a_bad_one_is_refused():
    import argparse

    from services.fake_bebop.__main__ import add_arguments, config_from_args

    p = argparse.ArgumentParser()
    add_arguments(p)
    config = config_from_args(p.parse_args(["--clock-offset-s", "5", "--no-rtcp"]))
    assert config.clock_offset_s == 5.0 and not config.rtcp
    for bad in ("-1", "nan", "2e6"):
        with pytest.raises(ValueError, match="--clock-offset-s"):
            config_from_args(p.parse_args(["--clock-offset-s", bad]))
