import numpy as np
import pytest

from helipad.camera import BEBOP2
from helipad.geometry import CameraPose, PadPose, project_pad_points
from helipad.landing import LandingController, LandingParams
from helipad.pad import PAPER
from helipad.reference import reference_from_pose

REF = reference_from_pose(PAPER, BEBOP2, 1.0)
MS = 1_000_000


def view(x=0.0, y=0.0, z=1.0, yaw=0.0) -> np.ndarray:
    uv = project_pad_points(BEBOP2, CameraPose(x, y, z, yaw), PadPose(), PAPER.corners_m())
    return BEBOP2.normalise(uv)


def controller(**params) -> LandingController:
    return LandingController(REF, params=LandingParams(**params))


def run(ctrl, t0_ms, seconds, points, z, rate_hz=30.0):
    """Feed altitude and track messages at ``rate_hz`` from t0; return the decisions."""
    out = []
    n = round(seconds * rate_hz)
    for k in range(n):
        stamp = (t0_ms * MS) + round(k * 1e9 / rate_hz)
        ctrl.on_altitude(stamp, z)
        out.append(ctrl.step(stamp, points))
    return out


def settle_into_landing(ctrl) -> int:
    """Servo on a perfect view until the final approach starts; return the time in ms."""
    decisions = run(ctrl, 0, 2.0, view(), 1.0)
    first = next(i for i, d in enumerate(decisions) if d.phase == "landing")
    return round((first + 1) * 1000 / 30)


def test_without_altitude_it_holds_still_and_says_why():
    ctrl = controller()
    d = ctrl.step(0, view())
    assert d.phase == "searching" and np.all(d.v_body == 0) and "altitude" in d.reason


def test_searching_holds_then_climbs_slowly_up_to_a_bound():
    p = LandingParams()
    ctrl = controller()
    early = run(ctrl, 0, 0.9 * p.search_hold_s, None, 2.0)
    assert all(d.phase == "searching" and np.all(d.v_body == 0) for d in early)
    later = run(ctrl, 1000, 1.0, None, 2.0)
    assert later[-1].v_body[2] == pytest.approx(p.search_climb_mps)
    assert np.all(later[-1].v_body[[0, 1, 3]] == 0)
    top = run(ctrl, 2000, 0.5, None, p.search_max_altitude_m)
    assert np.all(top[-1].v_body == 0)


def test_a_track_starts_servoing_towards_the_reference():
    ctrl = controller()
    d = run(ctrl, 0, 0.1, view(x=0.2, z=2.0), 2.0)[-1]
    assert d.phase == "servoing"
    assert d.v_body[0] < 0 and d.v_body[2] < 0  # back towards the pad and down to 1 m
    assert d.error_norm > 0 and np.isfinite(d.gain)


def test_final_approach_waits_for_the_dwell_in_message_time():
    p = LandingParams()
    # 100 messages 1 ms apart: plenty of messages, far less than the dwell time
    ctrl = controller()
    decisions = run(ctrl, 0, 0.1, view(), 1.0, rate_hz=1000.0)
    assert all(d.phase == "servoing" for d in decisions)
    # at 30 Hz it starts once the (filtered) error has been low for dwell_s
    t_ms = settle_into_landing(controller())
    assert p.dwell_s * 1000 <= t_ms <= (p.dwell_s + 0.1) * 1000


def test_a_large_error_never_starts_the_final_approach():
    ctrl = controller()
    decisions = run(ctrl, 0, 3.0, view(x=0.1), 1.0)  # 10 cm off, frozen view
    assert all(d.phase == "servoing" for d in decisions)


def test_final_approach_descends_while_servoing_against_the_rescaled_reference():
    p = LandingParams()
    ctrl = controller()
    t = settle_into_landing(ctrl)
    high = p.settle_altitude_m + p.settle_slowdown_m + 0.05  # above the slow-down band
    d = run(ctrl, t, 0.2, view(z=high), high)[-1]  # centred
    assert d.phase == "landing"
    assert d.v_body[2] == pytest.approx(-p.descent_speed_mps)
    assert np.allclose(d.v_body[[0, 1, 3]], 0.0, atol=0.01)
    d = run(ctrl, t + 200, 0.1, view(x=0.02, z=high), high)[-1]  # 2 cm forward of the pad
    assert d.v_body[0] < -0.01 and d.v_body[2] == pytest.approx(-p.descent_speed_mps)
    # into the settle height the descent slows down, to a quarter at most
    mid = p.settle_altitude_m + 0.5 * p.settle_slowdown_m
    d = run(ctrl, t + 300, 0.1, view(z=mid), mid)[-1]
    assert d.v_body[2] == pytest.approx(-0.5 * p.descent_speed_mps)


