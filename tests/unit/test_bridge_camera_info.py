"""The bridge's ``--camera-info FILE``: what camera/info says, and the frames that match it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from helipad.calibrate import Board, Rectifier
from helipad.camera import BEBOP2, CameraIntrinsics, CameraModel
from helipad.pad import get_profile
from helipad.pcmd import Pcmd
from helipad.sim.boards import BoardRenderer, random_poses
from services.bebop_bridge.backend import Frame, Telemetry
from services.bebop_bridge.service import (
    Bridge,
    BridgeSettings,
    apply_camera_info,
    make_backend,
    run,
)
from services.bebop_bridge.sim import SimBackend
from services.camerainfo import write_camera_info
from services.common.runner import ServiceStartError
from services.common.testing import FakeNode

SMALL = CameraIntrinsics(640, 480, 500.0, 498.0, 318.0, 242.0)
DISTORTED = CameraModel(SMALL, "plumb_bob", (-0.15, 0.05, 0.0, 0.0, 0.0))


class _Camera:
    """A non-simulated backend whose frames come from a list (a real camera's stand-in)."""

    name = "bebop"
    camera_id = "bebop2"

    def __init__(self, images: list[np.ndarray], node: FakeNode) -> None:
        self.camera = BEBOP2
        self._images, self._node = list(images), node

    def start(self) -> None: ...

    def stop(self) -> None: ...

    def clock_ns(self) -> int:
        return round(self._node.now_s() * 1e9)

    def poll(self) -> Telemetry:
        frames = [Frame(i, self.clock_ns(), im) for i, im in enumerate(self._images)]
        self._images = []
        return Telemetry(frames=frames, flying_state="landed", connected=True)

    def send_pcmd(self, pcmd: Pcmd) -> None: ...

    def takeoff(self) -> None: ...

    def land(self) -> None: ...

    def emergency(self) -> None: ...


def _run_for(node: FakeNode, seconds: float) -> None:
    for _ in range(round(seconds * 60)):
        node.advance(1 / 60)


def test_the_sim_renders_and_announces_the_camera_of_the_file() -> None:
    node = FakeNode("bebop_bridge")
    _run_for(node, 0.1)
    settings = BridgeSettings(camera_info="unused-here.yaml")
    made = make_backend(settings, DISTORTED)
    assert isinstance(made, SimBackend) and made.camera == SMALL
    # The same backend on the node's scripted clock (stamps = scripted time).
    backend = SimBackend(
        get_profile("paper"),
        camera=DISTORTED.stream,
        monotonic_ns=lambda: round(node.now_s() * 1e9),
        epoch_ns=lambda: 0,
    )
    assert apply_camera_info(backend, DISTORTED, "wide") is None  # the sim renders rectified
    Bridge(node, settings, backend, DISTORTED).run()
    info = node.published("camera/info")[0]
    assert (info.camera_id, info.width_px, info.height_px) == ("wide", 640, 480)
    assert (info.fx_px, info.fy_px, info.cx_px, info.cy_px) == (500.0, 498.0, 318.0, 242.0)
    frames = node.published("camera/image")
    assert frames and all((f.width_px, f.height_px) == (640, 480) for f in frames)


def test_distorted_frames_of_a_real_camera_are_rectified_and_other_sizes_dropped() -> None:
    board = Board("chessboard", 8, 6, 0.03)
    rng = np.random.default_rng(2)
    raw = BoardRenderer(board, DISTORTED).render(random_poses(board, DISTORTED, 1, rng)[0])
    wrong = np.zeros((480, 856), np.uint8)
    node = FakeNode("bebop_bridge")
    _run_for(node, 0.2)
    backend = _Camera([raw, wrong, raw], node)
    rectifier = apply_camera_info(backend, DISTORTED, "wide")
    assert rectifier is not None
    bridge = Bridge(node, BridgeSettings(backend="bebop"), backend, DISTORTED, rectifier)
    bridge.run()
    frames = node.published("camera/image")
    assert [f.seq for f in frames] == [0, 2]  # the 856x480 frame is not this camera's
    assert np.array_equal(frames[0].to_array(), Rectifier(DISTORTED)(raw))
    assert not np.array_equal(frames[0].to_array(), raw)
    assert bridge.stats()["frames_wrong_size"] == 1
    assert node.published("camera/info")[0].camera_id == "wide"


def test_an_undistorted_camera_is_published_as_it_comes() -> None:
    node = FakeNode("bebop_bridge")
    backend = _Camera([], node)
    assert apply_camera_info(backend, CameraModel(SMALL), "plain") is None
    assert backend.camera == SMALL


def test_a_malformed_camera_info_file_stops_the_bridge_with_one_clear_line(tmp_path: Path):
    path = tmp_path / "cam.yaml"
    write_camera_info(path, CameraModel(SMALL), "x")
    path.write_text(path.read_text().replace("image_width: 640", "image_width: -3"))
    with pytest.raises(ServiceStartError, match="image_width"):
        run(FakeNode("bebop_bridge"), BridgeSettings(camera_info=str(path), pad="paper"))
    with pytest.raises(ServiceStartError, match="no such file"):
        run(FakeNode("bebop_bridge"), BridgeSettings(camera_info=str(tmp_path / "none.yaml")))


def test_without_camera_info_the_sim_keeps_the_bebop_camera() -> None:
    backend = make_backend(BridgeSettings())
    assert backend.camera == BEBOP2
    assert isinstance(backend, SimBackend) and backend.pad == get_profile("paper")


def test_helipad_up_hands_the_camera_info_file_to_the_bridge_only() -> None:
    from services.launch import RunOptions, service_specs

    specs = {s.name: s.args for s in service_specs(RunOptions(camera_info="/x/cam.yaml"))}
    bridge = specs["bebop_bridge"]
    assert bridge[bridge.index("--camera-info") + 1] == "/x/cam.yaml"
    others = [args for name, args in specs.items() if name != "bebop_bridge"]
    assert others and all("--camera-info" not in args for args in others)
    assert all("--camera-info" not in s.args for s in service_specs(RunOptions()))


def test_helipad_up_refuses_a_bad_camera_info_file_before_starting_anything(tmp_path, capsys):
    from services.cli import main

    bad = tmp_path / "cam.yaml"
    bad.write_text("image_width: 640\n")
    assert main(["up", "--camera-info", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "--camera-info" in err and "image_height" in err
