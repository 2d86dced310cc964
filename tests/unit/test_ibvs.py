import numpy as np
import pytest

from helipad.camera import BEBOP2
from helipad.geometry import CameraPose, PadPose, project_pad_points, rot_z
from helipad.ibvs import (
    ERROR_METRIC,
    CameraMount,
    Gain,
    IbvsController,
    IbvsParams,
    PointFeatures,
    interaction_matrix,
)
from helipad.pad import PAPER

CORNERS_M = PAPER.h_vertices_m()  # any fixed order works for the control law itself


def features(pose: CameraPose, pad: PadPose | None = None) -> np.ndarray:
    uv = project_pad_points(BEBOP2, pose, pad or PadPose(), CORNERS_M)
    return BEBOP2.normalise(uv)


def chaumette_point_matrix(x: float, y: float, z: float) -> np.ndarray:
    """Chaumette & Hutchinson (2006) eq. 11, columns (vx, vy, vz, wx, wy, wz)."""
    return np.array(
        [
            [-1 / z, 0, x / z, x * y, -(1 + x * x), y],
            [0, -1 / z, y / z, 1 + y * y, -x * y, -x],
        ]
    )


def test_interaction_matrix_matches_hand_computation():
    L = interaction_matrix([[0.1, -0.2], [0.3, 0.05]], 2.0)
    expected = np.array(
        [
            [-0.5, 0.0, 0.05, -0.2],
            [0.0, -0.5, -0.1, -0.1],
            [-0.5, 0.0, 0.15, 0.05],
            [0.0, -0.5, 0.025, -0.3],
        ]
    )
    assert L.shape == (4, 4)
    assert np.allclose(L, expected)


def test_stacked_matrix_is_24x4_and_equals_the_6dof_columns_vx_vy_vz_wz():
    xy = features(CameraPose(0.1, -0.2, 1.7, 0.3))
    L = PointFeatures(xy).interaction(1.7)
    assert L.shape == (24, 4)
    full = np.vstack([chaumette_point_matrix(x, y, 1.7) for x, y in xy])
    assert np.allclose(L, full[:, [0, 1, 2, 5]])


def test_interaction_matrix_predicts_feature_motion_of_a_small_camera_motion():
    # s_dot = L v: move the camera a little along its own X and check the features move as L says.
    pose = CameraPose(0.0, 0.0, 2.0, 0.0)
    xy0 = features(pose)
    dt = 1e-4
    # camera vX = +1 m/s is body vy = -1 (right), i.e. world -y at yaw 0
    xy1 = features(CameraPose(0.0, -dt, 2.0, 0.0))
    s_dot = (xy1 - xy0).reshape(-1) / dt
    L = interaction_matrix(xy0, 2.0)
    assert np.allclose(s_dot, L @ np.array([1.0, 0, 0, 0]), atol=1e-3)


def test_zero_error_gives_zero_velocity():
    ref = features(CameraPose(0.0, 0.0, 1.0, 0.0))
    for params in (IbvsParams(), IbvsParams.paper()):
        out = IbvsController(params).step(ref, 1.0, ref, 1.0, 0)
        assert out.error_norm == 0.0
        assert np.allclose(out.v_body, 0.0) and np.allclose(out.v_camera, 0.0)
        assert out.metric == ERROR_METRIC