def test_descent_pauses_while_the_error_is_large():
    ctrl = controller()
    t = settle_into_landing(ctrl)
    d = run(ctrl, t, 0.1, view(x=0.15, z=0.8), 0.8)[-1]
    assert d.phase == "landing" and d.v_body[2] == 0.0


def test_land_is_issued_once_at_the_land_altitude():
    p = LandingParams()
    ctrl = controller()
    t = settle_into_landing(ctrl)
    low = 0.9 * p.land_altitude_m
    decisions = run(ctrl, t, 0.5, view(z=low), low)
    assert decisions[0].land and decisions[0].phase == "landed"
    assert not any(d.land for d in decisions[1:])
    assert all(d.phase == "landed" and np.all(d.v_body == 0) for d in decisions)
    assert ctrl.events == ["searching->servoing", "servoing->landing", "landing->landed"]


def test_track_lost_high_in_the_final_approach_aborts_climbs_then_searches():
    p = LandingParams()
    ctrl = controller()
    t = settle_into_landing(ctrl)
    z = p.blind_altitude_m + 0.2
    climbing = run(ctrl, t, 0.9 * p.abort_climb_s, None, z)
    assert all(d.phase == "aborted" for d in climbing)
    assert climbing[-1].v_body[2] == pytest.approx(p.abort_climb_mps)
    assert np.all(climbing[-1].v_body[[0, 1, 3]] == 0)
    after = run(ctrl, t + round(1000 * p.abort_climb_s) + 100, 0.2, None, z + 0.5)
    assert after[-1].phase == "searching"
    assert "landing->aborted" in ctrl.events and "aborted->searching" in ctrl.events


def test_track_regained_while_aborting_resumes_servoing():
    p = LandingParams()
    ctrl = controller()
    t = settle_into_landing(ctrl)
    run(ctrl, t, 0.3, None, p.blind_altitude_m + 0.2)
    d = run(ctrl, t + 300, 0.1, view(z=0.9), 0.9)[-1]
    assert d.phase == "servoing"


def test_track_lost_low_over_a_still_pad_lands_at_once():
    # The drone's own land manoeuvre holds its ground position (optical flow) better
    # than a blind descent flown on the 5 Hz speed report.
    p = LandingParams()
    ctrl = controller()
    t = settle_into_landing(ctrl)
    z = 0.5 * (p.blind_altitude_m + p.land_altitude_m)
    blind = run(ctrl, t, 0.3, None, z)
    assert blind[0].land and blind[0].phase == "landed" and "still pad" in blind[0].reason
    assert not any(d.land for d in blind[1:])


def follow_a_gliding_pad(ctrl, t_ms: int) -> int:
    """Servo 8 s at the settle height on a pad kept 5 cm ahead: a pad gliding as fast as
    the drone is commanded to fly (long enough for the pad filter to see it move)."""
    run(ctrl, t_ms, 8.0, view(x=-0.05, z=0.8), 0.8)
    return t_ms + 8000


def test_track_lost_low_over_a_moving_pad_continues_blind_on_its_velocity_then_lands():
    p = LandingParams()
    ctrl = controller()
    t = follow_a_gliding_pad(ctrl, settle_into_landing(ctrl))
    z = 0.5 * (p.blind_altitude_m + p.land_altitude_m)
    blind = run(ctrl, t, 0.3, None, z)
    assert all(d.phase == "landing" and not d.land for d in blind)
    assert blind[-1].v_body[2] == pytest.approx(-p.descent_speed_mps)
    assert blind[-1].v_body[0] > p.blind_min_speed_mps  # after the pad, forward
    d = run(ctrl, t + 300, 0.04, None, 0.9 * p.land_altitude_m)[0]
    assert d.land and d.phase == "landed"


def test_settling_over_a_still_pad_centred_lands_after_the_settle_dwell():
    p = LandingParams()
    ctrl = controller()
    t = settle_into_landing(ctrl)
    z = p.settle_altitude_m - 0.05
    decisions = run(ctrl, t, 1.0, view(z=z), z)
    first = next(i for i, d in enumerate(decisions) if d.land)
    assert all(d.v_body[2] == 0.0 for d in decisions[:first])  # hovering while it settles
    assert p.settle_dwell_s <= first / 30 <= p.settle_dwell_s + 0.1
    assert "settled" in decisions[first].reason


