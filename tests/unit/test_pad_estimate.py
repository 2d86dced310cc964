"""The landing's own pad-velocity estimate: looks, own motion, the filter, and its use."""

import numpy as np
import pytest

from helipad.camera import BEBOP2
from helipad.delay import CommandHistory
from helipad.geometry import CameraPose, PadPose, project_pad_points, rot_z
from helipad.ibvs import BEBOP2_MOUNT
from helipad.landing import LandingController, LandingParams
from helipad.pad import PAPER
from helipad.pad_estimate import (
    OwnMotion,
    PadFilterParams,
    PadLook,
    PadVelocityFilter,
    look_at_pad,
)
from helipad.reference import reference_from_pose
from schemas.phases import Phase

MS = 1_000_000
FRAME_NS = round(1e9 / 30)
PARAMS = PadFilterParams()
REF = reference_from_pose(PAPER, BEBOP2, 1.0, mount=BEBOP2_MOUNT)


def view(cam: CameraPose, pad: PadPose | None = None) -> np.ndarray | None:
    uv = project_pad_points(BEBOP2, cam, pad or PadPose(), PAPER.corners_m())
    inside = (uv > 3).all() and (uv[:, 0] < BEBOP2.width_px - 4).all()
    return BEBOP2.normalise(uv) if inside and (uv[:, 1] < BEBOP2.height_px - 4).all() else None


def in_camera_axes(world_xy, cam_yaw_rad: float) -> np.ndarray:
    """A world horizontal vector in camera axes (X = body right, Y = body back)."""
    b = rot_z(-cam_yaw_rad)[:2, :2] @ np.asarray(world_xy, dtype=np.float64)
    return np.array([-b[1], -b[0]])


class KinematicDrone:
    """A drone whose body velocity follows each command 50 ms late with a 0.15 s lag."""

    def __init__(self, x_m: float, y_m: float, z_m: float, yaw_rad: float) -> None:
        self.position = np.array([x_m, y_m, z_m])
        self.yaw_rad = yaw_rad
        self.velocity_b = np.zeros(4)
        self._queue: list[tuple[int, np.ndarray]] = []
        self._command = np.zeros(4)

    def camera(self) -> CameraPose:
        p = self.position + rot_z(self.yaw_rad) @ np.asarray(BEBOP2_MOUNT.offset_m)
        return CameraPose(float(p[0]), float(p[1]), float(p[2]), self.yaw_rad)

    def command(self, stamp_ns: int, v_body: np.ndarray) -> None:
        self._queue.append((stamp_ns + 50 * MS, v_body.copy()))

    def fly(self, stamp_ns: int, dt_s: float) -> None:
        for _ in range(8):
            t = stamp_ns + round(dt_s * 1e9 * _ / 8)
            while self._queue and self._queue[0][0] <= t:
                self._command = self._queue.pop(0)[1]
            a = np.exp(-dt_s / 8 / PARAMS.drone_lag_s)
            self.velocity_b = self._command + (self.velocity_b - self._command) * a
            v_w = rot_z(self.yaw_rad) @ np.array([*self.velocity_b[:2], 0.0])
            v_w[2] = self.velocity_b[2]
            self.position += v_w * dt_s / 8
            self.yaw_rad += self.velocity_b[3] * dt_s / 8


def fly_landing(pad_velocity, seconds: float, *, drone_yaw_rad: float = 0.4, lose_at_s=None):
    """Fly a LandingController over a pad gliding at ``pad_velocity`` (world, m/s)."""
    ctrl = LandingController(REF)
    drone = KinematicDrone(0.2, -0.1, 1.6, drone_yaw_rad)
    out = []
    for k in range(round(seconds * 30)):
        stamp = k * FRAME_NS
        t_s = stamp * 1e-9
        pad = PadPose(pad_velocity[0] * t_s, pad_velocity[1] * t_s, 0.0)
        seen = view(drone.camera(), pad)
        if lose_at_s is not None and t_s >= lose_at_s:
            seen = None
        ctrl.on_altitude(stamp, float(drone.position[2]))
        d = ctrl.step(stamp, seen)
        drone.command(stamp, d.v_body)
        out.append((t_s, d, drone.camera().yaw_rad))
        drone.fly(stamp, 1 / 30)
    return ctrl, out


