"""The servo's parts on their own: task, controller, robot, and the landing's timers and phases."""

import numpy as np
import pytest

from helipad.camera import BEBOP2
from helipad.geometry import CameraPose, PadPose, project_pad_points
from helipad.ibvs import IbvsController, IbvsParams
from helipad.landing import DwellTimer, LandingController, LandingParams
from helipad.pad import PAPER
from helipad.reference import reference_from_pose
from helipad.servo import (
    BEBOP2_MOUNT,
    CameraMount,
    DroneRobot,
    FeatureTask,
    Gain,
    PidController,
    interaction_matrix,
)
from schemas.messages import IBVS_PHASES
from schemas.phases import PHASE_NAMES, Phase

MS = 1_000_000
REF = reference_from_pose(PAPER, BEBOP2, 1.0)


def view(x=0.0, y=0.0, z=1.0, yaw=0.0) -> np.ndarray:
    uv = project_pad_points(BEBOP2, CameraPose(x, y, z, yaw), PadPose(), PAPER.corners_m())
    return BEBOP2.normalise(uv)


def test_task_gives_e_the_chosen_l_and_l_pinv_e_from_one_pseudo_inverse(monkeypatch):
    calls = []
    pinv = np.linalg.pinv
    monkeypatch.setattr(np.linalg, "pinv", lambda a: calls.append(a.shape) or pinv(a))
    s, s_star = view(x=0.1, z=1.5), view()
    task = FeatureTask("mean").compute(s, 1.5, s_star, 1.0, vz_camera=0.2)
    assert calls == [(24, 3)]  # once, over (vX, vY, ωZ)
    L = 0.5 * (interaction_matrix(s, 1.5) + interaction_matrix(s_star, 1.0))
    np.testing.assert_array_equal(task.L, L)
    np.testing.assert_array_equal(task.e, (s - s_star).reshape(-1))
    free = [0, 1, 3]
    np.testing.assert_allclose(task.pose_error[free], pinv(L[:, free]) @ task.e)
    assert task.pose_error[2] == 0.0 and task.solved == (0, 1, 3)
    np.testing.assert_allclose(task.known_rate, L[:, 2] * 0.2)
    calls.clear()
    full = FeatureTask("current").compute(s, 1.5, s_star, 1.0)
    assert calls == [(24, 4)] and full.known_rate is None
    np.testing.assert_allclose(full.pose_error, pinv(interaction_matrix(s, 1.5)) @ full.e)


def test_task_rejects_an_unknown_interaction_choice():
    with pytest.raises(ValueError, match="interaction"):
        FeatureTask("average")  # type: ignore[arg-type]


def test_imposed_vz_feeds_its_known_feature_motion_forward():
    # With vZ imposed, (vX, vY, ωZ) are chosen so that L v is as close to -λe as it can be.
    s, s_star = view(x=0.1, y=-0.05, z=1.5), view(z=1.5)
    task = FeatureTask("current").compute(s, 1.5, s_star, 1.5, vz_camera=0.3)
    ctrl = PidController(
        Gain.constant(1.0),
        integral_gain=0.0,
        integral_axes=(True, True, False, True),
        integral_window=1.0,
        integral_yaw_window=1.0,
        integral_limit=(1.0, 1.0, 0.0, 1.0),
        derivative_gain=0.0,
        derivative_filter_s=0.1,
    )
    robot = DroneRobot(CameraMount(), (10.0, 10.0, 10.0, 10.0))
    v = ctrl.step(task, 0, robot.saturate).v_camera
    assert v[2] == 0.3
    free = [0, 1, 3]
    best, *_ = np.linalg.lstsq(task.L[:, free], -task.e - task.L[:, 2] * 0.3, rcond=None)
    np.testing.assert_allclose(v[free], best, atol=1e-12)


