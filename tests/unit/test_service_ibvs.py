"""The ibvs service's logic on scripted message sequences (in-memory node, real controller)."""

from __future__ import annotations

import numpy as np

from helipad.camera import BEBOP2
from helipad.geometry import CameraPose, PadPose, project_pad_points
from helipad.ibvs import BEBOP2_MOUNT
from helipad.landing import LandingParams
from helipad.pad import get_profile
from schemas import Altitude, CameraInfo, Track, VehicleState
from schemas.messages import corners_from_array
from services.common.testing import FakeNode
from services.ibvs.service import AltitudeHistory, IbvsService, IbvsSettings, run

PAD = get_profile("paper")
NS = 1_000_000_000


def _track(seq: int, stamp_ns: int, z_m: float, x_m: float = 0.0) -> Track:
    uv = project_pad_points(BEBOP2, CameraPose(x_m, 0.0, z_m, 0.0), PadPose(), PAD.corners_m())
    return Track(stamp_ns, seq, "tracking", "", (0.0, 0.0, 1.0, 1.0), corners_from_array(uv), 0)


def _node(state: str = "hovering") -> FakeNode:
    node = FakeNode("ibvs")
    node.feed("camera/info", CameraInfo.from_intrinsics(BEBOP2, 0, "sim"))
    node.feed("state", VehicleState(0, state, 90.0, "sim", True))
    return node


def test_altitude_history_gives_the_newest_reading_at_or_before_a_stamp() -> None:
    h = AltitudeHistory(3)
    for stamp, z in [(10, 1.0), (30, 3.0), (20, 2.0)]:
        h.add(stamp, z)
    assert h.at(5) is None
    assert h.at(25) == (20, 2.0)
    assert h.at(30) == (30, 3.0)
    h.add(40, 4.0)  # the oldest falls out
    assert h.at(15) is None


