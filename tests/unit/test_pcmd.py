import numpy as np
import pytest

from helipad.pcmd import (
    HOVER,
    Pcmd,
    PcmdLimits,
    VelocityLoop,
    VelocityMapParams,
    velocity_to_pcmd,
)
from helipad.sim.dynamics import Drone, DroneState

# Feed-forward only (no measured speed), so each sign is the command's own.
FF = VelocityMapParams()


def test_forward_is_positive_pitch():
    p = velocity_to_pcmd([0.5, 0, 0, 0], FF)
    assert p.flag == 1 and p.pitch > 0 and p.roll == 0 and p.yaw == 0 and p.gaz == 0


def test_left_is_negative_roll_right_is_positive_roll():
    assert velocity_to_pcmd([0, 0.5, 0, 0], FF).roll < 0  # vy > 0 is left in FLU
    assert velocity_to_pcmd([0, -0.5, 0, 0], FF).roll > 0


def test_counter_clockwise_yaw_rate_is_negative_pcmd_yaw():
    assert velocity_to_pcmd([0, 0, 0, 0.5], FF).yaw < 0
    assert velocity_to_pcmd([0, 0, 0, -0.5], FF).yaw > 0


def test_up_is_positive_gaz_scaled_by_max_vertical_speed():
    assert velocity_to_pcmd([0, 0, 0.5, 0], FF).gaz == 50  # 0.5 of 1 m/s
    assert velocity_to_pcmd([0, 0, -0.25, 0], FF).gaz == -25


def test_yaw_is_a_percentage_of_max_yaw_rate():
    lim = PcmdLimits()
    assert velocity_to_pcmd([0, 0, 0, -0.5 * lim.max_yaw_rate_radps], FF).yaw == 50


def test_feed_forward_tilt_balances_drag_at_the_commanded_speed():
    v = 1.0
    p = velocity_to_pcmd([v, 0, 0, 0], FF)
    tilt = p.pitch / 100 * FF.limits.max_tilt_rad
    assert 9.81 * np.tan(tilt) == pytest.approx(FF.drag_per_s * v, rel=0.05)


def test_everything_is_clipped_to_plus_minus_100():
    p = velocity_to_pcmd([50.0, -50.0, 10.0, -20.0], FF)
    assert (p.pitch, p.roll, p.gaz, p.yaw) == (100, 100, 100, 100)


def test_speed_loop_pushes_against_a_speed_error():
    slow = velocity_to_pcmd([0.5, 0, 0, 0], FF, measured_velocity_b=[0.0, 0.0])
    fast = velocity_to_pcmd([0.5, 0, 0, 0], FF, measured_velocity_b=[1.0, 0.0])
    assert slow.pitch > velocity_to_pcmd([0.5, 0, 0, 0], FF).pitch > fast.pitch


def test_deadband_sends_hover_when_asked_to_stay_still():
    params = VelocityMapParams(deadband_mps=0.02)
    assert velocity_to_pcmd([0.01, 0.0, 0.2, 0.0], params, measured_velocity_b=[0.0, 0.0]).flag == 0
    assert velocity_to_pcmd([0.1, 0.0, 0.0, 0.0], params, measured_velocity_b=[0, 0]).flag == 1


def test_velocity_loop_holds_the_commanded_speed_in_a_steady_wind():
    drone = Drone(DroneState(np.array([0.0, 0.0, 2.0])))
    loop = VelocityLoop()
    wind = np.array([0.0, 1.0])  # 1 m/s from the right, pushing the drone left
    for _ in range(20 * 10):  # 10 s at the 20 Hz PCMD rate
        drone.command(loop.update([0.3, 0.0, 0.0, 0.0], drone.velocity_body_xy(), 0.05))
        for _ in range(12):
            drone.step(0.05 / 12, wind)
    v = drone.velocity_body_xy()
    assert v[0] == pytest.approx(0.3, abs=0.02)
    assert abs(v[1]) < 0.02


@pytest.mark.parametrize(
    ("value", "match"),
    [
        ([0.0, 0.0, 0.0], "v_body"),
        ([0.0, float("nan"), 0.0, 0.0], "v_body"),
    ],
)
def test_bad_command_is_rejected(value, match):
    with pytest.raises(ValueError, match=match):
        velocity_to_pcmd(value)


def test_bad_pcmd_values_are_rejected():
    with pytest.raises(ValueError, match="roll"):
        Pcmd(1, 101, 0, 0, 0)
    with pytest.raises(ValueError, match="flag"):
        Pcmd(2, 0, 0, 0, 0)
    with pytest.raises(ValueError, match="measured_velocity_b"):
        velocity_to_pcmd([0, 0, 0, 0], measured_velocity_b=[0.0])
    assert HOVER.flag == 0