def test_robot_camera_vz_is_the_twist_conversion_of_a_vertical_speed():
    for mount in (BEBOP2_MOUNT, CameraMount((0.05, -0.02, 0.01), 0.7)):
        robot = DroneRobot(mount, (1.0, 1.0, 0.5, 0.8))
        for vz in (-0.35, 0.0, 0.2):
            assert robot.camera_vz(vz) == pytest.approx(robot.to_camera([0, 0, vz, 0])[2])


def test_robot_saturation_scales_the_horizontal_pair_and_clips_the_rest():
    robot = DroneRobot(CameraMount(), (1.0, 1.0, 0.5, 0.8))
    v_body = np.array([3.0, 4.0, -2.0, 0.1])
    v_cam, limited = robot.saturate(robot.to_camera(v_body))
    np.testing.assert_allclose(robot.to_body(v_cam), [0.75, 1.0, -0.5, 0.1])  # 3:4 kept
    assert limited.tolist() == [True, True, True, False]


def test_servo_step_with_body_vz_equals_the_step_with_its_camera_vz():
    s, s_star = view(x=0.1, z=1.2), view(z=1.2)
    a, b = IbvsController(), IbvsController()
    for k in range(5):
        out_a = a.step(s, 1.2, s_star, 1.2, k * 33 * MS, vz_body=-0.3)
        out_b = b.step(s, 1.2, s_star, 1.2, k * 33 * MS, vz_camera=0.3)
        np.testing.assert_array_equal(out_a.v_body, out_b.v_body)
    with pytest.raises(ValueError, match="not both"):
        a.step(s, 1.2, s_star, 1.2, 0, vz_body=-0.3, vz_camera=0.3)


def test_servo_output_carries_what_the_landing_logic_reads():
    ctrl = IbvsController(IbvsParams())
    s, s_star = view(x=-0.03), view()
    for k in range(30):
        out = ctrl.step(s, 1.0, s_star, 1.0, k * 33 * MS)
    np.testing.assert_array_equal(out.pose_error, ctrl.pose_error)
    np.testing.assert_array_equal(out.pose_error_rate, ctrl.pose_error_rate)
    assert np.any(out.pose_error != 0)


def test_dwell_timer_measures_message_time_and_restarts_on_a_false_condition():
    t = DwellTimer()
    assert t.elapsed_s(5 * MS) == 0.0
    assert not t.held(0, True, 0.1)
    assert not t.held(50 * MS, True, 0.1)
    assert t.held(100 * MS, True, 0.1)
    assert not t.held(110 * MS, False, 0.1) and t.since_ns is None
    assert not t.held(120 * MS, True, 0.1)  # restarted at 120 ms
    t.start(150 * MS)  # already running: keeps its start
    assert t.elapsed_s(220 * MS) == pytest.approx(0.1)


def test_the_landing_keeps_its_own_pad_estimate_and_clears_it_with_the_track():
    ctrl = LandingController(REF, params=LandingParams())
    for k in range(60):  # a pad kept 5 cm ahead: the estimate says it moves
        stamp = k * 33 * MS
        ctrl.on_altitude(stamp, 1.0)
        ctrl.step(stamp, view(x=-0.05))
    assert ctrl.phase is Phase.SERVOING
    assert np.any(ctrl.pad.velocity_camera != 0) and np.any(ctrl.pad.offset_camera != 0)
    ctrl.on_altitude(61 * 33 * MS, 1.0)
    d = ctrl.step(61 * 33 * MS, None)
    assert d.phase is Phase.SEARCHING
    assert np.all(ctrl.pad.velocity_camera == 0) and np.all(ctrl.pad.offset_camera == 0)


def test_phases_are_one_enum_that_the_status_message_shares():
    assert IBVS_PHASES == PHASE_NAMES == tuple(p.value for p in Phase)
    assert PHASE_NAMES == ("searching", "servoing", "landing", "landed", "aborted")
    assert Phase.LANDED == "landed" and f"{Phase.SERVOING}" == "servoing"
