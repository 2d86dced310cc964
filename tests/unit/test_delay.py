"""Delay compensation: late features predicted forward, and a hold when frames stop."""

import numpy as np
import pytest

from helipad.camera import BEBOP2
from helipad.delay import CommandHistory, predict_features
from helipad.geometry import rot_z
from helipad.ibvs import Gain, IbvsParams
from helipad.landing import LandingController, LandingParams
from helipad.pad import PAPER
from helipad.pad_estimate import PadFilterParams
from helipad.reference import reference_from_pose

MS = 1_000_000
REF = reference_from_pose(PAPER, BEBOP2, 1.0)
RNG = np.random.default_rng(7)
POINTS_C = np.column_stack([RNG.uniform(-0.4, 0.4, (12, 2)), np.full(12, 2.0)])  # camera frame


def _xy(points_c: np.ndarray) -> np.ndarray:
    return points_c[:, :2] / points_c[:, 2:]


def test_a_pure_translation_is_predicted_far_closer_to_the_truth_than_the_stale_view():
    v = np.array([0.3, -0.2, 0.4, 0.0])  # camera twist: right, up the image, down (Z shrinks)
    age_s = 0.2
    truth = _xy(POINTS_C - v[:3] * age_s)  # the points seen from where the camera is now
    stale = _xy(POINTS_C)
    pred, z = predict_features(stale, 2.0, [(age_s, v)])
    assert z == pytest.approx(2.0 - 0.4 * age_s)
    stale_err = np.abs(stale - truth).max()
    assert stale_err > 0.03
    assert np.abs(pred - truth).max() < 0.01 * stale_err


def test_a_turn_about_the_optical_axis_is_predicted():
    w = 0.5  # rad/s
    age_s = 0.2
    truth = _xy(POINTS_C @ rot_z(-w * age_s).T)  # the camera turned: the points turn back
    pred, _ = predict_features(_xy(POINTS_C), 2.0, [(age_s, np.array([0, 0, 0, w]))])
    assert np.abs(pred - truth).max() < 0.01 * np.abs(_xy(POINTS_C) - truth).max()


def test_command_history_gives_what_was_flown_over_an_interval_with_the_command_delay():
    h = CommandHistory()
    a, b = np.array([1.0, 0, 0, 0]), np.array([0, 2.0, 0, 0])
    h.add(100 * MS, a)
    h.add(200 * MS, b)
    segs = h.segments(50 * MS, 300 * MS, delay_ns=50 * MS)
    assert [round(dt, 6) for dt, _ in segs] == [0.1, 0.1, 0.05]
    assert np.all(segs[0][1] == 0) and np.all(segs[1][1] == a) and np.all(segs[2][1] == b)
    assert h.segments(300 * MS, 300 * MS) == []
    with pytest.raises(ValueError, match="v_camera"):
        h.add(400 * MS, [1.0, np.nan, 0, 0])


def _fly(latency_ms: int, compensate: bool, seconds: float = 2.5) -> np.ndarray:
    """A kinematic drone (it flies its command exactly, no command delay) on a plain P law
    (λ = 3/s: with 0.2 s of delay λτ = 0.6 > 1/e, it rings) servoing on frames
    ``latency_ms`` old; returns the camera's lateral offset (m) at every step."""
    params = LandingParams(land_error=1e-6, compensate_delay=compensate, command_delay_s=0.0)
    law = IbvsParams(gain=Gain.constant(3.0), integral_gain=0.0, derivative_gain=0.0)
    # The drone flies its command at once: the pad filter is told so (no lag to model).
    ctrl = LandingController(REF, law, params, pad_filter=PadFilterParams(drone_lag_s=1e-3))
    mount = ctrl.servo.params.mount
    pts = np.column_stack([REF.xy, np.ones(12)]) + np.array([0.4, 0.0, 0.0])  # pad 0.4 m right
    seen: list[tuple[int, np.ndarray, float]] = []
    v_cam, dt_ns, offsets = np.zeros(4), round(1e9 / 30), []
    lag = round(latency_ms * MS / dt_ns)
    for k in range(round(seconds * 30)):
        now = k * dt_ns
        seen.append((now, pts.copy(), float(pts[0, 2])))
        if k >= lag:
            stamp, frame, z = seen[k - lag]
            ctrl.on_altitude(stamp, z)
            d = ctrl.step(stamp, _xy(frame), now_ns=now)
            v_cam = mount.twist_to_camera(d.v_body)
        h = dt_ns * 1e-9
        pts = (pts - v_cam[:3] * h) @ rot_z(-v_cam[3] * h).T
        offsets.append(float(np.mean(pts[:, 0]) - np.mean(REF.xy[:, 0])))
    return np.array(offsets)


def test_with_a_late_view_the_prediction_stops_the_overshoot_the_stale_features_make():
    ideal = _fly(0, compensate=True)
    late_on = _fly(200, compensate=True)
    late_off = _fly(200, compensate=False)
    overshoot = {
        name: max(0.0, -float(o.min()))
        for name, o in (("ideal", ideal), ("on", late_on), ("off", late_off))
    }
    assert overshoot["ideal"] < 0.005  # a P law on fresh features does not overshoot
    assert overshoot["off"] > 0.03  # 200 ms of stale features swing past the pad
    assert overshoot["on"] < 0.2 * overshoot["off"]
    assert abs(late_on[-1]) < 0.005


def _servoing(params: LandingParams) -> LandingController:
    ctrl = LandingController(REF, params=params)
    for k in range(10):
        ctrl.on_altitude(k * 33 * MS, 1.0)
        ctrl.step(k * 33 * MS, REF.xy + 0.05, now_ns=k * 33 * MS)
    return ctrl


def test_features_older_than_the_bound_hold_instead_of_servoing():
    ctrl = _servoing(LandingParams(compensate_delay=True))
    d = ctrl.step(330 * MS, REF.xy + 0.05, now_ns=330 * MS + 600 * MS)
    assert "old: holding" in d.reason and d.phase == "servoing"
    assert d.v_body[2] == 0.0
    assert np.hypot(*d.v_body[:2]) < 0.05  # the pad's estimated velocity only (still pad)


def test_when_frames_stop_it_holds_once_the_newest_features_are_too_old():
    ctrl = _servoing(LandingParams(compensate_delay=True, max_feature_age_s=0.5))
    last = 9 * 33 * MS
    assert ctrl.idle(last + 400 * MS) is None
    held = ctrl.idle(last + 600 * MS)
    assert held is not None and "holding" in held.reason
    off = _servoing(LandingParams(compensate_delay=False))
    assert off.idle(last + 600 * MS) is None  # off: the last command goes on


def test_without_latency_compensation_changes_nothing():
    on, off = (
        LandingController(REF, params=LandingParams(compensate_delay=c)) for c in (True, False)
    )
    for k in range(40):
        stamp = k * 33 * MS
        xy = REF.xy + 0.03 * np.cos(k / 5)
        for ctrl in (on, off):
            ctrl.on_altitude(stamp, 1.0)
        a, b = on.step(stamp, xy, now_ns=stamp), off.step(stamp, xy, now_ns=stamp)
        assert np.array_equal(a.v_body, b.v_body) and a.phase == b.phase


def test_bad_delay_settings_are_rejected():
    with pytest.raises(ValueError, match="max_feature_age_s"):
        LandingParams(max_feature_age_s=0.0)
    with pytest.raises(ValueError, match="command_delay_s"):
        LandingParams(command_delay_s=-0.1)
