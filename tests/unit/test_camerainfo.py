"""Camera-info YAML files (ROS camera_info layout): round trip, atomic write, every bad field."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from helipad.camera import BEBOP2, CameraIntrinsics, CameraModel
from services import camerainfo
from services.camerainfo import (
    CameraInfoError,
    camera_from_dict,
    camera_info_dict,
    load_camera_info,
    write_camera_info,
)

FISHEYE = CameraModel(
    CameraIntrinsics(640, 480, 230.5, 229.0, 321.2, 238.9),
    "equidistant",
    (0.04, -0.01, 0.003, -0.001),
)


@pytest.mark.parametrize("camera", [CameraModel(BEBOP2), FISHEYE], ids=["bebop2", "fisheye"])
def test_a_written_file_reads_back_as_the_same_camera(tmp_path: Path, camera) -> None:
    path = tmp_path / "cam.yaml"
    write_camera_info(path, camera, "front", comment="calibrated\nRMS 0.1 px")
    text = path.read_text()
    assert text.startswith("# calibrated\n# RMS 0.1 px\n")
    data = yaml.safe_load(text)
    assert data["distortion_model"] == camera.distortion_model
    assert data["camera_matrix"]["rows"] == 3 and len(data["projection_matrix"]["data"]) == 12
    assert load_camera_info(path) == (camera, "front")
    assert camera.distorted == (camera is FISHEYE)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cam.yaml"]  # no temporary left


def test_the_ros_bebop_calibration_file_is_read(tmp_path: Path) -> None:
    # As ROS camera_calibration writes it (the bebop_autonomy layout), 856x480, no distortion.
    path = tmp_path / "bebop.yaml"
    path.write_text(
        "image_width: 856\nimage_height: 480\ncamera_name: bebop_front\n"
        "camera_matrix:\n  rows: 3\n  cols: 3\n"
        "  data: [537.292878, 0.000000, 427.331854, 0.000000, 527.000348, 240.226888, 0, 0, 1]\n"
        "distortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n"
        "  data: [0, 0, 0, 0, 0]\n"
        "rectification_matrix:\n  rows: 3\n  cols: 3\n  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]\n"
        "projection_matrix:\n  rows: 3\n  cols: 4\n"
        "  data: [537.292878, 0, 427.331854, 0, 0, 527.000348, 240.226888, 0, 0, 0, 1, 0]\n"
    )
    camera, name = load_camera_info(path)
    assert name == "bebop_front" and camera.stream == BEBOP2 and not camera.distorted


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path: Path, monkeypatch) -> None:
    path = tmp_path / "cam.yaml"
    write_camera_info(path, CameraModel(BEBOP2), "old")
    before = path.read_bytes()

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(camerainfo.os, "fsync", broken)
    with pytest.raises(OSError, match="disk full"):
        write_camera_info(path, FISHEYE, "new")
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["cam.yaml"]


def _good() -> dict:
    return camera_info_dict(CameraModel(BEBOP2), "bebop2")


def _set(data: dict, dotted: str, value: object) -> dict:
    keys = dotted.split(".")
    target = data
    for k in keys[:-1]:
        target = target[int(k)] if isinstance(target, list) else target[k]
    last = keys[-1]
    if value is KeyError:
        del target[last]
    elif isinstance(target, list):
        target[int(last)] = value
    else:
        target[last] = value
    return data


@pytest.mark.parametrize(
    ("dotted", "value", "field"),
    [
        ("image_width", KeyError, "image_width"),
        ("image_width", 0, "image_width"),
        ("image_height", "480", "image_height"),
        ("image_height", True, "image_height"),
        ("camera_name", "", "camera_name"),
        ("camera_name", 7, "camera_name"),
        ("camera_matrix", KeyError, "camera_matrix"),
        ("camera_matrix", [1, 2, 3], "camera_matrix"),
        ("camera_matrix.rows", 2, "camera_matrix"),
        ("camera_matrix.data", [1.0] * 8, "camera_matrix"),
        ("camera_matrix.data.0", -5.0, "camera_matrix"),
        ("camera_matrix.data.1", 0.5, "camera_matrix"),
        ("camera_matrix.data.8", 2.0, "camera_matrix"),
        ("camera_matrix.data.4", float("nan"), "camera_matrix.data[4]"),
        ("camera_matrix.data.2", "x", "camera_matrix.data[2]"),
        ("distortion_model", "rational_polynomial", "distortion_model"),
        ("distortion_coefficients.cols", 4, "distortion_coefficients"),
        ("distortion_coefficients.data", [0, 0, 0, 0], "distortion_coefficients"),
        ("rectification_matrix.data", None, "rectification_matrix"),
        ("projection_matrix.cols", 3, "projection_matrix"),
        ("projection_matrix.data.3", -30.0, "projection_matrix"),
        ("projection_matrix.data.5", -1.0, "projection_matrix"),
        ("lens", "wide", "lens"),
    ],
)
def test_a_malformed_file_is_refused_by_the_name_of_the_bad_field(tmp_path, dotted, value, field):
    data = _set(_good(), dotted, value)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(CameraInfoError) as info:
        load_camera_info(path)
    assert info.value.field == field
    assert str(path) in str(info.value) and field in str(info.value)


def test_projection_of_another_size_or_a_coefficient_count_mismatch_is_refused() -> None:
    data = _good()
    data["distortion_model"] = "equidistant"  # 4 coefficients, the file has 5
    with pytest.raises(CameraInfoError, match="distortion_coefficients"):
        camera_from_dict(data)


@pytest.mark.parametrize(
    ("content", "problem"),
    [
        (None, "no such file"),
        ("", "got empty"),
        ("[1, 2]", "got list"),
        ("a: [1, 2", "bad YAML"),
        (b"\xff\xfe\x00", "cannot read"),
    ],
)
def test_an_unreadable_file_is_one_clear_error(tmp_path: Path, content, problem) -> None:
    path = tmp_path / "cam.yaml"
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif content is not None:
        path.write_text(content)
    with pytest.raises(CameraInfoError, match=problem) as info:
        load_camera_info(path)
    assert info.value.field == "<file>"
