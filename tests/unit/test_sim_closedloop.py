"""Closed-loop landings: a handful per scenario, fixed seeds.

Most use ORACLE features (projected true corners) so the control law,
landing logic, PCMD mapping and dynamics are exercised in well under a second
per trial; one flies the real vision chain (renderer -> detector -> tracker).
"""

import numpy as np
import pytest

from helipad.evaluate import POS_TOL_M, YAW_TOL_DEG, run_one
from helipad.pad import PAPER
from helipad.sim.closedloop import TICK_HZ, oracle_factory, run_trial, tick_stamp_ns
from helipad.sim.scenarios import get_scenario, sample_trial

SEEDS = (500, 501)


@pytest.mark.parametrize("scenario", ["static", "moving", "wind", "lowlight", "sonar-noise"])
def test_oracle_trials_land_precisely(scenario):
    for seed in SEEDS:
        r = run_one(scenario, seed, perception="oracle")
        assert r.landed, (scenario, seed, r.events)
        assert r.success(POS_TOL_M, YAW_TOL_DEG), (scenario, seed, r.pos_err_m, r.yaw_err_deg)
        assert r.events[0] == "searching->servoing" and r.events[-1] == "landing->landed"


def test_oracle_high_scenario_trial_lands_from_8_to_12_m():
    r = run_one("high", 500, perception="oracle")
    assert r.series["z_m"][0] >= 7.9, r.series["z_m"][0]  # the drone's centre, camera at 8-12 m
    assert r.success(POS_TOL_M, YAW_TOL_DEG), (r.pos_err_m, r.yaw_err_deg, r.events)


def test_oracle_full_scenario_trial_lands():
    r = run_one("full", 502, perception="oracle")
    assert r.success(POS_TOL_M, YAW_TOL_DEG), (r.pos_err_m, r.yaw_err_deg, r.events)


def test_a_trial_is_deterministic_for_its_seed():
    a = run_one("wind", 503, perception="oracle")
    b = run_one("wind", 503, perception="oracle")
    assert a.pos_err_m == b.pos_err_m and a.touchdown_s == b.touchdown_s
    assert a.series["error_norm"][:100] == b.series["error_norm"][:100]


def test_paper_law_trails_a_moving_pad_unless_the_landing_feeds_its_velocity_forward():
    from helipad.pad_estimate import PadFilterParams
    from helipad.servo_settings import ServoSettings
    from helipad.sim.closedloop import loop_params_from

    setup = sample_trial(get_scenario("moving"), 504, PAPER)

    def fly(law: str, feed_forward: bool):
        no_ff = PadFilterParams(feed_forward_min_speed_mps=10.0)  # never fed forward
        lp = loop_params_from(
            ServoSettings(law=law), pad_filter=PadFilterParams() if feed_forward else no_ff
        )
        return run_trial(setup, PAPER, oracle_factory, lp)

    # Servo alone: constant gain, no integral, the error never gets below the land
    # threshold (lag v/λ); ours' integral catches the pad up.
    paper = fly("paper", feed_forward=False)
    assert not paper.success()
    assert np.all(np.array(paper.series["pos_err_m"][-150:]) > 0.1)
    assert fly("ours", feed_forward=False).success()
    # The landing's own estimate of the pad's velocity, fed forward, carries either law.
    assert fly("paper", feed_forward=True).success()
    assert fly("ours", feed_forward=True).success()


def test_error_norm_decreases_and_touchdown_is_recorded():
    setup = sample_trial(get_scenario("static"), 505, PAPER)
    r = run_trial(setup, PAPER, oracle_factory)
    err = np.array(r.series["error_norm"])
    phase = np.array(r.series["phase"])
    servo = err[phase == 1]
    assert servo[0] > 5 * np.nanmin(servo)
    assert r.land_issued_s is not None and r.touchdown_s is not None
    assert r.touchdown_s > r.land_issued_s


def test_message_time_is_integer_nanoseconds_at_the_tick_rate():
    assert tick_stamp_ns(0) == 0
    assert tick_stamp_ns(TICK_HZ) == 1_000_000_000
    assert isinstance(tick_stamp_ns(7), int)


def test_vision_chain_trial_lands_on_a_moving_pad():
    r = run_one("moving", 506, perception="vision")
    assert r.perception == "vision"
    assert r.success(POS_TOL_M, YAW_TOL_DEG), (r.pos_err_m, r.yaw_err_deg, r.events)


def test_each_ablation_law_drops_exactly_its_option_from_ours():
    from dataclasses import fields

    from helipad.ibvs import Gain, IbvsParams
    from helipad.sim.closedloop import LAW_DESCRIPTIONS, ibvs_params_for_law

    ours = IbvsParams()
    expected = {
        "ours-constant-gain": ("gain", Gain.constant(1.0)),
        "ours-current-l": ("interaction", "current"),
        "ours-no-integral": ("integral_gain", 0.0),
        "ours-no-damping": ("derivative_gain", 0.0),
    }
    assert set(LAW_DESCRIPTIONS) == {"ours", "paper", *expected}
    for law, (name, value) in expected.items():
        params = ibvs_params_for_law(law)
        changed = [
            f.name for f in fields(IbvsParams) if getattr(params, f.name) != getattr(ours, f.name)
        ]
        assert changed == [name] and getattr(params, name) == value, law
    assert ibvs_params_for_law("paper") == IbvsParams.paper()
    with pytest.raises(ValueError, match="law must be one of"):
        ibvs_params_for_law("fastest")


def test_touchdown_is_measured_at_the_drones_centre_which_lands_on_the_pad():
    from helipad.camera import BEBOP2
    from helipad.reference import reference_from_pose
    from helipad.sim.closedloop import LoopParams

    setup = sample_trial(get_scenario("static"), 507, PAPER)
    r = run_trial(setup, PAPER, oracle_factory)
    assert r.success() and r.pos_err_m < 0.04
    # Servoed to the camera-centred view, the drone's centre lands a nose-length (0.10 m) off.
    camera_centred = reference_from_pose(PAPER, BEBOP2, LoopParams().reference_altitude_m)
    off = run_trial(setup, PAPER, oracle_factory, reference=camera_centred)
    assert off.landed and 0.07 < off.pos_err_m < 0.13


@pytest.mark.parametrize("transient_noise, lands", [(1.0, True), (0.0, False)])
def test_a_hard_manoeuvre_is_not_read_as_the_pad_moving_with_the_drone(transient_noise, lands):
    # Oracle `moving` at 0.3 m/s, seed 1043: 0.9 m off at 2.3 m up, the first chase is
    # flown far from the lag model (the velocity loop overshoots by half). Unless the
    # filter allows for that error, it reads it as the pad's velocity, feeds it forward,
    # the drone overshoots more, and it loses the pad out of the image's bottom edge.
    from helipad.pad_estimate import PadFilterParams
    from helipad.servo_settings import ServoSettings
    from helipad.sim.closedloop import loop_params_from

    setup = sample_trial(get_scenario("moving", pad_speed_mps=0.3), 1043, PAPER)
    loop = loop_params_from(
        ServoSettings(), pad_filter=PadFilterParams(transient_noise=transient_noise)
    )
    r = run_trial(setup, PAPER, oracle_factory, loop)
    assert r.success(POS_TOL_M, YAW_TOL_DEG) is lands, (r.pos_err_m, r.events)
