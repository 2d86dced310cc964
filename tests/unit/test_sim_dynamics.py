import numpy as np
import pytest

from helipad.pcmd import HOVER, Pcmd
from helipad.sim.dynamics import Drone, DroneParams, DroneState
from helipad.sim.sensors import AltitudeSensor, SensorParams, SpeedSensor


def fly(drone: Drone, pcmd: Pcmd, seconds: float, wind=(0.0, 0.0), dt=1 / 240) -> None:
    drone.command(pcmd)
    for _ in range(round(seconds / dt)):
        drone.step(dt, wind)


def airborne(yaw: float = 0.0) -> Drone:
    return Drone(DroneState(np.array([0.0, 0.0, 2.0]), yaw_rad=yaw))


def test_positive_pitch_flies_forward_to_the_drag_limited_speed():
    d = airborne()
    fly(d, Pcmd(1, 0, 20, 0, 0), 15.0)
    p = d.params
    tilt = 0.2 * p.limits.max_tilt_rad
    v_inf = 9.81 * np.tan(tilt) / p.drag_per_s
    assert d.state.velocity_mps[0] == pytest.approx(v_inf, rel=0.02)
    assert abs(d.state.velocity_mps[1]) < 1e-9


def test_pitch_step_response_is_first_order_in_velocity():
    d = airborne()
    fly(d, Pcmd(1, 0, 20, 0, 0), 1.0 / d.params.drag_per_s)  # one velocity time constant
    v_inf = 9.81 * np.tan(0.2 * d.params.limits.max_tilt_rad) / d.params.drag_per_s
    # ~63 % of the final speed after one drag time constant (a little less: the tilt lag)
    assert 0.55 * v_inf < d.state.velocity_mps[0] < 0.64 * v_inf


def test_positive_roll_flies_right_which_is_minus_y():
    d = airborne()
    fly(d, Pcmd(1, 30, 0, 0, 0), 2.0)
    assert d.state.velocity_mps[1] < -0.1 and abs(d.state.velocity_mps[0]) < 1e-9


def test_body_axes_turn_with_yaw():
    d = airborne(yaw=np.pi / 2)  # nose towards world +y
    fly(d, Pcmd(1, 0, 30, 0, 0), 2.0)
    assert d.state.velocity_mps[1] > 0.1 and abs(d.state.velocity_mps[0]) < 1e-6


def test_positive_yaw_turns_clockwise_at_the_max_rate_fraction():
    d = airborne()
    fly(d, Pcmd(1, 0, 0, 50, 0), 1.0)
    rate = d.state.yaw_rate_radps
    assert rate == pytest.approx(-0.5 * d.params.limits.max_yaw_rate_radps, rel=0.01)


def test_gaz_sets_the_climb_rate_with_a_first_order_lag():
    d = airborne()
    fly(d, Pcmd(1, 0, 0, 0, 50), d.params.vz_tau_s)
    assert d.state.velocity_mps[2] == pytest.approx(0.5 * (1 - np.exp(-1)), rel=0.03)
    fly(d, Pcmd(1, 0, 0, 0, 50), 2.0)
    assert d.state.velocity_mps[2] == pytest.approx(0.5, rel=0.01)


def test_max_tilt_and_max_vertical_speed_bound_the_response():
    d = airborne()
    fly(d, Pcmd(1, 100, 100, 0, -100), 0.5)
    assert abs(d.state.pitch_rad) <= d.params.limits.max_tilt_rad + 1e-12
    assert d.state.velocity_mps[2] >= -d.params.limits.max_vertical_speed_mps - 1e-12


def test_drag_acts_on_air_speed_so_wind_pushes_a_level_drone():
    d = airborne()
    fly(d, Pcmd(1, 0, 0, 0, 0), 20.0, wind=(1.0, 0.0))
    assert d.state.velocity_mps[0] == pytest.approx(1.0, rel=0.01)


def test_hover_flag_brakes_to_a_stop_even_in_wind():
    d = airborne()
    d.state.velocity_mps = np.array([1.0, -0.5, 0.0])
    fly(d, HOVER, 4.0, wind=(0.8, 0.3))
    assert np.linalg.norm(d.state.velocity_mps[:2]) < 0.02
    assert d.state.flying_state == "hovering"