@pytest.mark.parametrize(
    ("displacement", "axis"),
    [
        ((0.05, 0.0, 0.0, 0.0), 0),  # 5 cm forward of the goal -> fly back (vx < 0)
        ((-0.05, 0.0, 0.0, 0.0), 0),
        ((0.0, 0.05, 0.0, 0.0), 1),  # 5 cm left -> vy < 0
        ((0.0, -0.05, 0.0, 0.0), 1),
        ((0.0, 0.0, 0.05, 0.0), 2),  # 5 cm too high -> descend
        ((0.0, 0.0, -0.05, 0.0), 2),
        ((0.0, 0.0, 0.0, 0.05), 3),  # yawed 0.05 rad CCW -> yaw back (wz < 0)
        ((0.0, 0.0, 0.0, -0.05), 3),
    ],
)
@pytest.mark.parametrize("interaction", ["current", "desired", "mean"])
def test_pure_displacement_gives_the_body_velocity_that_undoes_it(displacement, axis, interaction):
    lam = 1.0
    ref = features(CameraPose(0.0, 0.0, 1.0, 0.0))
    dx, dy, dz, dyaw = displacement
    cur = features(CameraPose(dx, dy, 1.0 + dz, dyaw))
    params = IbvsParams(gain=Gain.constant(lam), interaction=interaction, integral_gain=0.0)
    v = IbvsController(params).step(cur, 1.0 + dz, ref, 1.0, 0).v_body
    expected = -lam * np.array(displacement)
    # Body frame at yaw ~0 is the world frame: v must point straight back, about -λ·δ.
    assert np.sign(v[axis]) == np.sign(expected[axis])
    assert v[axis] == pytest.approx(expected[axis], rel=0.15)
    others = np.delete(v, axis)
    assert np.all(np.abs(others) < 0.15 * abs(expected[axis]))


def _fly_kinematic(params, pad_velocity, seconds=15.0, dt=1 / 30):
    """A perfect velocity-following drone over a gliding pad; returns the final offset (m)."""
    ctrl = IbvsController(params)
    ref = features(CameraPose(0.0, 0.0, 1.0, 0.0))
    x, y, z, yaw = 0.2, -0.1, 1.3, 0.2
    n = round(seconds / dt)
    for k in range(n):
        t = k * dt
        pad = PadPose(pad_velocity[0] * t, pad_velocity[1] * t, 0.0)
        cur = features(CameraPose(x, y, z, yaw), pad)
        v = ctrl.step(cur, z, ref, 1.0, int(t * 1e9)).v_body
        c, s = np.cos(yaw), np.sin(yaw)
        x += (c * v[0] - s * v[1]) * dt
        y += (s * v[0] + c * v[1]) * dt
        z += v[2] * dt
        yaw += v[3] * dt
    t_end = seconds  # the drone state above is at the end of the last step
    pad_x, pad_y = pad_velocity[0] * t_end, pad_velocity[1] * t_end
    return float(np.hypot(x - pad_x, y - pad_y)), yaw


def test_integral_action_follows_a_constant_velocity_pad_without_lag():
    offset, _ = _fly_kinematic(IbvsParams(), (0.3, 0.0), seconds=25.0)
    assert offset < 0.005


def test_paper_law_lags_a_moving_pad_by_speed_over_gain():
    offset, _ = _fly_kinematic(IbvsParams.paper(), (0.3, 0.0))
    assert offset == pytest.approx(0.3 / 1.0, rel=0.15)


def test_static_pad_converges_with_every_option():
    for params in (IbvsParams(), IbvsParams.paper(), IbvsParams(interaction="desired")):
        offset, yaw = _fly_kinematic(params, (0.0, 0.0), seconds=10.0)
        assert offset < 0.005 and abs(yaw) < 0.005


def test_velocity_bounds_hold_per_component_and_keep_horizontal_direction():
    params = IbvsParams(
        gain=Gain.constant(5.0), max_velocity=(0.5, 0.5, 0.3, 0.4), integral_gain=0.0
    )
    ref = features(CameraPose(0.0, 0.0, 1.0, 0.0))
    cur = features(CameraPose(0.6, 0.3, 2.5, 0.8))
    out = IbvsController(params).step(cur, 2.5, ref, 1.0, 0)
    v = out.v_body
    assert out.saturated
    assert np.all(np.abs(v) <= np.array([0.5, 0.5, 0.3, 0.4]) + 1e-9)
    free = (
        IbvsController(
            IbvsParams(
                gain=Gain.constant(5.0), integral_gain=0.0, max_velocity=(100, 100, 100, 100)
            )
        )
        .step(cur, 2.5, ref, 1.0, 0)
        .v_body
    )
    # The horizontal part is scaled as a whole: same direction as the unbounded command.
    assert np.isclose(np.arctan2(v[1], v[0]), np.arctan2(free[1], free[0]))


