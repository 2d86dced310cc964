"""The simulated video link: latency with jitter, in-order delivery, burst losses."""

from __future__ import annotations

import numpy as np
import pytest

from helipad.pad import PAPER
from helipad.sim.closedloop import LoopParams, oracle_factory, run_trial
from helipad.sim.scenarios import get_scenario, sample_trial
from helipad.sim.video import VideoLink, VideoLinkParams
from services.cli import main

FRAME_NS = 33_333_333


def test_an_ideal_link_delivers_every_frame_at_its_capture_instant():
    link = VideoLink(VideoLinkParams(), np.random.default_rng(0))
    assert [link.deliver(k * FRAME_NS) for k in range(5)] == [k * FRAME_NS for k in range(5)]


def test_latency_has_its_mean_and_jitter_and_frames_stay_in_order():
    link = VideoLink(VideoLinkParams(latency_s=0.2, jitter_s=0.03), np.random.default_rng(1))
    stamps = np.arange(3000) * FRAME_NS
    avail = np.array([link.deliver(int(s)) for s in stamps])
    delay_s = (avail - stamps) * 1e-9
    assert np.all(np.diff(avail) >= 0)  # never overtakes the frame ahead
    assert np.mean(delay_s) == pytest.approx(0.2, abs=0.01)
    assert 0.02 < np.std(delay_s) < 0.035


def test_losses_come_in_bursts_of_the_asked_mean_length():
    link = VideoLink(
        VideoLinkParams(burst_start_p=0.02, burst_mean_frames=5.0), np.random.default_rng(2)
    )
    lost = np.array([link.deliver(k * FRAME_NS) is None for k in range(20_000)])
    edges = np.flatnonzero(np.diff(lost.astype(int)))
    runs = np.diff(edges)[::2] if lost[edges[0] + 1] else np.diff(edges)[1::2]
    assert np.mean(runs) == pytest.approx(5.0, rel=0.15)
    assert link.lost == int(lost.sum())
    with pytest.raises(ValueError, match="burst_mean_frames"):
        VideoLinkParams(burst_mean_frames=0.5)


def test_a_late_video_reaches_the_servo_late_and_it_still_lands():
    setup = sample_trial(get_scenario("static"), 508, PAPER)

    def first_command_s(latency_s: float) -> tuple[float, bool]:
        r = run_trial(
            setup, PAPER, oracle_factory, LoopParams(video=VideoLinkParams(latency_s=latency_s))
        )
        first = next(i for i, v in enumerate(r.series["vx_mps"]) if v != 0.0)
        return r.series["t_s"][first], r.success()

    t_ideal, ok_ideal = first_command_s(0.0)
    t_late, ok_late = first_command_s(0.15)
    assert t_ideal < 0.05 and ok_ideal
    assert t_late >= 0.15 and ok_late


def test_eval_rejects_a_video_latency_out_of_range(capsys):
    assert main(["eval", "--oracle", "--trials", "1", "--video-latency-ms", "3000"]) == 2
    assert "--video-latency-ms" in capsys.readouterr().err
