"""The bridge publishes the bebop backend's access units on camera/video beside the frames."""

from __future__ import annotations

import numpy as np

from helipad.camera import BEBOP2
from helipad.pcmd import Pcmd
from services.bebop_bridge.backend import Frame, Telemetry, VideoUnit
from services.bebop_bridge.service import Bridge, BridgeSettings
from services.common.testing import FakeNode

UNIT = b"\x00\x00\x00\x01\x65\x88\x84\x00"


class _Scripted:
    """A backend whose poll hands over two units and the one frame decoded from them."""

    name, camera, camera_id = "bebop", BEBOP2, "bebop2"

    def __init__(self) -> None:
        self.polled = False

    def start(self) -> None: ...

    def stop(self) -> None: ...

    def clock_ns(self) -> int:
        return 1_000

    def poll(self) -> Telemetry:
        if self.polled:
            return Telemetry(flying_state="landed", connected=True)
        self.polled = True
        image = np.zeros((480, 856), np.uint8)
        return Telemetry(
            frames=[Frame(8, 500, image)],
            video=[VideoUnit(7, 400, UNIT, True, "mono8"), VideoUnit(8, 500, UNIT, False, "mono8")],
            flying_state="landed",
            connected=True,
        )

    def send_pcmd(self, pcmd: Pcmd) -> None: ...

    def takeoff(self) -> None: ...

    def land(self) -> None: ...

    def emergency(self) -> None: ...


def _run(rectifier: object = None) -> FakeNode:
    node = FakeNode("bebop_bridge")
    bridge = Bridge(node, BridgeSettings(backend="bebop"), _Scripted(), rectifier=rectifier)  # type: ignore[arg-type]
    bridge.start()
    bridge.tick(node.now_s())
    return node


def test_every_unit_is_published_with_the_seq_and_stamp_of_its_frame() -> None:
    node = _run()
    video = node.published("camera/video")
    assert [(v.seq, v.stamp_ns, v.keyframe, v.data) for v in video] == [
        (7, 400, True, UNIT),
        (8, 500, False, UNIT),
    ]
    assert [(f.seq, f.stamp_ns) for f in node.published("camera/image")] == [(8, 500)]


def test_rectified_frames_are_not_what_the_units_decode_to_so_no_units_go_out() -> None:
    node = _run(rectifier=lambda image: image)
    assert node.published("camera/video") == []
    assert len(node.published("camera/image")) == 1
