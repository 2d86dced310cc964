import numpy as np
import pytest

from helipad.camera import BEBOP2
from helipad.geometry import PadPose, wrap_angle
from helipad.pad import PAPER
from helipad.sim.dynamics import DroneState
from helipad.sim.scenarios import SCENARIOS, get_scenario, pad_fully_in_view, sample_trial
from helipad.sim.world import PadMotion, Wind, WindParams, World


def test_pad_glides_at_its_velocity():
    m = PadMotion(PadPose(1.0, -1.0, 0.2), (0.3, -0.1), 0.05)
    p = m.pose_at(10.0)
    assert (p.x_m, p.y_m) == pytest.approx((4.0, -2.0))
    assert p.yaw_rad == pytest.approx(0.7)


def test_wind_gusts_are_capped_and_have_the_asked_spread():
    wind = Wind(
        WindParams((1.0, 0.0), gust_sigma_mps=0.5, gust_tau_s=1.0, max_speed_mps=2.0),
        np.random.default_rng(5),
    )
    samples = np.array([wind.advance(0.05) for _ in range(20_000)])
    speeds = np.hypot(samples[:, 0], samples[:, 1])
    assert speeds.max() <= 2.0 + 1e-9
    assert np.mean(samples[:, 0]) == pytest.approx(1.0, abs=0.1)
    assert np.std(samples[:, 1]) == pytest.approx(0.5, rel=0.2)


def test_world_camera_follows_the_drone_and_its_mount():
    from helipad.ibvs import CameraMount

    world = World(
        DroneState(np.array([1.0, 2.0, 3.0]), yaw_rad=np.pi / 2),
        PadMotion(),
        WindParams(),
        np.random.default_rng(0),
        mount=CameraMount(offset_m=(0.1, 0.0, 0.0), yaw_rad=0.1),
    )
    cam = world.camera_pose()
    assert (cam.x_m, cam.y_m, cam.z_m) == pytest.approx((1.0, 2.1, 3.0))  # nose points +y
    assert cam.yaw_rad == pytest.approx(np.pi / 2 + 0.1)
    assert cam.roll_rad == 0.0 and cam.pitch_rad == 0.0  # stabilised nadir camera


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_every_trial_starts_in_its_scenarios_height_with_the_pad_in_view_and_yaw_range(name):
    sc = get_scenario(name)
    lo, hi = (8.0, 12.0) if name == "high" else (2.0, 5.0)
    assert sc.start_altitude_m == (lo, hi)
    for seed in range(15):
        s = sample_trial(sc, seed, PAPER)
        assert lo <= s.start.z_m <= hi
        assert pad_fully_in_view(BEBOP2, s.start, s.pad.start, PAPER)
        rel = wrap_angle(s.start.yaw_rad - s.pad.start.yaw_rad - s.asked_yaw_rad)
        assert abs(rel) <= sc.yaw_offset_rad + 1e-9
        speed = float(np.hypot(*s.pad.velocity_mps))
        assert sc.pad_speed_mps[0] - 1e-9 <= speed <= sc.pad_speed_mps[1] + 1e-9


def test_high_starts_8_to_12_m_up_anywhere_in_view_at_any_yaw_over_a_still_pad():
    sc = get_scenario("high")
    draws = [sample_trial(sc, seed, PAPER) for seed in range(60)]
    z = np.array([s.start.z_m for s in draws])
    assert z.min() >= 8.0 and z.max() <= 12.0 and z.max() - z.min() > 3.0  # the whole range
    rel = np.array([wrap_angle(s.start.yaw_rad - s.pad.start.yaw_rad) for s in draws])
    assert np.abs(rel).max() > 0.9 * np.pi and np.any(rel > 0) and np.any(rel < 0)  # any yaw
    off = np.array([np.hypot(s.start.x_m, s.start.y_m) for s in draws])
    assert off.max() > 3.0  # the pad far off the image centre, not only below
    for s in draws:
        assert pad_fully_in_view(BEBOP2, s.start, s.pad.start, PAPER)
        assert s.pad.velocity_mps == (0.0, 0.0) and s.wind.mean_mps == (0.0, 0.0)
    assert sample_trial(sc, 3, PAPER) == draws[3]  # seeded


def test_trials_are_deterministic_for_a_seed_and_differ_between_seeds():
    a = sample_trial(get_scenario("full"), 7, PAPER)
    b = sample_trial(get_scenario("full"), 7, PAPER)
    c = sample_trial(get_scenario("full"), 8, PAPER)
    assert a == b
    assert a.start != c.start


def test_scenarios_say_what_they_randomise():
    assert get_scenario("moving").pad_speed_mps == (0.3, 0.3)
    assert get_scenario("wind").wind_max_mps == 2.0
    assert get_scenario("full").pad_speed_mps[1] == 0.5
    assert get_scenario("static", pad_speed_mps=0.2).pad_speed_mps == (0.2, 0.2)
    with pytest.raises(ValueError, match="unknown scenario"):
        get_scenario("storm")
    with pytest.raises(ValueError, match="pad_speed_mps"):
        get_scenario("moving", pad_speed_mps=0.9)


def test_the_simulated_drone_carries_the_bebops_nose_camera_and_truth_gives_both_poses():
    from helipad.geometry import CameraPose
    from helipad.ibvs import BEBOP2_MOUNT
    from helipad.sim.world import drone_pose_for_camera

    world = World(
        DroneState(np.array([1.0, 2.0, 3.0]), yaw_rad=np.pi / 2),
        PadMotion(),
        WindParams(),
        np.random.default_rng(0),
    )
    assert world.mount == BEBOP2_MOUNT
    truth = world.truth()
    assert (truth.drone.x_m, truth.drone.y_m) == pytest.approx((1.0, 2.0))
    assert (truth.camera.x_m, truth.camera.y_m) == pytest.approx((1.0, 2.1))  # nose to +y
    back = drone_pose_for_camera(CameraPose(1.0, 2.1, 3.0, np.pi / 2), BEBOP2_MOUNT)
    assert (back.x_m, back.y_m, back.yaw_rad) == pytest.approx((1.0, 2.0, np.pi / 2))
