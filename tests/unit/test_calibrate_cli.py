"""``helipad calibrate`` on folders and videos of rendered boards, and on broken sources."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from helipad.calibrate import Board
from helipad.camera import CameraIntrinsics, CameraModel
from helipad.sim.boards import BoardRenderer, random_poses
from services.camerainfo import load_camera_info
from services.cli import main

TRUTH = CameraModel(
    CameraIntrinsics(400, 300, 352.0, 349.0, 203.1, 148.4), "plumb_bob", (-0.1, 0.02, 0.0, 0.0, 0.0)
)
BOARD = Board("chessboard", 7, 5, 0.03)
ARGS = ["--board", "chessboard", "--cols", "7", "--rows", "5", "--square-m", "0.03"]


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    """12 views of the board, one frame without it, one file that is not an image."""
    d = tmp_path_factory.mktemp("views")
    rng = np.random.default_rng(4)
    renderer = BoardRenderer(BOARD, TRUTH)
    for i, pose in enumerate(random_poses(BOARD, TRUTH, 12, rng)):
        cv2.imwrite(str(d / f"view{i:02d}.png"), renderer.render(pose, rng))
    cv2.imwrite(str(d / "empty.png"), np.full((300, 400), 120, np.uint8))
    (d / "broken.jpg").write_bytes(b"not a jpeg")
    (d / "notes.txt").write_text("ignored: not an image name")
    return d


def _calibrate(capsys, source: Path | str, out: Path, *extra: str) -> tuple[int, str, str]:
    code = main(["calibrate", str(source), *ARGS, "--out", str(out), *extra])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_a_folder_of_board_views_gives_a_camera_info_file(folder, tmp_path, capsys) -> None:
    out = tmp_path / "cam.yaml"
    code, stdout, err = _calibrate(capsys, folder, out, "--json")
    assert code == 0, err
    summary = json.loads(stdout.strip().splitlines()[-1])
    assert summary["not_found"] == ["empty.png"] and summary["unreadable"] == ["broken.jpg"]
    assert summary["frames"] == 14 and summary["views_used"] == 12
    assert "board not found in 1 frames: empty.png" in stdout
    camera, name = load_camera_info(out)
    assert name == "cam" and camera.distortion_model == "plumb_bob"
    for field in ("fx_px", "fy_px", "cx_px", "cy_px"):
        found, truth = getattr(camera.intrinsics, field), getattr(TRUTH.intrinsics, field)
        assert abs(found / truth - 1) < 0.005, field
    assert summary["rms_px"] < 0.2
    assert out.read_text().startswith("# helipad calibrate: pinhole from 12 views")


def test_a_video_of_board_views_is_calibrated_too(folder, tmp_path, capsys) -> None:
    video = tmp_path / "board.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (400, 300))
    for path in sorted(folder.glob("*.png")):
        frame = cv2.imread(str(path))
        writer.write(frame)
        writer.write(frame)  # a still board: the duplicate adds nothing and is dropped
    writer.release()
    code, stdout, err = _calibrate(capsys, video, tmp_path / "v.yaml", "--json", "--name", "cam0")
    assert code == 0, err
    summary = json.loads(stdout.strip().splitlines()[-1])
    assert summary["frames"] == 26 and summary["views_used"] == 12
    assert summary["not_found"] == ["frame 0", "frame 1"]  # empty.png sorts first
    assert load_camera_info(tmp_path / "v.yaml")[1] == "cam0"
    code, stdout, err = _calibrate(capsys, video, tmp_path / "v2.yaml", "--json", "--every", "2")
    assert code == 0, err
    summary = json.loads(stdout.strip().splitlines()[-1])
    assert summary["frames"] == 13 and summary["views_used"] == 12
    assert summary["not_found"] == ["frame 0"] and summary["views"][0] == "frame 2"


def test_too_few_views_is_one_line_exit_2_and_no_file(folder, tmp_path, capsys) -> None:
    few = tmp_path / "few"
    few.mkdir()
    for path in sorted(folder.glob("view*.png"))[:5]:
        shutil.copy(path, few)
    out = tmp_path / "cam.yaml"
    out.write_text("old: file\n")
    code, stdout, err = _calibrate(capsys, few, out)
    assert code == 2 and stdout == ""
    assert len(err.strip().splitlines()) == 1 and "at least 8 needed" in err
    assert out.read_text() == "old: file\n"  # never replaced by a failed calibration


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda d: d / "missing", "no such file or folder"),
        (lambda d: (d / "empty").mkdir() or d / "empty", "no images"),
        (lambda d: (d / "clip.mp4").write_text("text") and d / "clip.mp4", "as a video"),
        (
            lambda d: (
                cv2.imwrite(str(d / "one.png"), np.zeros((50, 50), np.uint8)) and d / "one.png"
            ),
            "0 distinct board views",
        ),
    ],
    ids=["missing", "empty-folder", "not-a-video", "no-board"],
)
def test_an_unusable_source_is_one_clear_line_and_exit_2(tmp_path, capsys, make, message):
    code, stdout, err = _calibrate(capsys, make(tmp_path), tmp_path / "cam.yaml")
    assert code == 2 and stdout == ""
    assert len(err.strip().splitlines()) == 1 and message in err
    assert not (tmp_path / "cam.yaml").exists()


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--cols", "2"], "cols"),
        (["--every", "0"], "--every"),
        (["--board", "charuco", "--dict", "DICT_BAD"], "dictionary"),
    ],
)
def test_bad_options_are_refused_before_reading(folder, tmp_path, capsys, extra, message):
    code, _, err = _calibrate(capsys, folder, tmp_path / "cam.yaml", *extra)
    assert code == 2 and message in err


def test_an_output_folder_that_does_not_exist_is_refused(folder, tmp_path, capsys) -> None:
    code, _, err = _calibrate(capsys, folder, tmp_path / "nope" / "cam.yaml")
    assert code == 2 and "no directory" in err