def test_adaptive_gain_follows_its_three_parameters():
    g = Gain.adaptive(2.0, 0.5, 3.0)
    assert g(0.0) == pytest.approx(2.0)
    assert g(1e6) == pytest.approx(0.5)
    h = 1e-6
    assert (g(h) - g(0.0)) / h == pytest.approx(-3.0, rel=1e-3)
    assert Gain.constant(0.7)(10.0) == 0.7


def test_camera_mount_twist_conversion_round_trips_and_matches_documented_axes():
    m = CameraMount()
    # docs/architecture.md §3.4: vx_b = -vY_c, vy_b = -vX_c, vz_b = -vZ_c, wz_b = -wZ_c
    assert np.allclose(m.twist_to_body([1.0, 2.0, 3.0, 4.0]), [-2.0, -1.0, -3.0, -4.0])
    offset = CameraMount(offset_m=(0.09, 0.0, 0.0), yaw_rad=0.3)
    tw = np.array([0.1, -0.2, 0.05, 0.4])
    assert np.allclose(offset.twist_to_camera(offset.twist_to_body(tw)), tw)


def test_offset_camera_yawing_in_place_needs_body_translation():
    # A camera 9 cm ahead of the body centre, yawing about the body: the body itself must
    # not move, so a pure camera rotation command implies a body velocity that cancels the
    # camera's swing (v_body = v_cam - w x r).
    m = CameraMount(offset_m=(0.09, 0.0, 0.0))
    w = 0.5
    v_cam_body_axes = np.array([0.0, w * 0.09, 0.0])  # the camera swings left when yawing CCW
    cam_twist = m.twist_to_camera(np.array([0.0, 0.0, 0.0, w]))
    R_bc = m.camera_to_body
    assert np.allclose(R_bc @ cam_twist[:3], v_cam_body_axes)


def test_offset_camera_controller_still_undoes_a_displacement():
    mount = CameraMount(offset_m=(0.09, 0.0, 0.0), yaw_rad=0.0)
    params = IbvsParams(gain=Gain.constant(1.0), integral_gain=0.0, mount=mount)
    ref = features(CameraPose(0.0, 0.0, 1.0, 0.0))
    # drone yawed by 0.1 rad about its own centre: the camera moved sideways too
    yaw = 0.1
    cam = rot_z(yaw) @ np.array([0.09, 0.0, 0.0]) - np.array([0.09, 0.0, 0.0])
    cur = features(CameraPose(cam[0], cam[1], 1.0, yaw))
    v = IbvsController(params).step(cur, 1.0, ref, 1.0, 0).v_body
    assert v[3] == pytest.approx(-0.1, rel=0.15)
    assert abs(v[0]) < 0.01 and abs(v[1]) < 0.01  # the body centre did not move


def test_descent_mode_imposes_vz_and_still_centres():
    params = IbvsParams(gain=Gain.constant(1.0), integral_gain=0.0)
    ref = features(CameraPose(0.0, 0.0, 0.8, 0.0))
    cur = features(CameraPose(0.0, 0.0, 0.8, 0.0))
    out = IbvsController(params).step(cur, 0.8, ref, 0.8, 0, vz_camera=0.3)
    # centred already: only the imposed descent (camera +Z is body down)
    assert np.allclose(out.v_body, [0.0, 0.0, -0.3, 0.0], atol=1e-9)
    cur = features(CameraPose(0.04, 0.0, 0.8, 0.0))
    out = IbvsController(params).step(cur, 0.8, ref, 0.8, 0, vz_camera=0.3)
    assert out.v_body[0] == pytest.approx(-0.04, rel=0.2)
    assert out.v_body[2] == pytest.approx(-0.3)


def test_reset_forgets_the_integral():
    ctrl = IbvsController()
    ref = features(CameraPose(0.0, 0.0, 1.0, 0.0))
    cur = features(CameraPose(0.05, 0.0, 1.0, 0.0))
    for k in range(30):
        ctrl.step(cur, 1.0, ref, 1.0, k * 33_000_000)
    assert np.any(ctrl.integral_twist != 0)
    ctrl.reset()
    assert np.all(ctrl.integral_twist == 0)