def test_settling_off_target_hovers_until_the_settle_timeout_then_descends():
    p = LandingParams()
    ctrl = controller()
    t = settle_into_landing(ctrl)
    z = p.settle_altitude_m - 0.05
    off = view(x=0.04, z=z)  # 4 cm off: descending is allowed, landing from here is not
    waiting = run(ctrl, t, 0.9 * p.settle_timeout_s, off, z)
    assert all(d.phase == "landing" and d.v_body[2] == 0.0 and not d.land for d in waiting)
    later = run(ctrl, t + round(1000 * p.settle_timeout_s) + 100, 0.2, off, z)
    assert later[-1].v_body[2] == pytest.approx(-p.descent_speed_mps)


def test_a_yaw_error_keeps_it_from_landing_at_the_settle_height():
    p = LandingParams()
    ctrl = controller()
    t = settle_into_landing(ctrl)
    z = p.settle_altitude_m - 0.05
    turned = view(z=z, yaw=np.radians(3 * p.land_yaw_deg))
    assert not any(d.land for d in run(ctrl, t, 0.9 * p.settle_timeout_s, turned, z))


def test_blind_descent_is_bounded_in_time():
    p = LandingParams()
    ctrl = controller()
    t = follow_a_gliding_pad(ctrl, settle_into_landing(ctrl))  # a still pad lands at once
    z = 0.5 * (p.blind_altitude_m + p.land_altitude_m)
    decisions = run(ctrl, t, p.blind_timeout_s + 0.2, None, z)  # altitude stuck
    assert decisions[-1].phase == "aborted"


def test_track_lost_while_servoing_goes_back_to_searching():
    ctrl = controller()
    run(ctrl, 0, 0.2, view(x=0.1, z=1.5), 1.5)
    d = run(ctrl, 200, 0.1, None, 1.5)[-1]
    assert d.phase == "searching" and np.all(d.v_body == 0)


def test_stale_altitude_holds_still():
    p = LandingParams()
    ctrl = controller()
    ctrl.on_altitude(0, 1.5)
    ctrl.step(0, view(x=0.1, z=1.5))
    d = ctrl.step(round((p.altitude_timeout_s + 0.1) * 1e9), view(x=0.1, z=1.5))
    assert np.all(d.v_body == 0) and "altitude" in d.reason


def test_half_turned_labels_servo_to_the_nearer_symmetric_reference():
    # Yawed 150° from the asked orientation with the pad's labels: the controller turns
    # 30° towards the half-turn reference instead of 150° the long way.
    ctrl = controller()
    d = run(ctrl, 0, 0.1, view(z=1.0, yaw=np.radians(150)), 1.0)[-1]
    assert d.v_body[3] > 0  # CCW, towards 180°
    d2 = run(controller(), 0, 0.1, view(z=1.0, yaw=np.radians(30)), 1.0)[-1]
    assert d2.v_body[3] < 0  # CW back to 0°
    assert abs(d.v_body[3]) == pytest.approx(abs(d2.v_body[3]), rel=0.05)


def test_bad_input_is_rejected_by_name():
    ctrl = controller()
    with pytest.raises(ValueError, match="z_m"):
        ctrl.on_altitude(0, float("nan"))
    ctrl.on_altitude(0, 1.0)
    with pytest.raises(ValueError, match="points_xy"):
        ctrl.step(0, np.zeros((11, 2)))
    with pytest.raises(ValueError, match="land_altitude_m"):
        LandingParams(land_altitude_m=0.8, blind_altitude_m=0.6)
    with pytest.raises(ValueError, match="land_error"):
        LandingParams(land_error=0.0)
    with pytest.raises(ValueError, match="land_offset_m"):
        LandingParams(land_offset_m=-0.01)


def test_a_track_lost_over_a_moving_pad_is_searched_for_along_its_velocity():
    p = LandingParams()
    ctrl = controller()
    t = follow_a_gliding_pad(ctrl, 0)  # servoing on a pad that keeps 5 cm ahead
    assert ctrl.phase == "servoing"
    lost = run(ctrl, t, p.search_follow_s - 0.1, None, 0.8)
    assert all(d.phase == "searching" and d.v_body[0] > p.blind_min_speed_mps for d in lost)
    assert "after the pad" in lost[-1].reason
    later = run(ctrl, t + round(1000 * p.search_follow_s) + 100, 0.2, None, 0.8)
    assert np.all(later[-1].v_body[:2] == 0)  # the estimate is stale: plain search
