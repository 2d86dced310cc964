"""Scenario `bebop`: a per-flight video latency, jitter, bursts; a drifting altitude."""

import numpy as np
import pytest

from helipad.pad import PAPER
from helipad.sim.scenarios import get_scenario, sample_trial
from helipad.sim.sensors import AltitudeSensor, SensorParams


def test_bebop_draws_a_video_latency_per_flight_in_its_range_with_jitter_and_bursts():
    setups = [sample_trial(get_scenario("bebop"), seed, PAPER) for seed in range(20)]
    latencies = [s.video.latency_s for s in setups]
    assert all(0.120 <= t <= 0.250 for t in latencies)
    assert max(latencies) - min(latencies) > 0.05  # drawn, not fixed
    assert all(s.video.jitter_s > 0 and s.video.burst_start_p > 0 for s in setups)
    assert all(np.hypot(*s.pad.velocity_mps) == 0.0 for s in setups)  # a still pad
    assert sample_trial(get_scenario("bebop"), 3, PAPER).video == setups[3].video


def test_the_other_scenarios_keep_an_ideal_video_and_their_draws():
    a = sample_trial(get_scenario("static"), 5, PAPER)
    assert a.video.ideal and a.altitude.bias_drift_sigma == 0.0
    b = sample_trial(get_scenario("bebop"), 5, PAPER)
    assert (a.start, a.pad.start) == (b.start, b.pad.start)  # the video has its own stream


def test_a_drifting_altitude_bias_wanders_slowly_and_a_constant_one_does_not():
    def errors(drift: float) -> np.ndarray:
        sensor = AltitudeSensor(np.random.default_rng(1), SensorParams(5.0, 0.0, 0.0, drift))
        return np.array([sensor.read(k * 200_000_000, 10.0) - 10.0 for k in range(500)])

    assert np.all(errors(0.0) == 0.0)
    drifting = errors(0.01)  # 1 cm/√s over 100 s: a random walk of ~10 cm
    assert 0.01 < np.abs(drifting).max() < 0.5
    assert np.abs(np.diff(drifting)).max() < 0.02  # slow: no jump between readings
    with pytest.raises(ValueError, match="bias_drift_sigma"):
        SensorParams(bias_drift_sigma=-1.0)


def test_only_bebop_codes_its_video_in_h264_at_the_drones_bit_rate():
    from helipad.h264 import BEBOP_MAX_BITRATE_BPS
    from helipad.sim.scenarios import SCENARIOS, Scenario

    assert get_scenario("bebop").video_bitrate_kbps * 1000 == BEBOP_MAX_BITRATE_BPS
    assert sample_trial(get_scenario("bebop"), 4, PAPER).video_bitrate_kbps == 2500
    others = [s for name, s in SCENARIOS.items() if name != "bebop"]
    assert others and all(s.video_bitrate_kbps == 0 for s in others)
    assert sample_trial(get_scenario("static"), 4, PAPER).video_bitrate_kbps == 0
    with pytest.raises(ValueError, match="video_bitrate_kbps"):
        Scenario("x", video_bitrate_kbps=-1)


def test_a_bebop_trial_with_the_codec_is_the_same_twice_and_its_tracker_sees_decoded_frames():
    from helipad.sim.closedloop import LoopParams, run_trial
    from helipad.sim.vision import vision_factory

    setup = sample_trial(get_scenario("bebop"), 6, PAPER)
    seen: list = []

    def factory(s, pad, camera):
        perception = vision_factory(s, pad, camera)
        render, renders = perception._render, []
        perception._render = lambda truth: renders.append(render(truth)) or renders[-1]
        seen.append((perception, renders))
        return perception

    loop = LoopParams(max_time_s=1.0, video=setup.video)  # 30 frames: no full landing
    first, second = (run_trial(setup, PAPER, factory, loop) for _ in range(2))
    for key in first.series:
        np.testing.assert_array_equal(first.series[key], second.series[key], err_msg=key)
    assert first.events == second.events
    (one, renders), (two, _) = seen
    assert one.codec is not None and two.codec is not None
    assert len(one.codec.encode_ms) == len(renders) >= 29  # every frame rendered is encoded
    assert np.array_equal(one.last_image, two.last_image)
    # what the tracker saw last is the decoder's picture of the last render, not the render
    diff = one.last_image.astype(float) - renders[-1]
    assert 0 < np.mean(diff**2) < 255**2 / 10**2.5  # lossy, PSNR above 25 dB


def test_frames_the_decoder_cannot_show_are_lost_to_the_servo_and_the_trial_flies_on():
    from helipad.sim.closedloop import LoopParams, run_trial
    from helipad.sim.video import UndecodableFrameError, VideoLinkParams
    from helipad.sim.vision import vision_factory

    setup = sample_trial(get_scenario("bebop"), 6, PAPER)
    seen: list = []

    def factory(s, pad, camera):
        seen.append(vision_factory(s, pad, camera))
        return seen[-1]

    # The first frame, the stream's IDR and headers, is lost: nothing decodes for a second.
    lossy = VideoLinkParams(burst_start_p=0.99, burst_mean_frames=3.0)
    result = run_trial(setup, PAPER, factory, LoopParams(max_time_s=0.5, video=lossy))
    codec = seen[0].codec
    assert codec is not None and codec.frames_lost >= 1 and codec.frames_undecodable >= 1
    assert codec.frames_lost + codec.frames_undecodable == 15  # no picture in half a second
    assert np.all(np.isnan(result.series["error_norm"]))  # the servo never stepped
    assert not result.landed
    with pytest.raises(UndecodableFrameError, match="no picture"):
        seen[0].observe(99, 3_300_000_000, _truth_of(setup))


def _truth_of(setup):
    from helipad.sim.dynamics import DroneState
    from helipad.sim.world import World

    st = setup.start
    world = World(
        DroneState(np.array([st.x_m, st.y_m, st.z_m]), yaw_rad=st.yaw_rad),
        setup.pad,
        setup.wind,
        np.random.default_rng(0),
    )
    return world.truth()