def test_a_look_gives_the_pad_centre_in_metres_and_the_camera_yaw():
    cam = CameraPose(0.3, -0.2, 2.0, np.radians(20))
    look = look_at_pad(view(cam), 2.0, REF.xy, PARAMS)
    np.testing.assert_allclose(look.offset_m, in_camera_axes([-0.3, 0.2], cam.yaw_rad), atol=1e-9)
    straight = look_at_pad(view(CameraPose(0.0, 0.0, 2.0, 0.0)), 2.0, REF.xy, PARAMS)
    turned = look.yaw_rad - straight.yaw_rad
    # The camera turned 20° CCW seen from above: its own yaw (X towards Y, down) is -20°.
    assert turned == pytest.approx(-np.radians(20), abs=1e-9)
    assert 0 < look.sigma_m < 0.05
    with pytest.raises(ValueError, match="points_xy"):
        look_at_pad(np.zeros((11, 2)), 2.0, REF.xy, PARAMS)


def test_own_motion_follows_the_command_late_and_lagged():
    h = CommandHistory()
    motion = OwnMotion(0.15, 0.05, BEBOP2_MOUNT.twist_to_camera)
    forward = np.array([0.4, 0.0, 0.0, 0.0])
    assert np.all(motion.advance(h, 0) == 0)  # the first call only starts it
    h.add(0, forward)
    early = motion.advance(h, 100 * MS)  # 50 ms of delay, then a lagged start
    assert 0 < -early[1] < 0.4 * 0.05
    for k in range(2, 40):
        h.add(k * 50 * MS, forward)
    motion.advance(h, 1000 * MS)
    steady = motion.advance(h, 1500 * MS)
    # Forward is the camera's -Y (the image top is the nose).
    np.testing.assert_allclose(steady[:2], [0.0, -0.4 * 0.5], atol=1e-3)
    with pytest.raises(ValueError, match="lag_s"):
        OwnMotion(0.0, 0.05, BEBOP2_MOUNT.twist_to_camera)


@pytest.mark.parametrize("pad_velocity", [(0.3, 0.0), (-0.15, 0.25)])
def test_the_filter_finds_a_gliding_pads_velocity_while_the_drone_follows_it(pad_velocity):
    ctrl, out = fly_landing(pad_velocity, 6.0)
    assert ctrl.phase in (Phase.SERVOING, Phase.LANDING, Phase.LANDED)
    _, _, cam_yaw = out[-1]
    truth_c = in_camera_axes(pad_velocity, cam_yaw)
    got = ctrl.pad.velocity_camera
    assert np.all(got[2:] == 0)
    assert np.hypot(*(got[:2] - truth_c)) < 0.02, (got, truth_c)


def test_a_fast_pad_is_caught_up_with_its_estimated_velocity_fed_forward():
    ctrl, out = fly_landing((0.5, 0.0), 6.0, drone_yaw_rad=0.0)
    assert "servoing->landing" in ctrl.events
    t_s, d, yaw = next((t, d, y) for t, d, y in out if d.phase is Phase.LANDING)
    assert t_s < 4.0  # the integral alone takes about 7 s to catch this pad up
    # Flying with the pad: the command is its velocity (body axes), not a lagging chase.
    truth_b = rot_z(-yaw)[:2, :2] @ np.array([0.5, 0.0])
    assert np.hypot(*(d.v_body[:2] - truth_b)) < 0.1, (t_s, d.v_body)


