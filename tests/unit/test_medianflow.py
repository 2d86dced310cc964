"""Median Flow (Kalal et al. 2010) on synthetic textured images moved by known warps."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from helipad.medianflow import (
    FlowFrame,
    MedianFlowParams,
    build_frame,
    grid_points,
    median_flow,
    patch_ncc,
)

H, W = 480, 856
BOX = np.array([300.0, 150.0, 200.0, 180.0])
BOX_CENTER = BOX[:2] + BOX[2:] / 2


def texture(seed: int, sigma_px: float = 3.0) -> np.ndarray:
    """Smooth random texture filling the 0-255 range (like a paved ground)."""
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.random((H, W)).astype(np.float32), (0, 0), sigma_px)
    return cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)


def similarity(shift_uv=(0.0, 0.0), scale=1.0, rot_rad=0.0, center=BOX_CENTER) -> np.ndarray:
    """2x3 warp: rotate (u towards v) and scale about ``center``, then shift."""
    c, s = scale * np.cos(rot_rad), scale * np.sin(rot_rad)
    A = np.array([[c, -s], [s, c]])
    t = np.asarray(center) + np.asarray(shift_uv) - A @ np.asarray(center)
    return np.column_stack([A, t])


def warp(img: np.ndarray, M: np.ndarray) -> np.ndarray:
    return cv2.warpAffine(img, M, (W, H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)


def step(img0, img1, box=BOX, params=None):
    params = params or MedianFlowParams()
    return median_flow(build_frame(img0, params), build_frame(img1, params), box, params)


@pytest.mark.parametrize("shift_uv", [(4.0, -3.0), (18.0, 9.5), (-12.25, 20.0), (0.0, 0.0)])
def test_recovers_translation_to_a_tenth_of_a_pixel(shift_uv):
    img = texture(1)
    res = step(img, warp(img, similarity(shift_uv)))
    assert res, res.reason
    np.testing.assert_allclose(res.shift_uv, shift_uv, atol=0.1)
    np.testing.assert_allclose(res.box_xywh[:2], BOX[:2] + shift_uv, atol=0.1)
    assert res.scale == pytest.approx(1.0, abs=0.003)


def test_a_motion_guess_seeds_the_search_and_a_wrong_one_falls_back_to_it():
    img = texture(1)
    f0, f1 = build_frame(img), build_frame(warp(img, similarity((30.0, -20.0), 1.02, 0.02)))
    full = median_flow(f0, f1, BOX)
    assert full, full.reason
    near = median_flow(f0, f1, BOX, guess_shift_uv=(27.0, -18.0))  # a few px off
    assert near, near.reason
    np.testing.assert_allclose(near.box_xywh, full.box_xywh, atol=0.1)
    # 50 px off: the seeded two-level search cannot reach it and fails, so the
    # whole search runs: the answer is the unseeded one.
    far = median_flow(f0, f1, BOX, guess_shift_uv=(-5.0, 15.0))
    np.testing.assert_array_equal(far.box_xywh, full.box_xywh)
    with pytest.raises(ValueError, match="guess_shift_uv"):
        median_flow(f0, f1, BOX, guess_shift_uv=(np.nan, 0.0))


@pytest.mark.parametrize("scale", [0.97, 1.0, 1.035])
def test_recovers_scale_change_and_scales_box_about_its_centre(scale):
    img = texture(2)
    res = step(img, warp(img, similarity(scale=scale)))
    assert res, res.reason
    assert res.scale == pytest.approx(scale, abs=0.003)
    np.testing.assert_allclose(res.box_xywh[2:], BOX[2:] * scale, rtol=0.004)
    new_center = res.box_xywh[:2] + res.box_xywh[2:] / 2
    np.testing.assert_allclose(new_center, BOX_CENTER, atol=0.5)


@pytest.mark.parametrize("deg", [-3.0, 1.5, 3.0])
def test_recovers_in_plane_rotation_with_u_towards_v_positive(deg):
    img = texture(3)
    res = step(img, warp(img, similarity(rot_rad=np.radians(deg))))
    assert res, res.reason
    assert np.degrees(res.rotation_rad) == pytest.approx(deg, abs=0.1)


def test_similarity_maps_kept_points_onto_their_matches():
    img = texture(4)
    M = similarity((6.0, -4.0), 1.02, np.radians(2.0))
    res = step(img, warp(img, M))
    assert res, res.reason
    S = res.similarity()
    mapped = res.points_prev_uv @ S[:, :2].T + S[:, 2]
    assert np.median(np.linalg.norm(mapped - res.points_next_uv, axis=1)) < 0.3
    # ...and agrees with the true warp at the box corners.
    corners = np.array([[300, 150], [500, 150], [500, 330], [300, 330]], float)
    est = corners @ S[:, :2].T + S[:, 2]
    true = corners @ M[:, :2].T + M[:, 2]
    assert np.max(np.linalg.norm(est - true, axis=1)) < 1.0


def test_similarity_with_a_given_rotation_keeps_the_estimated_scale_and_centre():
    img = texture(4)
    res = step(img, warp(img, similarity((6.0, -4.0), 1.02, np.radians(2.0))))
    assert res, res.reason
    S = res.similarity(np.radians(10.0))
    np.testing.assert_array_equal(S, replace(res, rotation_rad=np.radians(10.0)).similarity())
    assert np.hypot(S[0, 0], S[1, 0]) == pytest.approx(res.scale)
    c_next = res.box_xywh[:2] + 0.5 * res.box_xywh[2:]
    np.testing.assert_allclose(S[:, :2] @ (c_next - res.shift_uv) + S[:, 2], c_next)


def test_tracks_a_box_over_sixty_frames_of_combined_motion_without_drift():
    params = MedianFlowParams()
    img = texture(5)
    box = BOX.copy()
    prev = build_frame(img, params)
    truth = np.eye(3)
    for k in range(1, 61):
        # 1.5 deg/frame (45 deg/s at 30 fps), 0.5 % zoom, drifting shift.
        inc = np.vstack(
            [similarity((3.0, -1.0 + 0.05 * k), 1.005, np.radians(1.5), (428, 240)), [0, 0, 1]]
        )
        truth = inc @ truth
        nxt = build_frame(warp(img, truth[:2]), params)
        res = median_flow(prev, nxt, box, params)
        assert res, f"frame {k}: {res.reason}"
        box, prev = res.box_xywh, nxt
    true_center = truth[:2, :2] @ BOX_CENTER + truth[:2, 2]
    est_center = box[:2] + box[2:] / 2
    true_scale = np.sqrt(abs(np.linalg.det(truth[:2, :2])))
    assert np.linalg.norm(est_center - true_center) < 2.0
    assert box[2] / BOX[2] == pytest.approx(true_scale, rel=0.02)


def test_median_ignores_a_third_of_the_box_moving_differently():
    img = texture(6)
    moved = warp(img, similarity((8.0, 5.0)))
    other = warp(texture(7), similarity((-10.0, 0.0)))
    # An occluder over the left third of the box, moving its own way.
    moved[150:330, 300:366] = other[150:330, 300:366]
    res = step(img, moved)
    assert res, res.reason
    np.testing.assert_allclose(res.shift_uv, (8.0, 5.0), atol=0.25)


def test_fails_when_the_next_frame_is_unrelated():
    res = step(texture(8), texture(9))
    assert not res
    assert res.reason
    np.testing.assert_array_equal(res.box_xywh, BOX)


def test_fails_with_too_few_points_on_a_flat_image():
    flat = np.full((H, W), 128, np.uint8)
    res = step(flat, flat)
    assert not res
    assert "too few points" in res.reason


def test_fails_when_the_box_leaves_the_frame():
    img = texture(10)
    box = np.array([700.0, 150.0, 150.0, 150.0])
    res = step(img, warp(img, similarity((100.0, 0.0))), box=box)
    assert not res
    assert res.reason
    res = step(img, img, box=np.array([840.0, 150.0, 150.0, 150.0]))
    assert not res
    assert "outside the frame" in res.reason


def test_fails_on_an_implausible_scale_step():
    img = texture(11)
    params = MedianFlowParams(max_scale_step=1.05)
    res = step(img, warp(img, similarity(scale=1.12)), params=params)
    assert not res
    assert "scale" in res.reason or "FB" in res.reason or "too few" in res.reason


def test_fails_rather_than_reporting_a_wrong_box_when_motion_exceeds_the_search():
    img = texture(12)
    # Without a pyramid, LK cannot reach a 40 px jump; it settles on a wrong
    # spot both ways (small FB error) but the patches there do not match.
    params = MedianFlowParams(search_margin_px=5.0, max_level=0)
    res = step(img, warp(img, similarity((40.0, 0.0))), params=params)
    assert not res
    assert res.reason


def test_build_frame_holds_a_pyramid_of_halving_levels():
    params = MedianFlowParams(max_level=3)
    f = build_frame(texture(13), params)
    assert isinstance(f, FlowFrame)
    assert f.max_level == 3
    assert [lv.shape for lv in f.levels] == [(480, 856), (240, 428), (120, 214), (60, 107)]
    # Levels stop before they get smaller than two LK windows.
    small = build_frame(np.zeros((40, 60), np.uint8), MedianFlowParams(max_level=5))
    assert [lv.shape for lv in small.levels] == [(40, 60), (20, 30)]
    assert f.gray is f.levels[0]


def test_same_frame_objects_give_the_same_answer_when_reused():
    params = MedianFlowParams()
    img = texture(14)
    f0, f1 = build_frame(img, params), build_frame(warp(img, similarity((3.0, 2.0))), params)
    r1 = median_flow(f0, f1, BOX, params)
    r2 = median_flow(f0, f1, BOX, params)
    np.testing.assert_array_equal(r1.box_xywh, r2.box_xywh)
    np.testing.assert_array_equal(f0.gray, img)  # frames are not modified


def test_grid_points_cover_the_box_at_cell_centres():
    pts = grid_points([10.0, 20.0, 100.0, 50.0], 10)
    assert pts.shape == (100, 2) and pts.dtype == np.float32
    assert pts[:, 0].min() == pytest.approx(15.0) and pts[:, 0].max() == pytest.approx(105.0)
    assert pts[:, 1].min() == pytest.approx(22.5) and pts[:, 1].max() == pytest.approx(67.5)


def test_patch_ncc_is_one_for_equal_minus_one_for_inverted_zero_for_flat():
    img = texture(15)
    pts = np.array([[100.0, 100.0], [400.0, 300.0], [0.0, 0.0]])
    np.testing.assert_allclose(patch_ncc(img, pts, img, pts, 11), 1.0, atol=1e-9)
    np.testing.assert_allclose(patch_ncc(img, pts, 255 - img, pts, 11), -1.0, atol=1e-9)
    flat = np.zeros_like(img)
    np.testing.assert_array_equal(patch_ncc(img, pts, flat, pts, 11), 0.0)
    # A flat grey patch's centred sums are exactly zero too (from exact integer sums).
    np.testing.assert_array_equal(patch_ncc(img, pts, np.full_like(img, 77), pts, 11), 0.0)


def test_patch_ncc_matches_a_per_patch_reference_and_rejects_unmatched_points():
    # The patches are cut by one strided gather; check it against plain slicing,
    # including patches clamped at the border.
    img_a, img_b = texture(16), texture(17)
    rng = np.random.default_rng(16)
    pts_a = np.vstack([rng.uniform(0, [W, H], (40, 2)), [[0.0, 0.0], [W - 1.0, H - 1.0]]])
    pts_b = pts_a + rng.normal(0.0, 3.0, pts_a.shape)

    def patch(img, uv):
        u = int(np.clip(np.rint(uv[0]), 5, W - 6))
        v = int(np.clip(np.rint(uv[1]), 5, H - 6))
        p = img[v - 5 : v + 6, u - 5 : u + 6].astype(np.float64).ravel()
        return p - p.mean()

    want = []
    for ua, ub in zip(pts_a, pts_b, strict=True):
        a, b = patch(img_a, ua), patch(img_b, ub)
        want.append(a @ b / np.sqrt((a @ a) * (b @ b)))
    np.testing.assert_allclose(patch_ncc(img_a, pts_a, img_b, pts_b, 11), want, atol=1e-12)
    with pytest.raises(ValueError, match="pts_a and pts_b"):
        patch_ncc(img_a, pts_a, img_b, pts_b[:-1], 11)


@pytest.mark.parametrize("n", [1, 2, 3, 10, 49, 50, 1225])
def test_median_helper_equals_numpy_median(n):
    from helipad.medianflow import _median

    rng = np.random.default_rng(n)
    for x in (rng.normal(size=n), rng.integers(0, 4, n).astype(np.float64)):
        assert _median(x) == float(np.median(x))


@pytest.mark.parametrize(
    "box",
    [[1.0, 2.0, 3.0], [np.nan, 0.0, 10.0, 10.0], [0.0, 0.0, -5.0, 10.0], [0.0, 0.0, 10.0, 0.0]],
)
def test_bad_box_raises_value_error_naming_it(box):
    f = build_frame(texture(16))
    with pytest.raises(ValueError, match="box_xywh"):
        median_flow(f, f, box)


@pytest.mark.parametrize(
    "image",
    [
        np.zeros((480, 856), np.float32),
        np.zeros((480, 856, 3), np.uint8),
        np.zeros((8, 8), np.uint8),
    ],
)
def test_bad_frame_raises_value_error_naming_it(image):
    with pytest.raises(ValueError, match="gray"):
        build_frame(image)


def test_frames_of_different_sizes_or_kinds_are_rejected():
    f = build_frame(texture(17))
    g = build_frame(np.zeros((240, 428), np.uint8))
    with pytest.raises(ValueError, match="size"):
        median_flow(f, g, BOX)
    with pytest.raises(ValueError, match="FlowFrame"):
        median_flow(texture(17), f, BOX)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "kwargs",
    [
        {"grid_points": 2},
        {"win_size_px": 1},
        {"ncc_patch_px": 10},
        {"max_scale_step": 1.0},
        {"min_points": 1},
        {"min_inside_fraction": 0.0},
        {"max_level": -1},
        {"search_margin_px": -1.0},
    ],
)
def test_invalid_params_are_rejected(kwargs):
    with pytest.raises(ValueError):
        MedianFlowParams(**kwargs)