def test_land_descends_at_land_speed_and_ends_landed():
    d = airborne()
    d.land()
    assert d.state.flying_state == "landing"
    for _ in range(240):
        d.step(1 / 240)
    assert d.state.velocity_mps[2] == pytest.approx(-d.params.land_speed_mps, rel=0.02)
    for _ in range(240 * 6):
        d.step(1 / 240)
    assert d.state.flying_state == "landed"
    assert d.state.position_m[2] == d.params.gear_height_m
    assert d.state.touchdown_s == pytest.approx(
        (2.0 - d.params.gear_height_m) / d.params.land_speed_mps + d.params.vz_tau_s, abs=0.1
    )
    fly(d, Pcmd(1, 0, 50, 0, 50), 1.0)  # ignored on the ground
    assert d.state.flying_state == "landed" and np.all(d.state.velocity_mps == 0)


def test_takeoff_climbs_to_the_takeoff_altitude_then_hovers():
    params = DroneParams()
    d = Drone(DroneState(np.array([0.0, 0.0, params.gear_height_m]), flying_state="landed"))
    d.takeoff()
    for _ in range(240 * 5):
        d.step(1 / 240)
    assert d.state.flying_state == "hovering"
    assert d.state.position_m[2] >= params.takeoff_altitude_m


def test_bad_arguments_are_rejected():
    with pytest.raises(ValueError, match="flying_state"):
        Drone(DroneState(np.zeros(3), flying_state="crashed"))
    with pytest.raises(ValueError, match="dt_s"):
        airborne().step(0.0)
    with pytest.raises(ValueError, match="time constants"):
        DroneParams(tilt_tau_s=0.0)


def test_altitude_sensor_reports_at_its_rate_with_its_noise_and_bias():
    sensor = AltitudeSensor(np.random.default_rng(3), SensorParams(5.0, 0.05, 0.1))
    readings, stamps = [], []
    for k in range(60 * 60):  # 60 s polled at 60 Hz
        stamp = k * 1_000_000_000 // 60
        z = sensor.read(stamp, 2.0)
        if z is not None:
            readings.append(z)
            stamps.append(stamp)
    assert len(readings) == pytest.approx(300, abs=1)
    assert np.median(np.diff(stamps)) == pytest.approx(2e8, rel=0.05)
    assert np.mean(readings) == pytest.approx(2.1, abs=0.01)
    assert np.std(readings) == pytest.approx(0.05, rel=0.15)


def test_sensors_are_deterministic_for_a_seed():
    a = SpeedSensor(np.random.default_rng(7))
    b = SpeedSensor(np.random.default_rng(7))
    ra = [a.read(k * 50_000_000, [0.1, 0.2]) for k in range(20)]
    rb = [b.read(k * 50_000_000, [0.1, 0.2]) for k in range(20)]
    assert [x is None for x in ra] == [y is None for y in rb]
    pairs = [(x, y) for x, y in zip(ra, rb, strict=True) if x is not None and y is not None]
    assert all(np.array_equal(x, y) for x, y in pairs)
    with pytest.raises(ValueError, match="rate_hz"):
        SensorParams(rate_hz=0.0)


def test_a_wind_step_pushes_a_hovering_drone_until_the_autopilot_has_caught_up():
    # The autopilot cancels the drag it has estimated, with a lag: a new wind drifts it
    # a few cm, then it holds still again.
    d = airborne()
    fly(d, HOVER, 2.0)  # calm: settled
    start = d.state.position_m[:2].copy()
    fly(d, HOVER, 0.5, wind=(1.0, 0.0))
    assert d.state.velocity_mps[0] > 0.02  # pushed downwind
    fly(d, HOVER, 5.0, wind=(1.0, 0.0))
    assert np.linalg.norm(d.state.velocity_mps[:2]) < 0.01
    drift_m = d.state.position_m[0] - start[0]
    assert 0.02 < drift_m < 0.5
    # with an instantaneous estimate only the tilt lag lets it drift
    fast = Drone(DroneState(np.array([0.0, 0.0, 2.0])), DroneParams(autopilot_drag_tau_s=1e-3))
    fly(fast, HOVER, 2.0)
    before = fast.state.position_m[0]
    fly(fast, HOVER, 5.5, wind=(1.0, 0.0))
    assert abs(fast.state.position_m[0] - before) < drift_m / 3