def test_every_track_gives_a_velocity_command_with_its_frame_stamp_and_seq() -> None:
    node = _node()
    node.feed("altitude", Altitude(0, 0, 2.0, "sim"))
    node.feed("altitude", Altitude(NS // 2, 1, 1.5, "sim"))
    for seq in range(3):
        node.feed("track", _track(seq, seq * NS // 10, 2.0, x_m=0.3))
    run(node, IbvsSettings())
    cmds = node.published("cmd/velocity")
    assert [(c.seq, c.stamp_ns) for c in cmds] == [(s, s * NS // 10) for s in range(3)]
    status = node.published("ibvs/status")
    # The track at 0.2 s gets the reading of 0 s, not the later one of 0.5 s.
    assert [s.z_m for s in status] == [2.0, 2.0, 2.0]
    # ... yet both were handled before the first track, and the status says so.
    assert [s.altitude_seq for s in status] == [1, 1, 1]
    assert all(s.phase == "servoing" for s in status)
    # The pad is behind the camera's x (forward): the drone is asked to move back.
    assert cmds[-1].vx_mps < 0


def test_nothing_is_commanded_while_the_vehicle_is_on_the_ground() -> None:
    node = _node("landed")
    node.feed("altitude", Altitude(0, 0, 2.0, "sim")).feed("track", _track(0, 1, 2.0))
    run(node, IbvsSettings())
    assert node.published("cmd/velocity") == []


def test_garbage_on_track_is_counted_and_the_next_track_is_served() -> None:
    node = _node()
    node.feed("altitude", Altitude(0, 0, 2.0, "sim"))
    node.feed("track", b"\x00not msgpack").feed("track", _track(1, 10, 2.0))
    run(node, IbvsSettings())
    assert node.counters()["track"].undecodable == 1
    assert [c.seq for c in node.published("cmd/velocity")] == [1]


def test_land_is_issued_once_after_dwelling_on_target_and_descending() -> None:
    node = _node()
    seq = 0
    nose_m = BEBOP2_MOUNT.offset_m[0]  # the drone's centre over the pad: its camera is ahead
    for k in range(40):  # 1.3 s at the reference view, 1 m up: dwell passes
        stamp = k * NS // 30
        node.feed("altitude", Altitude(stamp, seq, 1.0, "sim"))
        node.feed("track", _track(k, stamp, 1.0, x_m=nose_m))
        seq += 1
    low_m = 0.8 * LandingParams().land_altitude_m
    for k in range(40, 50):  # lower than the land altitude
        stamp = k * NS // 30
        node.feed("altitude", Altitude(stamp, seq, low_m, "sim"))
        node.feed("track", _track(k, stamp, low_m, x_m=nose_m))
        seq += 1
    run(node, IbvsSettings())
    lands = node.published("cmd/land")
    assert len(lands) == 1
    phases = [s.phase for s in node.published("ibvs/status")]
    assert "landing" in phases and phases[-1] == "landed"
    assert np.isfinite([s.error_norm for s in node.published("ibvs/status")]).all()


def _service(**settings) -> tuple[FakeNode, IbvsService]:
    node = FakeNode("ibvs")
    service = IbvsService(node, IbvsSettings(**settings))
    service.on_camera_info(CameraInfo.from_intrinsics(BEBOP2, 0, "sim"))
    service.on_state(VehicleState(0, "hovering", 90.0, "sim", True))
    for k in range(10):  # servoing, 0.3 s right of the pad, fresh frames
        stamp = k * NS // 30
        service.on_altitude(Altitude(stamp, k, 2.0, "sim"))
        service.on_track(_track(k, stamp, 2.0, x_m=0.3))
    return node, service


def test_a_track_older_than_the_bound_by_the_newest_input_stamp_is_held_not_servoed() -> None:
    node, service = _service(compensate_delay=True)
    service.on_altitude(Altitude(NS, 10, 2.0, "sim"))  # message time is now 1 s
    d = service.on_track(_track(10, 10 * NS // 30, 2.0, x_m=0.3))  # a frame 0.67 s old
    assert d is not None and "old: holding" in d.reason
    assert node.published("cmd/velocity")[-1].vz_mps == 0.0


def test_a_state_handed_over_before_a_late_track_does_not_change_its_command() -> None:
    # The replay does not know whether a state came before or after a track: its stamp
    # must not move the step time (with it, this late frame would be held as too old).
    commands = []
    for state_first in (False, True):
        node, service = _service(compensate_delay=True)
        late = _track(10, 9 * NS // 30 + NS // 30, 2.0, x_m=0.3)
        if state_first:
            service.on_state(
                VehicleState(late.stamp_ns + 6 * NS // 10, "hovering", 90.0, "sim", True)
            )
        d = service.on_track(late)
        assert d is not None and "old" not in d.reason
        commands.append(node.published("cmd/velocity")[-1])
    assert commands[0] == commands[1]


def test_altitude_after_frames_stopped_sends_a_hold_unless_compensation_is_off() -> None:
    for compensate, holds in ((True, 1), (False, 0)):
        node, service = _service(compensate_delay=compensate)
        sent = len(node.published("cmd/velocity"))
        service.on_altitude(Altitude(9 * NS // 30 + NS // 5, 10, 2.0, "sim"))  # 0.2 s: fine
        service.on_altitude(Altitude(9 * NS // 30 + 6 * NS // 10, 11, 2.0, "sim"))  # 0.6 s
        cmds = node.published("cmd/velocity")[sent:]
        assert len(cmds) == holds
        if holds:
            assert cmds[0].vz_mps == 0.0 and np.hypot(cmds[0].vx_mps, cmds[0].vy_mps) < 0.1
            # stamped with the newest features' frame, so the next track's command is not
            # older than it (the bridge obeys none older than the last it obeyed)
            assert (cmds[0].seq, cmds[0].stamp_ns) == (9, 9 * NS // 30)


def test_the_status_names_the_newest_altitude_handled_before_the_step() -> None:
    node = FakeNode("ibvs")
    service = IbvsService(node, IbvsSettings())
    service.on_camera_info(CameraInfo.from_intrinsics(BEBOP2, 0, "sim"))
    service.on_state(VehicleState(0, "hovering", 90.0, "sim", True))
    service.on_track(_track(0, 0, 2.0))  # no altitude yet
    service.on_altitude(Altitude(NS // 10, 7, 2.0, "sim"))
    service.on_altitude(Altitude(0, 6, 2.1, "sim"))  # late, out of order: 7 stays the newest
    service.on_track(_track(1, NS // 30, 2.0))
    status = node.published("ibvs/status")
    assert [s.altitude_seq for s in status] == [-1, 7]
    assert status[1].z_m == 2.1  # the reading at the frame's stamp, the late one