def test_over_a_still_pad_the_estimate_stays_below_the_still_threshold():
    ctrl, out = fly_landing((0.0, 0.0), 3.0)
    late = [np.hypot(*d.v_body[:2]) for t, d, _ in out if t > 2.0]
    assert max(late) > 0.01  # the drone is still moving in on the pad...
    assert np.hypot(*ctrl.pad.velocity_camera[:2]) < LandingParams().blind_min_speed_mps


def test_a_track_lost_over_a_gliding_pad_is_followed_at_the_estimate_then_forgotten():
    v_pad = (0.0, 0.3)
    ctrl, out = fly_landing(v_pad, 9.0, lose_at_s=6.0)
    lost = [(t, d, yaw) for t, d, yaw in out if t >= 6.0]
    # Lost in the final approach, high up: an abort, which climbs after the pad too.
    assert all(d.phase in (Phase.SEARCHING, Phase.ABORTED) for _, d, _ in lost)
    assert np.all(ctrl.pad.velocity_camera == 0)  # the filter is reset with the track
    _, d, yaw = lost[2]
    truth_b = rot_z(-yaw)[:2, :2] @ np.array(v_pad)
    assert np.hypot(*(d.v_body[:2] - truth_b)) < 0.03
    p = LandingParams()
    stale = [d for t, d, _ in lost if t > 6.0 + p.search_follow_s + 0.1]
    assert stale and all(np.all(d.v_body[:2] == 0) for d in stale)  # then a plain search


def test_a_track_lost_over_a_still_pad_searches_in_place():
    # (A frozen view while the drone flies would be a pad moving with it.)
    _, out = fly_landing((0.0, 0.0), 3.0, lose_at_s=2.0)
    lost = [d for t, d, _ in out if t >= 2.0]
    assert all(d.phase in (Phase.SEARCHING, Phase.ABORTED) for d in lost)
    assert all(np.all(d.v_body[:2] == 0) for d in lost)


def test_one_wild_look_is_gated_out_and_a_run_of_them_restarts_the_filter():
    f = PadVelocityFilter()
    for k in range(30):  # a pad 0.2 m right of the camera, both still
        f.update(k * FRAME_NS, PadLook(np.array([0.2, 0.0]), 0.0, 0.005), np.zeros(4))
    v0 = f.velocity_camera().copy()
    jump = PadLook(np.array([0.7, 0.0]), 0.0, 0.005)
    assert not f.update(30 * FRAME_NS, jump, np.zeros(4))
    np.testing.assert_allclose(f.velocity_camera(), v0, atol=1e-9)
    for k in range(31, 31 + PARAMS.max_outliers - 2):
        assert not f.update(k * FRAME_NS, jump, np.zeros(4))
    assert f.update((31 + PARAMS.max_outliers) * FRAME_NS, jump, np.zeros(4))  # restarted
    np.testing.assert_allclose(f.offset_camera(), [0.7, 0.0])
    assert np.all(f.velocity_camera() == 0) and f.speed_sigma_mps == PARAMS.initial_speed_mps


def test_the_filter_carries_the_offset_forward_when_blind():
    f = PadVelocityFilter()
    for k in range(60):  # the pad moves +X at 0.2 m/s, the camera stays
        look = PadLook(np.array([0.2 * k / 30, 0.0]), 0.0, 0.003)
        f.update(k * FRAME_NS, look, np.zeros(4))
    assert f.velocity_camera()[0] == pytest.approx(0.2, abs=0.01)
    before = f.offset_camera()[0]
    f.coast(59 * FRAME_NS + 500 * MS, np.array([0.05, 0.0, 0.0, 0.0]))  # the camera moved 5 cm
    assert f.offset_camera()[0] == pytest.approx(before + 0.2 * 0.5 - 0.05, abs=0.01)


def test_bad_filter_parameters_are_rejected_by_name():
    with pytest.raises(ValueError, match="accel_noise_mps2"):
        PadFilterParams(accel_noise_mps2=0.0)
    with pytest.raises(ValueError, match="max_outliers"):
        PadFilterParams(max_outliers=0)
