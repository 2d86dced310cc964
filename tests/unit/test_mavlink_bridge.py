"""The bridge with a velocity-flying backend (the ``mavlink`` one's interface), through
``FakeNode``: the gate's output reaches ``send_velocity`` (None when it says hover), the
tracker's tracks reach ``on_track``; and the mavlink settings reject bad input."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from helipad.camera import BEBOP2
from helipad.pcmd import Pcmd
from schemas import HoverCommand, ResumeCommand, Track, VelocityCommand
from schemas.messages import corners_from_array
from services.bebop_bridge.backend import Telemetry
from services.bebop_bridge.mavlink import camera_source
from services.bebop_bridge.service import Bridge, BridgeSettings
from services.common.testing import FakeNode


class RecordingBackend:
    """Airborne from the start; records what the bridge hands it."""

    name = "mavlink"
    camera = BEBOP2
    camera_id = "test"

    def __init__(self, node: FakeNode) -> None:
        self.node = node
        self.velocities: list[tuple[float, Any]] = []
        self.tracks: list[Track] = []
        self.pcmds: list[Pcmd] = []
        self.resumes = 0

    def start(self) -> None: ...
    def stop(self) -> None: ...
    def takeoff(self) -> None: ...
    def land(self) -> None: ...
    def emergency(self) -> None: ...

    def clock_ns(self) -> int:
        return round(self.node.now_s() * 1e9)

    def poll(self) -> Telemetry:
        return Telemetry(flying_state="hovering", connected=True)

    def send_pcmd(self, pcmd: Pcmd) -> None:
        self.pcmds.append(pcmd)

    def send_velocity(self, v: Any) -> None:
        self.velocities.append((self.node.now_s(), None if v is None else np.array(v)))

    def on_track(self, track: Track) -> None:
        self.tracks.append(track)

    def resume(self) -> None:
        self.resumes += 1


def _track(seq: int) -> Track:
    uv = np.tile([[400.0, 240.0]], (12, 1)) + np.arange(24, dtype=np.float64).reshape(12, 2)
    return Track(
        seq * 33_000_000, seq, "tracking", "", (0.0, 0.0, 1.0, 1.0), corners_from_array(uv), 0
    )


def test_the_gate_output_goes_to_send_velocity_and_a_hover_is_none() -> None:
    node = FakeNode("bebop_bridge")
    node.set_alive("ibvs", True)
    t = 0.0
    for i in range(30):  # 1 s of commands at 30 Hz, vx 3 m/s: clamped to 1
        node.feed("cmd/velocity", VelocityCommand(round(t * 1e9), i, 3.0, 0.0, 0.1, 0.2))
        node.feed("track", _track(i))
        node.advance(1 / 30)
        t += 1 / 30
    node.feed("cmd/hover", HoverCommand(round(t * 1e9), "operator"))
    hover_at = t
    for i in range(30, 45):
        node.feed("cmd/velocity", VelocityCommand(round(t * 1e9), i, 0.5, 0.0, 0.0, 0.0))
        node.advance(1 / 30)
        t += 1 / 30
    node.feed("cmd/resume", ResumeCommand(round(t * 1e9), "operator"))
    node.advance(0.2)
    backend = RecordingBackend(node)
    Bridge(node, BridgeSettings(backend="sim"), backend).run()

    assert not backend.pcmds  # never a PCMD: the autopilot flies the velocity itself
    flown = [v for s, v in backend.velocities if 0.1 < s < hover_at and v is not None]
    assert len(flown) >= 15
    assert all(v[0] == pytest.approx(1.0) and v[3] == pytest.approx(0.2) for v in flown)
    after = [v for s, v in backend.velocities if s > hover_at + 0.06]
    assert after and all(v is None for v in after)  # held, then no command since the resume
    assert [tr.seq for tr in backend.tracks] == list(range(30))
    assert backend.resumes == 1  # cmd/resume reaches the backend (its override latch)


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("mavlink_connect", "udp:nowhere", "connect"),
        ("mavlink_connect", "http://x:1", "connect"),
        ("mavlink_mode", "position", "mavlink_mode"),
        ("camera", "ftp://x", "camera"),
        ("system_id", 300, "system_id"),
    ],
)
def test_bad_mavlink_settings_are_one_line_errors(field: str, value: Any, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        BridgeSettings(backend="mavlink", **{field: value})


def test_camera_sources_are_parsed() -> None:
    assert camera_source("rtp://127.0.0.1:5600") == ("rtp", ("127.0.0.1", 5600))
    assert camera_source("udp://@:5600") == ("rtp", ("0.0.0.0", 5600))
    assert camera_source("/dev/video2") == ("v4l2", "/dev/video2")
    assert camera_source("sim") == ("sim", None)


@pytest.mark.parametrize(
    ("argv", "word"),
    [
        (["--connect", "serial-ish"], "connect"),
        (["--video-to", "nohost"], "video_to"),
        (["--takeoff-alt", "99"], "takeoff_alt"),
        (["--system-id", "0"], "system_id"),
    ],
)
def test_fake_autopilot_command_refuses_bad_flags_in_one_line(capsys, argv, word) -> None:
    from services.fake_autopilot.__main__ import main

    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and word in err[0]


def _centred_track(dx_px: float, dy_px: float) -> Track:
    from helipad.pad import PAPER

    cam = BEBOP2
    model = PAPER.corners_m()  # the pad's 12 corners, metres, seen from 2 m straight above
    uv = np.column_stack(
        [
            cam.cx_px + dx_px + model[:, 0] * cam.fx_px / 2.0,
            cam.cy_px + dy_px + model[:, 1] * cam.fy_px / 2.0,
        ]
    )
    return Track(0, 0, "tracking", "", (0.0, 0.0, 1.0, 1.0), corners_from_array(uv), 0)


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_landing_target_puts_the_pad_where_each_autopilot_wants_it(autopilot: str) -> None:
    from services.bebop_bridge.mavlink import MavlinkBackend, MavlinkOptions
    from services.bebop_bridge.mavproto import mav

    # The camera 0.10 m ahead of the vehicle's centre and 0.05 m to its left (FLU).
    backend = MavlinkBackend(MavlinkOptions(mode="target", mount_offset_m=(0.10, 0.05, 0.0)))
    backend._v.autopilot = autopilot
    # The pad 0.2 * fx px right of the image centre, seen from 2 m: 0.4 m to the camera's
    # right, so 0.10 m ahead of and 0.35 m to the right of the vehicle's centre.
    track = _centred_track(0.2 * BEBOP2.fx_px, 0.0)
    ned = np.array([1.0, 2.0, -2.0])
    msg = backend._landing_target(track, 2.0, ned, yaw=np.pi / 2)  # heading east
    assert msg.position_valid == 1
    assert msg.angle_x == pytest.approx(np.arctan(0.2), abs=1e-3)  # the camera's own
    if autopilot == "px4":
        assert msg.frame == mav.MAV_FRAME_LOCAL_NED
        # Ahead of an east-heading vehicle is east, its right is south.
        assert (msg.x, msg.y, msg.z) == pytest.approx((0.65, 2.1, 0.0), abs=1e-3)
    else:
        assert msg.frame == mav.MAV_FRAME_BODY_FRD
        assert (msg.x, msg.y, msg.z) == pytest.approx((0.10, 0.35, 2.0), abs=1e-3)
        # ArduPilot divides x, y, z by the distance: the same vector's length.
        assert msg.distance == pytest.approx(np.linalg.norm((0.10, 0.35, 2.0)), abs=1e-3)


def test_the_landing_target_offset_is_the_servo_s_mount_setting_by_default() -> None:
    from helipad.servo_settings import ServoSettings
    from services.bebop_bridge.mavlink import MavlinkOptions

    assert BridgeSettings().mount_offset_m == ServoSettings().mount_offset_m
    assert MavlinkOptions().mount_offset_m == ServoSettings().mount_offset_m
    moved = BridgeSettings(backend="mavlink", mount_offset_m=(0.2, 0.0, 0.0))
    assert moved.mavlink_options().mount_offset_m == (0.2, 0.0, 0.0)
    for bad in ((0.1, 0.0), (float("nan"), 0.0, 0.0), (5.0, 0.0, 0.0)):
        with pytest.raises(ValueError, match="mount_offset_m"):
            BridgeSettings(backend="mavlink", mount_offset_m=bad)


def test_the_sim_camera_renders_the_pad_below_the_vehicle() -> None:
    from helipad.detect import detect
    from helipad.pad import PAPER
    from services.bebop_bridge.mavlink import SimCamera

    cam = SimCamera(PAPER, BEBOP2)
    above = cam.render(0.3, -0.2, 2.0, 0.4)  # 0.3 m north, 0.2 m west of the pad
    assert above.shape == (480, 856) and above.dtype == np.uint8
    det = detect(above, PAPER)
    assert det, "the pad is not found in the sim camera's frame"
    centre = np.asarray(det.corners_uv, dtype=np.float64).mean(axis=0)
    # North of the pad the pad is behind the nose, i.e. down the image (camera top = nose).
    assert centre[1] > BEBOP2.cy_px + 30
    assert not detect(cam.render(8.0, 8.0, 2.0, 0.0), PAPER)
