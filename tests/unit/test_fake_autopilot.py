"""The fake autopilot's PX4 semantics (``Px4Vehicle``, no sockets, time passed in) and the
shared MAVLink conventions (``services.bebop_bridge.mavproto``)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from services.bebop_bridge import mavproto as mp
from services.bebop_bridge.mavproto import mav
from services.fake_autopilot.vehicle import AutopilotParams, Px4Vehicle

DT = 0.01


def _vehicle(**params: object) -> Px4Vehicle:
    return Px4Vehicle(params=AutopilotParams(**params), render=False)  # type: ignore[arg-type]


def _fly(v: Px4Vehicle, t: float, seconds: float, each=None) -> float:
    for _ in range(round(seconds / DT)):
        t += DT
        if each is not None:
            each(t)
        v.step(DT, t)
    return t


def _setpoint(
    vx: float = 0.0, *, frame: int = mav.MAV_FRAME_BODY_NED, mask: int = mp.VELOCITY_YAW_RATE_MASK
) -> SimpleNamespace:
    return SimpleNamespace(
        coordinate_frame=frame, type_mask=mask, vx=vx, vy=0.0, vz=0.0, yaw_rate=0.0
    )


def _airborne(v: Px4Vehicle) -> float:
    assert v.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, (1, 0, 0, 0, 0, 0, 0), 0.0) == 0
    assert v.command(mav.MAV_CMD_NAV_TAKEOFF, (0,) * 6 + (math.nan,), 0.0) == 0
    t = _fly(v, 0.0, 6.0)
    assert v.mode == mp.PX4_HOLD and v.flying_state == "hovering"
    return t


def _set_mode(v: Px4Vehicle, mode: mp.Px4Mode, t: float) -> int:
    return v.command(
        mav.MAV_CMD_DO_SET_MODE,
        (mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode.main, mode.sub, 0, 0, 0, 0),
        t,
    )


def test_px4_custom_mode_round_trips_and_names() -> None:
    assert mp.PX4_OFFBOARD.custom_mode == 6 << 16
    assert mp.Px4Mode.from_custom_mode(mp.PX4_HOLD.custom_mode) == mp.PX4_HOLD
    assert mp.PX4_PRECLAND.name == "AUTO.PRECLAND" and mp.PX4_OFFBOARD.name == "OFFBOARD"


def test_body_flu_to_frd_flips_y_z_and_yaw_rate() -> None:
    assert mp.flu_to_frd([1, 2, 3, 0.5]).tolist() == [1, -2, -3, -0.5]
    assert mp.is_velocity_setpoint(mp.VELOCITY_YAW_RATE_MASK)
    assert not mp.is_velocity_setpoint(0)  # a position setpoint too
    assert not mp.is_velocity_setpoint(
        mp.VELOCITY_YAW_RATE_MASK | mav.POSITION_TARGET_TYPEMASK_VX_IGNORE
    )


@pytest.mark.parametrize(
    "good",
    [
        "udp:127.0.0.1:14540",
        "udpin:0.0.0.0:14550",
        "tcp:10.0.0.2:5760",
        "/dev/ttyACM0,921600",
        "/dev/ttyS1",
    ],
)
def test_connect_strings_are_checked(good: str) -> None:
    assert mp.parse_connect(good) == good


@pytest.mark.parametrize(
    "bad", ["", "udp:14540", "udp:host:99999", "http://x", "tcp:h:p", "/dev/ttyUSB0,fast"]
)
def test_bad_connect_strings_are_one_line_errors(bad: str) -> None:
    with pytest.raises(ValueError, match="connect"):
        mp.parse_connect(bad)


def test_target_fix_puts_the_pad_where_the_camera_sees_it() -> None:
    # Right of the image centre = body right (+y FRD); below it = behind (-x).
    fix = mp.target_fix([0.1, 0.2], 2.0)
    assert fix.body_frd_m == pytest.approx([-0.4, 0.2, 2.0])
    assert fix.angle_x_rad == pytest.approx(math.atan(0.1))
    assert fix.distance_m == pytest.approx(2.0 * math.sqrt(1.05))
    # Heading east (yaw +90 deg NED): body forward is east.
    assert mp.body_to_ned([1.0, 0.0, 0.0], math.pi / 2) == pytest.approx([0.0, 1.0, 0.0])
    with pytest.raises(ValueError):
        mp.target_fix([math.nan, 0.0], 2.0)


def test_arming_takeoff_and_disarm_results_follow_px4() -> None:
    v = _vehicle()
    takeoff = (0,) * 6 + (math.nan,)
    assert v.command(mav.MAV_CMD_NAV_TAKEOFF, takeoff, 0.0) == mav.MAV_RESULT_TEMPORARILY_REJECTED
    assert v.command(12345, (0,) * 7, 0.0) == mav.MAV_RESULT_UNSUPPORTED
    t = _airborne(v)
    disarm = (0, 0, 0, 0, 0, 0, 0)
    assert v.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, disarm, t) == mav.MAV_RESULT_DENIED
    reboot = (1, 0, 0, 0, 0, 0, 0)
    assert v.command(mav.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, reboot, t) == mav.MAV_RESULT_DENIED
    forced = (0, mp.FORCE_DISARM, 0, 0, 0, 0, 0)
    assert v.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, forced, t) == mav.MAV_RESULT_ACCEPTED
    assert not v.armed and v.flying_state == "landed"


def test_offboard_is_refused_without_a_setpoint_stream_and_accepted_with_one() -> None:
    v = _vehicle()
    t = _airborne(v)
    assert _set_mode(v, mp.PX4_OFFBOARD, t) == mav.MAV_RESULT_TEMPORARILY_REJECTED
    assert v.mode == mp.PX4_HOLD
    assert v.on_setpoint(_setpoint(0.3), t)
    assert _set_mode(v, mp.PX4_OFFBOARD, t) == mav.MAV_RESULT_ACCEPTED
    assert _set_mode(v, mp.Px4Mode(99), t) == mav.MAV_RESULT_UNSUPPORTED


def test_offboard_flies_the_setpoint_then_holds_half_a_second_after_the_stream_stops() -> None:
    v = _vehicle()
    t = _airborne(v)
    v.on_setpoint(_setpoint(0.4), t)
    _set_mode(v, mp.PX4_OFFBOARD, t)
    x0 = v.position_ned()[0]
    t = _fly(v, t, 2.0, each=lambda now: v.on_setpoint(_setpoint(0.4), now))
    assert v.mode == mp.PX4_OFFBOARD
    # Heading (start yaw 0.2 rad CCW = -0.2 NED) is mostly north: it moved forward.
    assert v.position_ned()[0] - x0 > 0.3
    last = t
    t = _fly(v, t, 1.0)
    assert v.mode == mp.PX4_HOLD
    when, reason = v.events.failsafes[-1]
    assert "hold" in reason and 0.5 <= when - last <= 0.5 + 2 * DT
    speed = float(np.hypot(*v.velocity_ned()[:2]))
    t = _fly(v, t, 2.0)
    assert float(np.hypot(*v.velocity_ned()[:2])) < min(speed, 0.1)  # braked, holding


def test_offboard_loss_can_land_instead() -> None:
    v = _vehicle(offboard_loss_action="land")
    t = _airborne(v)
    v.on_setpoint(_setpoint(), t)
    _set_mode(v, mp.PX4_OFFBOARD, t)
    _fly(v, t, 8.0)
    assert v.events.failsafes and v.flying_state == "landed"


def test_setpoints_in_other_frames_or_with_positions_are_ignored() -> None:
    v = _vehicle()
    assert not v.on_setpoint(_setpoint(frame=mav.MAV_FRAME_GLOBAL), 0.0)
    assert not v.on_setpoint(_setpoint(mask=0), 0.0)
    bad = _setpoint()
    bad.vx = math.nan
    assert not v.on_setpoint(bad, 0.0)
    assert v.setpoint is None


def test_precision_landing_follows_landing_target_to_touchdown() -> None:
    v = _vehicle()
    t = _airborne(v)
    goal = np.array([0.6, -0.4, 0.0])
    msg = SimpleNamespace(
        position_valid=1, frame=mav.MAV_FRAME_LOCAL_NED, x=goal[0], y=goal[1], z=goal[2]
    )
    assert v.command(mav.MAV_CMD_NAV_LAND, (0, 2, 0, 0, 0, 0, 0), t) == mav.MAV_RESULT_ACCEPTED
    assert v.mode == mp.PX4_PRECLAND
    _fly(v, t, 15.0, each=lambda now: v.on_landing_target(msg, now))
    assert v.flying_state == "landed"
    assert float(np.hypot(*(v.position_ned()[:2] - goal[:2]))) < 0.1
    body = SimpleNamespace(position_valid=1, frame=mav.MAV_FRAME_BODY_FRD, x=0, y=0, z=1)
    assert not v.on_landing_target(body, t)  # PX4 takes LOCAL_NED positions only


def test_precision_landing_without_a_target_falls_back_to_a_normal_landing() -> None:
    v = _vehicle(pld_srch_tout_s=1.0)
    t = _airborne(v)
    v.command(mav.MAV_CMD_NAV_LAND, (0, 2, 0, 0, 0, 0, 0), t)
    _fly(v, t, 8.0)
    assert any("normal landing" in r for _, r in v.events.failsafes)
    assert v.flying_state == "landed"


def test_a_reboot_forgets_the_streams_and_holds() -> None:
    v = _vehicle()
    t = _airborne(v)
    v.on_setpoint(_setpoint(0.5), t)
    _set_mode(v, mp.PX4_OFFBOARD, t)
    v.reboot(t)
    assert v.mode == mp.PX4_HOLD and v.setpoint is None
    assert _set_mode(v, mp.PX4_OFFBOARD, t) == mav.MAV_RESULT_TEMPORARILY_REJECTED


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(ValueError, match="offboard_loss_action"):
        AutopilotParams(offboard_loss_action="crash")
    with pytest.raises(ValueError, match="system_id"):
        AutopilotParams(system_id=0)
