import numpy as np
import pytest

from helipad.camera import BEBOP2
from helipad.corners import half_turn_relabel
from helipad.geometry import CameraPose, PadPose, project_pad_points
from helipad.pad import PAPER
from helipad.reference import (
    Reference,
    estimate_depth,
    half_turn_permutation,
    reference_from_features,
    reference_from_pose,
    rotation_between,
)


def view_xy(pose: CameraPose, pad: PadPose | None = None) -> np.ndarray:
    uv = project_pad_points(BEBOP2, pose, pad or PadPose(), PAPER.corners_m())
    return BEBOP2.normalise(uv)


def test_reference_from_pose_is_the_projected_label_order_view():
    ref = reference_from_pose(PAPER, BEBOP2, 1.0)
    assert ref.xy.shape == (12, 2) and ref.z_m == 1.0
    # a nadir camera at yaw 0, 1 m up: x = X / Z with the pad frame aligned to the camera
    assert np.allclose(ref.xy, PAPER.corners_m() / 1.0)


def test_half_turn_permutation_agrees_with_the_labellers_half_turn():
    corners = PAPER.corners_m()
    perm = half_turn_permutation(corners)
    assert np.allclose(corners[perm], -corners)
    assert np.allclose(corners[perm], half_turn_relabel(corners))


def test_nearest_picks_the_symmetric_reference_the_view_is_less_rotated_from():
    ref = reference_from_pose(PAPER, BEBOP2, 1.0)
    for yaw_deg in (10, 60, 85, -85, -30):
        cur = view_xy(CameraPose(0.1, 0.0, 2.0, np.radians(yaw_deg)))
        assert ref.nearest(cur) is ref
    # Yawed 120° with the pad's own labels: the half-turn reference is only 60° away.
    cur = view_xy(CameraPose(0.0, 0.0, 2.0, np.radians(120)))
    chosen = ref.nearest(cur)
    assert np.allclose(chosen.xy, ref.flipped().xy)
    assert abs(np.degrees(rotation_between(cur, chosen.xy))) == pytest.approx(60, abs=1)
    # The same view labelled half a turn round (as the detector's canonical order gives
    # it) is 60° from the reference itself.
    assert ref.nearest(half_turn_relabel(cur)) is ref


def test_rotation_between_measures_in_plane_rotation_independent_of_scale_and_shift():
    a = PAPER.corners_m()
    th = 0.4
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    b = 3.0 * a @ R.T + np.array([0.2, -0.1])
    assert rotation_between(a, b) == pytest.approx(th)


def test_at_depth_rescales_exactly_like_a_vertical_move():
    ref = reference_from_pose(PAPER, BEBOP2, 1.0, yaw_rad=0.3)
    lower = reference_from_pose(PAPER, BEBOP2, 0.5, yaw_rad=0.3)
    assert np.allclose(ref.at_depth(0.5), lower.xy)


def test_taught_reference_round_trips_and_estimates_its_depth():
    cur = view_xy(CameraPose(0.0, 0.0, 1.2, 0.5))
    assert estimate_depth(cur, PAPER) == pytest.approx(1.2, rel=0.01)
    ref = reference_from_features(cur, PAPER)
    assert ref.source == "taught" and ref.z_m == pytest.approx(1.2, rel=0.01)
    back = Reference.from_dict(ref.to_dict())
    assert np.allclose(back.xy, ref.xy) and back.z_m == ref.z_m
    assert np.array_equal(back.half_turn, ref.half_turn)
    assert reference_from_features(cur, PAPER, z_m=1.25).z_m == 1.25


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ([1, 2], "mapping"),
        ({"xy": [[0, 0]] * 12, "half_turn": list(range(12))}, "missing z_m"),
        ({"xy": [[0, 0]] * 12, "half_turn": [0] * 12, "z_m": 1.0}, "permutation"),
        ({"xy": [[0, 0]] * 12, "half_turn": list(range(12)), "z_m": -1.0}, "z_m"),
        ({"xy": "abc", "half_turn": list(range(12)), "z_m": 1.0}, "bad reference"),
    ],
)
def test_bad_reference_data_is_rejected_by_name(data, match):
    with pytest.raises(ValueError, match=match):
        Reference.from_dict(data)


def test_bad_arguments_are_rejected():
    with pytest.raises(ValueError, match="z_m"):
        reference_from_pose(PAPER, BEBOP2, 0.0)
    with pytest.raises(ValueError, match="points_xy"):
        reference_from_features(np.zeros((11, 2)), PAPER)
    with pytest.raises(ValueError, match="half turn"):
        half_turn_permutation(np.array([[0.0, 0.0], [1.0, 0.0]]))


def _servo_drone(ref, mount, yaw0=0.4, seconds=12.0, dt=1 / 30):
    """A perfect velocity-following drone whose camera sits on ``mount``; its final pose."""
    from helipad.ibvs import IbvsController, IbvsParams

    ctrl = IbvsController(IbvsParams(mount=mount))
    x, y, z, yaw = 0.25, -0.15, ref.z_m, yaw0
    for k in range(round(seconds / dt)):
        cam = (
            np.array([x, y])
            + np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
            @ mount.offset_m[:2]
        )
        cur = view_xy(CameraPose(cam[0], cam[1], z, yaw + mount.yaw_rad))
        v = ctrl.step(cur, z, ref.xy, ref.z_m, round(k * dt * 1e9)).v_body  # at the centre
        c, s = np.cos(yaw), np.sin(yaw)
        x, y = x + (c * v[0] - s * v[1]) * dt, y + (s * v[0] + c * v[1]) * dt
        yaw += v[3] * dt
    return x, y, yaw


@pytest.mark.parametrize("asked_yaw", [0.0, 0.5])
def test_a_mount_shifted_reference_puts_the_drones_centre_on_the_pad(asked_yaw):
    from helipad.ibvs import BEBOP2_MOUNT

    ref = reference_from_pose(PAPER, BEBOP2, 1.0, asked_yaw, mount=BEBOP2_MOUNT)
    x, y, yaw = _servo_drone(ref, BEBOP2_MOUNT, yaw0=asked_yaw + 0.4)
    assert np.hypot(x, y) < 0.003 and abs(yaw - asked_yaw) < 0.003
    # Servoed to the camera-centred view instead, the centre ends a nose-length away.
    x, y, _ = _servo_drone(
        reference_from_pose(PAPER, BEBOP2, 1.0, asked_yaw), BEBOP2_MOUNT, yaw0=asked_yaw + 0.4
    )
    assert np.hypot(x, y) == pytest.approx(0.10, abs=0.003)


def test_a_mount_shifted_reference_rescales_exactly_and_keeps_the_half_turn():
    from helipad.ibvs import BEBOP2_MOUNT

    ref = reference_from_pose(PAPER, BEBOP2, 1.0, 0.0, mount=BEBOP2_MOUNT)
    # The camera is 0.10 m ahead of the centre: the pad sits 0.10 m behind it (image down).
    assert ref.xy.mean(axis=0) == pytest.approx([0.0, 0.10], abs=1e-9)
    lower = reference_from_pose(PAPER, BEBOP2, 0.5, 0.0, mount=BEBOP2_MOUNT)
    assert np.allclose(ref.at_depth(0.5), lower.xy)
    turned = reference_from_pose(PAPER, BEBOP2, 1.0, np.pi, mount=BEBOP2_MOUNT)
    assert np.allclose(ref.flipped().xy, turned.xy)  # the other symmetric s*: centred too
