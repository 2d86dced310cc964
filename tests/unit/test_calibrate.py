"""helipad.calibrate on rendered board views through cameras with known intrinsics."""

from __future__ import annotations

import numpy as np
import pytest

from helipad.calibrate import (
    MIN_VIEWS,
    Board,
    BoardView,
    Rectifier,
    calibrate,
    check_views,
    find_board,
    select_views,
    view_features,
)
from helipad.camera import CameraIntrinsics, CameraModel
from helipad.sim.boards import BoardPose, BoardRenderer, project, random_poses

W, H = 480, 360
PINHOLE = CameraModel(
    CameraIntrinsics(W, H, 410.0, 404.0, 243.7, 176.2),
    "plumb_bob",
    (-0.15, 0.06, 0.0012, -0.0009, 0.0),
)
FISHEYE = CameraModel(
    CameraIntrinsics(W, H, 230.0, 228.5, 238.4, 183.9), "equidistant", (0.04, -0.015, 0.008, -0.002)
)
#: ChArUco corners (OpenCV's refinement) need larger squares than a chessboard's: with
#: about 30 px squares and 4 px between marker and corner, errors reach 1 %.
PINHOLE_VGA = CameraModel(
    CameraIntrinsics(640, 480, 540.0, 535.0, 322.4, 236.9),
    "plumb_bob",
    (-0.15, 0.06, 0.0012, -0.0009, 0.0),
)
CHESS = Board("chessboard", 8, 6, 0.03)
CHARUCO = Board("charuco", 9, 7, 0.03, 0.022, "DICT_4X4_50")


def _views(board: Board, camera: CameraModel, n: int, seed: int) -> list[BoardView]:
    rng = np.random.default_rng(seed)
    renderer = BoardRenderer(board, camera)
    return [find_board(renderer.render(p, rng), board) for p in random_poses(board, camera, n, rng)]


def _assert_within(found: CameraIntrinsics, truth: CameraIntrinsics, rel: float) -> None:
    for name in ("fx_px", "fy_px", "cx_px", "cy_px"):
        a, b = getattr(found, name), getattr(truth, name)
        assert abs(a / b - 1) < rel, f"{name}: {a:.3f} vs {b:.3f}"


@pytest.mark.parametrize(
    ("board", "camera", "model"),
    [(CHESS, PINHOLE, "pinhole"), (CHARUCO, PINHOLE_VGA, "pinhole"), (CHESS, FISHEYE, "fisheye")],
    ids=["chessboard-pinhole", "charuco-pinhole", "chessboard-fisheye"],
)
def test_intrinsics_are_recovered_within_half_a_percent(board, camera, model):
    views = _views(board, camera, 12, seed=7)
    assert all(views), [v.reason for v in views if not v]
    w, h = camera.intrinsics.width_px, camera.intrinsics.height_px
    feats = [view_features(v, w, h) for v in views]
    assert check_views(feats) == ""
    result = calibrate(views, w, h, model)
    assert result, result.reason
    assert result.camera is not None
    assert result.camera.distortion_model == camera.distortion_model
    _assert_within(result.camera.intrinsics, camera.intrinsics, 0.005)
    assert result.rms_px < 0.15
    assert result.views_used == 12 and len(result.view_rms_px) == 12


def test_a_frame_without_the_board_is_a_falsy_view_with_its_reason():
    blank = np.full((H, W), 128, np.uint8)
    assert not find_board(blank, CHESS) and "not found" in find_board(blank, CHESS).reason
    assert not find_board(blank, CHARUCO) and "ChArUco" in find_board(blank, CHARUCO).reason


def test_too_few_views_is_a_falsy_calibration_not_an_exception():
    views = _views(CHESS, PINHOLE, MIN_VIEWS - 1, seed=1)
    result = calibrate(views, W, H)
    assert not result and f"at least {MIN_VIEWS}" in result.reason


def test_views_with_the_board_always_square_to_the_camera_are_refused():
    rng = np.random.default_rng(3)
    poses = random_poses(CHESS, PINHOLE, 10, rng, max_tilt_deg=0.5)
    renderer = BoardRenderer(CHESS, PINHOLE)
    feats = [view_features(find_board(renderer.render(p), CHESS), W, H) for p in poses]
    assert "tilted" in check_views(feats)


def test_select_views_drops_near_duplicates_and_keeps_distinct_ones():
    rng = np.random.default_rng(0)
    distinct = rng.uniform(0, 1, (10, 5))
    feats = np.vstack([distinct, distinct + 1e-4])  # every view twice (consecutive frames)
    keep = select_views(feats)
    assert len(keep) == 10
    assert len(select_views(feats, max_views=8)) == 8


def test_rectifier_maps_a_distorted_frame_onto_the_pinhole_camera():
    pose = random_poses(CHESS, PINHOLE, 1, np.random.default_rng(5), max_tilt_deg=20)[0]
    raw = BoardRenderer(CHESS, PINHOLE).render(pose)
    rect = Rectifier(PINHOLE)(raw)
    view = find_board(rect, CHESS)
    assert view
    ideal = project(CameraModel(PINHOLE.intrinsics), pose, CHESS.corners_m())
    assert np.abs(view.image_uv - ideal).max() < 0.3
    unrectified = find_board(raw, CHESS)
    assert np.abs(unrectified.image_uv - ideal).max() > 2.0  # the distortion was real


def test_rendered_corners_are_where_the_camera_model_projects_them():
    pose = BoardPose(np.array([0.3, -0.2, 0.1]), np.array([-0.08, -0.05, 0.45]))
    for camera in (PINHOLE, FISHEYE):
        view = find_board(BoardRenderer(CHESS, camera).render(pose), CHESS)
        assert np.abs(view.image_uv - project(camera, pose, CHESS.corners_m())).max() < 0.2


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"kind": "circles"}, "kind"),
        ({"cols": 2}, "cols"),
        ({"square_m": 0.0}, "square_m"),
        ({"kind": "charuco", "marker_m": 0.05}, "marker_m"),
        ({"kind": "charuco", "dictionary": "DICT_NOPE"}, "dictionary"),
        ({"kind": "charuco", "cols": 20, "rows": 20, "dictionary": "DICT_4X4_50"}, "too few"),
    ],
)
def test_a_bad_board_is_refused_by_name(kwargs, match):
    args = {"kind": "chessboard", "cols": 8, "rows": 6, "square_m": 0.03, **kwargs}
    with pytest.raises(ValueError, match=match):
        Board(**args)


def test_calibrate_rejects_an_unknown_model():
    with pytest.raises(ValueError, match="model"):
        calibrate([], W, H, "orthographic")
