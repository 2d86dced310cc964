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
