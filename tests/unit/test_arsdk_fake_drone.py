"""The fake Bebop's vehicle: the simulator's state reported in ARSDK conventions."""

import math

import numpy as np
import pytest

from services.bebop_bridge.arsdk import commands as cmds
from services.fake_bebop.drone import Scene, SimulatedBebop


def fly(v: SimulatedBebop, seconds: float, dt: float = 0.02) -> None:
    for _ in range(round(seconds / dt)):
        v.step(dt)


def airborne(yaw_rad: float = 0.7) -> SimulatedBebop:
    v = SimulatedBebop(Scene(start_yaw_rad=yaw_rad), render=False)
    v.takeoff()
    fly(v, 3.0)
    assert v.flying_state is cmds.FlyingState.HOVERING
    return v


def test_landed_drone_reports_zero_altitude_and_full_battery():
    t = SimulatedBebop(render=False).telemetry()
    assert t.flying_state is cmds.FlyingState.LANDED
    assert t.altitude_m == 0.0 and t.battery_percent == 100


def test_ned_speed_and_yaw_convert_back_to_the_simulators_body_velocity():
    v = airborne()
    v.pcmd(1, 20, 30, 0, 0)  # right and forward
    fly(v, 2.0)
    t = v.telemetry()
    body = cmds.speed_body_flu(cmds.SpeedEvent(t.north_mps, t.east_mps, t.down_mps), t.yaw_rad)
    assert np.allclose(body, v.world.drone.velocity_body_xy(), atol=1e-9)
    assert body[0] > 0.3 and body[1] < -0.2  # forward, and right is -y in FLU
    assert t.pitch_rad < 0 and t.roll_rad > 0  # aerospace: nose down, right side down
    assert t.yaw_rad == pytest.approx(-v.world.drone.state.yaw_rad)


def test_pcmd_gaz_climbs_and_altitude_is_above_take_off():
    v = airborne()
    z0 = v.telemetry().altitude_m
    v.pcmd(0, 0, 0, 0, 50)
    fly(v, 1.0)
    t = v.telemetry()
    assert t.altitude_m > z0 + 0.3 and t.down_mps < -0.3
    gear = v.world.drone.params.gear_height_m
    assert t.altitude_m == pytest.approx(v.world.drone.state.position_m[2] - gear)


def test_emergency_drops_the_drone_and_reports_emergency_then_landed():
    v = airborne()
    v.emergency()
    assert v.flying_state is cmds.FlyingState.EMERGENCY
    assert v.telemetry().altitude_m == 0.0
    v.takeoff()  # refused while the motors are cut
    fly(v, 1.2)
    assert v.flying_state is cmds.FlyingState.LANDED


def test_settings_are_clamped_to_the_bebop_2_ranges():
    v = SimulatedBebop(render=False)
    lim = v.set_limits(max_tilt_deg=80.0, max_vertical_speed_mps=0.1, max_rotation_speed_dps=90.0)
    assert math.degrees(lim.max_tilt_rad) == pytest.approx(35.0)
    assert lim.max_vertical_speed_mps == pytest.approx(0.5)
    assert math.degrees(lim.max_yaw_rate_radps) == pytest.approx(90.0)


def test_rendered_camera_shows_the_pad_from_above_after_take_off():
    v = SimulatedBebop(Scene(start_xy_m=(0.0, 0.0), background="flat"), render=True)
    v.takeoff()
    fly(v, 3.0)
    image = v.camera_image(0)
    assert image.shape == (480, 856) and image.dtype == np.uint8
    # The pad's bright ring and H sit at the image centre over a flat grey ground.
    centre = image[200:280, 388:468].astype(float)
    assert centre.std() > 20.0
