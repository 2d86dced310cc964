"""Detector steps (paper section 2, docs/architecture.md §7.2) on hand-made and rendered images."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from helipad.camera import BEBOP2
from helipad.detect import (
    DetectParams,
    area_check,
    detect,
    diagonal_intersection,
    hough_candidates,
)
from helipad.geometry import CameraPose, PadPose
from helipad.pad import MAT, PAPER
from helipad.render import RenderConditions, render_view


def view(pad, z_m, pad_xy=(0.0, 0.0), yaw=0.3, seed=0, conditions=None):
    rng = np.random.default_rng(seed)
    pose = CameraPose(0.0, 0.0, z_m, 0.0)
    return render_view(pad, BEBOP2, pose, PadPose(pad_xy[0], pad_xy[1], yaw), rng, conditions)


def test_diagonal_intersection_hand_computed():
    quad = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 2.0], [0.0, 2.0]])
    np.testing.assert_allclose(diagonal_intersection(quad), [2.0, 1.0])
    kite = np.array([[0.0, 0.0], [3.0, -1.0], [4.0, 0.0], [3.0, 1.0]])
    np.testing.assert_allclose(diagonal_intersection(kite), [3.0, 0.0])
    with pytest.raises(ValueError, match="quad_uv"):
        diagonal_intersection(np.zeros((3, 2)))


def test_area_check_uses_the_rings_inner_disc_and_the_pads_range():
    # PAPER: H area 0.0729 m^2, inner disc pi 0.3^2 = 0.2827 m^2 -> 0.258.
    px = 100.0
    ok = area_check(PAPER.h_area_m2 * px**2, PAPER, inner_radius_px=0.30 * px)
    assert ok and ok.ratio == pytest.approx(0.2578, abs=1e-3)
    # Measured against the OUTER radius the same H gives 0.179: below the paper's 0.2.
    outer = area_check(PAPER.h_area_m2 * px**2, PAPER, inner_radius_px=0.36 * px)
    assert not outer and outer.ratio == pytest.approx(0.179, abs=1e-3)
    # From the corners alone (the tracker's case) the disc is predicted from the outline.
    corners = PAPER.corners_m() * px
    from_corners = area_check(PAPER.h_area_m2 * px**2, PAPER, corners_uv=corners)
    assert from_corners.ratio == pytest.approx(ok.ratio, rel=1e-9)
    with pytest.raises(ValueError, match="exactly one"):
        area_check(1.0, PAPER)
    with pytest.raises(ValueError, match="h_area_px"):
        area_check(float("nan"), PAPER, inner_radius_px=3.0)


def test_rendered_paper_pad_is_found_with_checks_within_the_papers_bounds():
    r = view(PAPER, 2.0)
    det = detect(r.image, PAPER)
    assert det
    assert np.linalg.norm(det.center_uv - r.center_uv) < 0.5
    assert det.radius_px == pytest.approx(0.30 * BEBOP2.fx_px / 2.0, rel=0.03)
    assert det.checks["diag_offset"] < 0.02 and det.checks["centroid_offset"] < 0.02
    assert det.checks["area_ratio"] == pytest.approx(0.258, abs=0.02)
    assert np.linalg.norm(det.corners_uv - r.corners_uv, axis=1).max() < 1.0
    x, y, w, h = det.bbox_uv
    assert (r.corners_uv[:, 0] >= x - 1).all() and (r.corners_uv[:, 0] <= x + w + 1).all()
    assert (r.corners_uv[:, 1] >= y - 1).all() and (r.corners_uv[:, 1] <= y + h + 1).all()


def test_circle_cut_by_the_frame_edge_keeps_its_true_offset():
    # Pad centre 0.55 m left of the image centre at 1.5 m: the ring runs off the left
    # edge (u < 0) while the H stays in view; the crop must not shift the corners.
    r = view(PAPER, 1.5, pad_xy=(0.0, 1.0), yaw=0.0)
    assert not r.fully_visible and r.corners_uv[:, 0].min() > 2
    det = detect(r.image, PAPER)
    assert det
    assert np.linalg.norm(det.center_uv - r.center_uv) < 1.0
    assert np.linalg.norm(det.corners_uv - r.corners_uv, axis=1).max() < 1.5


def test_thin_mat_is_measured_on_its_h_not_on_its_ring():
    # On the mat the ring (pi (0.495^2 - 0.446^2) = 0.145 m^2) outweighs the H
    # (0.053 m^2): "largest component" would measure the ring, ratio ~0.23.
    r = view(MAT, 3.0)
    det = detect(r.image, MAT)
    assert det
    geometric = MAT.h_area_m2 / (np.pi * MAT.ring_inner_radius_m**2)
    assert det.checks["area_ratio"] == pytest.approx(geometric, rel=0.15)
    assert np.linalg.norm(det.corners_uv - r.corners_uv, axis=1).max() < 1.5


def draw_ring_and_h(ring=True, h=True, size=(480, 640)):
    img = np.full(size, 90, np.uint8)
    c = (320, 240)
    cv2.rectangle(img, (200, 120), (440, 360), 25, -1)
    if ring:
        cv2.circle(img, c, 108, 235, 18, cv2.LINE_AA)
    if h:
        s = 1.0
        pts = (PAPER.h_vertices_m() * 300 * s + c).astype(np.int32)
        cv2.fillPoly(img, [pts], 235, cv2.LINE_AA)
    return img


def test_bare_ring_and_ring_less_h_are_rejected():
    assert detect(draw_ring_and_h(), PAPER)  # the control: both present
    bare = detect(draw_ring_and_h(h=False), PAPER)
    assert not bare and bare.candidates  # a circle was found, but no H in it
    assert not detect(draw_ring_and_h(ring=False), PAPER)


def test_coarse_hough_centre_is_refined_before_the_centre_checks():
    # Octave Hough quantises the centre to a few frame pixels (here ~3.4 px, 7 % of
    # the ring radius: as much as the paper's 8.25 % tolerance); the ring fit must
    # bring it to sub-pixel before the checks compare it with the H.
    r = view(PAPER, 4.0)
    ring_r = 0.30 * BEBOP2.fx_px / 4.0
    u, v, _ = min(
        hough_candidates(r.image),
        key=lambda c: np.hypot(c[0] - r.center_uv[0], c[1] - r.center_uv[1]),
    )
    coarse = np.hypot(u - r.center_uv[0], v - r.center_uv[1])
    assert coarse < 0.25 * ring_r
    det = detect(r.image, PAPER)
    fine = np.linalg.norm(det.center_uv - r.center_uv)
    assert fine < 0.3 and fine < coarse / 4
    assert det.checks["diag_offset"] < 0.01


def test_radius_hint_bounds_the_search():
    r = view(PAPER, 2.0)
    true_r = 0.36 * BEBOP2.fx_px / 2.0
    assert detect(r.image, PAPER, radius_hint_px=true_r)
    for _, _, rad in hough_candidates(r.image, radius_hint_px=true_r):
        assert 0.6 * true_r - 1 <= rad <= 1.4 * true_r + 1
    assert not detect(r.image, PAPER, radius_hint_px=true_r / 4)


def test_hough_radius_is_bounded_by_the_frame():
    r = view(PAPER, 4.0)
    cands = hough_candidates(r.image)
    assert 0 < len(cands) <= DetectParams().max_candidates_per_octave * 6
    assert all(16 - 1 <= rad <= 0.5 * 856 + 1 for _, _, rad in cands)


def test_color_input_and_bad_input():
    r = view(PAPER, 2.0)
    bgr = cv2.cvtColor(r.image, cv2.COLOR_GRAY2BGR)
    assert detect(bgr, PAPER)
    with pytest.raises(ValueError, match="uint8"):
        detect(r.image.astype(np.float32), PAPER)
    with pytest.raises(ValueError, match="shape"):
        detect(np.zeros((4, 5, 6, 2), np.uint8), PAPER)
    with pytest.raises(ValueError, match="pad"):
        detect(r.image, "paper")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="radius_hint_px"):
        detect(r.image, PAPER, radius_hint_px=-3.0)
    with pytest.raises(ValueError, match="crop_margin"):
        DetectParams(crop_margin=0.5)
    assert not detect(np.zeros((480, 856), np.uint8), PAPER)


def test_low_light_view_is_found():
    r = view(PAPER, 3.0, conditions=RenderConditions.low_light(), seed=3)
    det = detect(r.image, PAPER)
    assert det and np.linalg.norm(det.center_uv - r.center_uv) < 1.5


def test_a_clear_pass_ends_the_search_with_the_answer_of_the_full_search():
    # Step 7: the first candidate passing with a clear margin is taken; examining
    # every candidate (a negative early_exit_score) must give the same pad.
    r = view(PAPER, 4.0, pad_xy=(0.5, -0.8), seed=5)
    fast = detect(r.image, PAPER)
    full = detect(r.image, PAPER, DetectParams(early_exit_score=-1.0))
    assert fast and full
    assert len(fast.candidates) < len(full.candidates)
    np.testing.assert_allclose(fast.corners_uv, full.corners_uv, atol=1e-9)
    assert np.linalg.norm(fast.center_uv - r.center_uv) < 0.5


@pytest.mark.slow
def test_the_ground_around_a_dark_square_with_an_h_is_not_a_ring():
    # The pad-free clutter view (an H on a dark square, bright paving round it) on
    # which the mat profile once found a pad: ``helipad bench pads``' negatives, view 165.
    from services.bench.pads import backgrounds, negative_views

    *_, image = negative_views(166, backgrounds())
    # Flattening the light also hides that ground (it is wider than any stroke): off here,
    # so the residual check alone is tested.
    loose = DetectParams(ring_max_residual=1.0, flatten_min_radius_px=np.inf)
    assert detect(image, MAT, loose), "the view has changed"
    assert not detect(image, MAT)


def test_ring_edge_residual_tells_an_ellipse_from_a_square():
    from helipad.detect import _crop, fit_ring

    ellipse = np.full((200, 200), 25, np.uint8)
    cv2.ellipse(ellipse, (100, 100), (60, 52), 30, 0, 360, 235, 8, cv2.LINE_AA)
    patch, origin = _crop(ellipse, np.array([100.0, 100.0]), 90)
    ring = fit_ring(patch, np.array([100.0, 100.0]) - origin, 56.0)
    assert ring is not None and ring.edge_residual < 0.01
    square = np.full((200, 200), 235, np.uint8)
    cv2.rectangle(square, (50, 50), (150, 150), 25, -1)
    patch, origin = _crop(square, np.array([100.0, 100.0]), 90)
    assert fit_ring(patch, np.array([100.0, 100.0]) - origin, 55.0) is None
    loose = DetectParams(ring_max_residual=1.0)
    ring = fit_ring(patch, np.array([100.0, 100.0]) - origin, 55.0, loose)
    assert ring is not None and ring.edge_residual > 0.05