@pytest.mark.parametrize(
    ("points", "z", "match"),
    [
        (np.zeros((12, 3)), 1.0, "points_xy"),
        (np.full((12, 2), np.nan), 1.0, "finite"),
        (np.zeros((12, 2)), 0.0, "z_m"),
        (np.zeros((12, 2)), float("nan"), "z_m"),
    ],
)
def test_bad_input_raises_a_clear_error(points, z, match):
    with pytest.raises(ValueError, match=match):
        interaction_matrix(points, z)


def test_mismatched_reference_shape_is_rejected():
    with pytest.raises(ValueError, match="differ in shape"):
        IbvsController().step(np.zeros((12, 2)), 1.0, np.zeros((11, 2)), 1.0, 0)


def test_bad_parameters_are_rejected():
    with pytest.raises(ValueError, match="interaction"):
        IbvsParams(interaction="both")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="gain"):
        Gain(-1.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="max_velocity"):
        IbvsParams(max_velocity=(1.0, 1.0, 0.0, 1.0))


def test_derivative_term_damps_the_approach():
    # Two frames closing on the goal: the damping term brakes the approach command.
    ref = features(CameraPose(0.0, 0.0, 1.0, 0.0))
    frames = [features(CameraPose(0.10, 0.0, 1.0, 0.0)), features(CameraPose(0.08, 0.0, 1.0, 0.0))]
    out = {}
    for kd in (0.0, 0.2):
        ctrl = IbvsController(
            IbvsParams(
                gain=Gain.constant(1.0),
                integral_gain=0.0,
                derivative_gain=kd,
                derivative_filter_s=1e-3,
            )
        )
        ctrl.step(frames[0], 1.0, ref, 1.0, 0)
        out[kd] = ctrl.step(frames[1], 1.0, ref, 1.0, 100_000_000).v_body
    # closing at 0.2 m/s: the command back (vx < 0) is smaller by about k_d * 0.2
    assert out[0.0][0] < out[0.2][0] < 0
    assert out[0.2][0] - out[0.0][0] == pytest.approx(0.2 * 0.2, rel=0.2)


def test_a_large_yaw_error_does_not_fill_the_yaw_integral():
    # A first view 40° off: integrating ωZ on the way would overshoot the asked yaw.
    ctrl = IbvsController()
    ref = features(CameraPose(0.0, 0.0, 1.0, 0.0))
    cur = features(CameraPose(0.0, 0.0, 1.0, np.radians(40)))
    for k in range(30):
        ctrl.step(cur, 1.0, ref, 1.0, k * 33_000_000)
    assert ctrl.integral_twist[3] == 0.0
    near = features(CameraPose(0.0, 0.0, 1.0, np.radians(1)))  # inside the yaw window
    for k in range(30, 60):
        ctrl.step(near, 1.0, ref, 1.0, k * 33_000_000)
    assert ctrl.integral_twist[3] != 0.0


def test_pose_error_and_its_rate_measure_the_offset_and_the_relative_speed():
    ctrl = IbvsController(IbvsParams(derivative_gain=0.0))  # measured even when unused
    ref = features(CameraPose(0.0, 0.0, 1.0, 0.0))
    assert np.all(ctrl.pose_error == 0) and np.all(ctrl.pose_error_rate == 0)
    dt_ns = 33_333_333
    for k in range(60):  # the camera glides at 0.1 m/s along world x, 3 cm off in y
        cur = features(CameraPose(0.1 * k * dt_ns * 1e-9, 0.03, 1.0, 0.0))
        ctrl.step(cur, 1.0, ref, 1.0, k * dt_ns)
    offset_m = float(np.hypot(*ctrl.pose_error[:2]))
    speed_mps = float(np.hypot(*ctrl.pose_error_rate[:2]))
    assert offset_m == pytest.approx(np.hypot(0.1 * 59 * dt_ns * 1e-9, 0.03), rel=0.05)
    assert speed_mps == pytest.approx(0.1, rel=0.05)
