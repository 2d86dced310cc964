"""The fake Bebop's Wi-Fi on loopback: late video with its capture time in the RTP
timestamp, frames lost in bursts, PCMDs flown late or lost, and the links of ``--link``."""

from __future__ import annotations

import argparse
import time

import numpy as np
import pytest

from helipad.sim.video import VideoLinkParams
from services.bebop_bridge.arsdk import commands as cmds
from services.bebop_bridge.arsdk.client import BebopClient, ClientConfig
from services.bebop_bridge.video import RTP_CLOCK_HZ, VideoReceiver
from services.fake_bebop import FakeBebop, FakeConfig
from services.fake_bebop.__main__ import add_arguments, config_from_args
from tests.timing import wait_for

pytestmark = pytest.mark.integration


def client_for(fake: FakeBebop, **kw) -> BebopClient:
    return BebopClient(ClientConfig(host="127.0.0.1", discovery_port=fake.discovery_port, **kw))


def test_late_video_leaves_after_its_latency_stamped_with_its_capture_and_loses_bursts():
    link = VideoLinkParams(latency_s=0.15, burst_start_p=0.05, burst_mean_frames=3.0)
    with (
        FakeBebop(FakeConfig(render=False, video_link=link)) as fake,
        VideoReceiver(0) as video,
        client_for(fake, video_stream_port=video.port) as client,
    ):
        assert client.video_enable(True).wait(2.0)
        ages_ms = []
        deadline = time.monotonic() + 4.0
        while time.monotonic() < deadline:
            frame = video.get_frame(0.5)
            if frame is not None:  # the fake's clock and the receiver's are both monotonic
                capture_ticks = frame.rtp_timestamp
                arrival_ticks = round(frame.first_arrival_ns * 1e-9 * RTP_CLOCK_HZ)
                ages_ms.append(((arrival_ticks - capture_ticks) % 2**32) / RTP_CLOCK_HZ * 1e3)
        lost = fake.counters["video_frames_lost"]
        stats = video.depacketizer.stats
    assert len(ages_ms) > 20
    # 150 ms on the Wi-Fi, never less; the encode and a loaded machine add a little
    assert 150.0 <= np.median(ages_ms) < 220.0, np.median(ages_ms)
    assert lost > 0 and stats.lost_packets == 0  # lost whole, before encoding


def test_pcmds_reach_the_vehicle_after_the_command_latency_and_some_are_lost():
    link = VideoLinkParams(latency_s=0.08, burst_start_p=0.1, burst_mean_frames=2.0)
    with (
        FakeBebop(FakeConfig(video=False, render=False, command_link=link)) as fake,
        client_for(fake) as client,
    ):
        client.set_pcmd(1, 0, 10, 0, 0)
        sent_s = time.monotonic()
        wait_for(lambda: any(p.pitch == 10 for p in fake.pcmds), "the first PCMD flown", 3.0)
        first = next(p for p in fake.pcmds if p.pitch == 10)
        for _ in range(30):  # 1.5 s of the client's 20 Hz PCMDs
            client.set_pcmd(1, 0, 10, 0, 0)
            time.sleep(0.05)
        lost = fake.counters["pcmds_lost"]
        on_wire = sum(name == cmds.PCMD.name for name in fake.commands)
        wait_for(lambda: fake.vehicle.pcmd_received + lost >= on_wire, "the PCMDs in flight", 2.0)
        flown = fake.vehicle.pcmd_received
    assert first.t_s - sent_s >= 0.08
    assert lost > 0 and flown > 0


def test_the_link_flag_draws_the_bebop_links_from_the_seed_and_a_bad_latency_is_refused():
    p = argparse.ArgumentParser()
    add_arguments(p)
    ideal = config_from_args(p.parse_args([]))
    assert ideal.video_link.ideal and ideal.command_link.ideal
    bebop = config_from_args(p.parse_args(["--link", "bebop", "--seed", "4"]))
    assert 0.120 <= bebop.video_link.latency_s <= 0.250 and bebop.video_link.jitter_s > 0
    assert bebop.command_link.latency_s > 0 and bebop.command_link.burst_start_p > 0
    fixed = config_from_args(p.parse_args(["--link", "bebop", "--video-latency-ms", "300"]))
    assert fixed.video_link.latency_s == pytest.approx(0.3) and fixed.video_link.jitter_s > 0
    with pytest.raises(ValueError, match="--video-latency-ms"):
        config_from_args(p.parse_args(["--video-latency-ms", "-5"]))
