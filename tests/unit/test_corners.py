"""Corner labelling (paper section 3) and H corner extraction."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from helipad.corners import (
    CornerParams,
    convex_quad_areas,
    find_h_corners,
    half_turn_relabel,
    label_corners,
    match_expected,
    refine_h_corners,
    relabel_consistent,
)
from helipad.pad import MAT, PAPER

CENTER = np.array([400.0, 300.0])


def rot(theta: float) -> np.ndarray:
    return np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])


def h_in_image(pad=PAPER, theta=0.0, px_per_m=400.0, labelled=True):
    """The pad's 12 corners (label order, or construction order) rotated on screen."""
    pts = pad.corners_m() if labelled else pad.h_vertices_m()
    return pts @ rot(theta).T * px_per_m + CENTER


def test_paper_upright_labels_match_hand_computed_order():
    # Hand-computed for PAPER (w=0.135, h=0.18, inner x=0.045, crossbar half 0.045):
    # each group starts bottom-left and runs counter-clockwise on screen (v down).
    expected = np.array(
        [
            [-0.135, 0.18],
            [0.135, 0.18],
            [0.135, -0.18],
            [-0.135, -0.18],
            [-0.045, 0.18],
            [0.045, 0.18],
            [0.045, -0.18],
            [-0.045, -0.18],
            [-0.045, 0.045],
            [0.045, 0.045],
            [0.045, -0.045],
            [-0.045, -0.045],
        ]
    )
    np.testing.assert_allclose(PAPER.corners_m(), expected, atol=1e-12)
    lab = label_corners(PAPER.h_vertices_m(), np.zeros(2))
    assert lab and not lab.half_turn


def test_mat_profile_labels_and_its_crossbar_is_the_wide_group():
    c = MAT.corners_m()
    bar = c[8:12]
    assert np.ptp(bar[:, 0]) > 3 * np.ptp(bar[:, 1])  # 0.234 m wide, 0.047 m tall
    assert c[0, 0] < 0 < c[1, 0] and c[0, 1] > 0  # label 0 bottom-left, 1 bottom-right


def test_largest_convex_quad_area_is_vectorised_hull_area():
    square = np.array([[0, 0], [2, 0], [2, 2], [0, 2], [1, 1]], float)
    areas = convex_quad_areas(square, np.array([[0, 1, 2, 3], [0, 1, 2, 4], [0, 2, 1, 3]]))
    assert areas[0] == pytest.approx(4.0)
    assert areas[1] == -np.inf  # (1,1) lies on the diagonal: three collinear points
    assert areas[2] == pytest.approx(4.0)  # the order of the indices does not matter


def test_shared_triangle_table_gives_convex_quad_areas_of_every_subset():
    # label_corners looks the 4-subsets' triangles up in one table of the 220
    # triangles instead of calling convex_quad_areas; the values must be the same.
    from helipad.corners import (
        _COMBOS_8,
        _COMBOS_12,
        _INNER_TRIPLES,
        _QUAD_TRIPLES_12,
        _REST_12,
        _TRIPLES_12,
        _cross,
        _hull_areas,
    )

    rng = np.random.default_rng(7)
    for pts in (h_in_image(theta=0.3), rng.uniform(0, 100, (12, 2)), np.zeros((12, 2))):
        tri = pts[_TRIPLES_12]
        tri_area = 0.5 * np.abs(_cross(tri[:, 0], tri[:, 1], tri[:, 2]))
        np.testing.assert_array_equal(
            _hull_areas(tri_area[_QUAD_TRIPLES_12]), convex_quad_areas(pts, _COMBOS_12)
        )
        for k in rng.choice(len(_COMBOS_12), 20, replace=False):
            rest = _REST_12[k]
            assert not set(rest) & set(_COMBOS_12[k]) and len(set(rest)) == 8
            np.testing.assert_array_equal(
                _hull_areas(tri_area[_INNER_TRIPLES[k]]), convex_quad_areas(pts[rest], _COMBOS_8)
            )


@pytest.mark.parametrize("theta", np.linspace(-np.pi, np.pi, 73))
def test_labels_follow_the_h_under_rotation_up_to_the_half_turn(theta):
    rng = np.random.default_rng(int(1000 * (theta + 4)))
    truth = h_in_image(theta=theta)
    noisy = h_in_image(theta=theta, labelled=False) + rng.normal(0, 0.4, (12, 2))
    lab = label_corners(noisy[rng.permutation(12)], CENTER)
    assert lab
    turned = half_turn_relabel(lab.corners)
    err = min(np.abs(lab.corners - truth).max(), np.abs(turned - truth).max())
    assert err < 2.0


@pytest.mark.parametrize("theta", [-1.4, -0.7, 0.0, 0.3, 1.2, 2.0, 3.0, -2.5])
def test_canonical_choice_is_upright_in_the_image(theta):
    lab = label_corners(h_in_image(theta=theta, labelled=False), CENTER)
    c = lab.corners
    down = 0.5 * (c[0] + c[1] - c[2] - c[3])  # midpoint of edge 2-3 to edge 0-1
    assert down[1] > 0
    truth = h_in_image(theta=theta)
    expect = truth if abs(theta) < np.pi / 2 else half_turn_relabel(truth)
    np.testing.assert_allclose(c, expect, atol=1e-9)


def test_half_turn_flag_reports_departure_from_the_papers_pi_cut_start():
    # PAPER's outer corners sit at 127 (BL), 53 (BR), -53 (TR), -127 (TL) degrees.
    # Turned +60 degrees they move to -173, 113, 7, -67: the descending sort from the
    # +-pi cut starts at BR, whose edge to TR is long, so the literal rule shifts to
    # TR -- the half turn of the upright labelling (which starts at BL).
    lab = label_corners(h_in_image(theta=np.deg2rad(60), labelled=False), CENTER)
    assert lab.half_turn
    assert not label_corners(h_in_image(theta=0.0, labelled=False), CENTER).half_turn


def test_cyclic_shift_rule_makes_edge_01_short_outside_and_long_on_the_crossbar():
    lab = label_corners(h_in_image(pad=MAT, theta=0.4, labelled=False), CENTER)
    c = lab.corners
    for g, short in ((slice(0, 4), True), (slice(4, 8), True), (slice(8, 12), False)):
        q = c[g]
        e01, e03 = np.linalg.norm(q[1] - q[0]), np.linalg.norm(q[3] - q[0])
        assert (e01 < e03) == short


def test_square_crossbar_is_oriented_by_the_other_groups():
    # PAPER's crossbar is 0.09 x 0.09: the shift rule alone is undefined for it.
    for theta in np.linspace(-3, 3, 13):
        truth = h_in_image(theta=theta)
        lab = label_corners(h_in_image(theta=theta, labelled=False)[::-1], CENTER)
        err = min(
            np.abs(lab.corners - truth).max(), np.abs(half_turn_relabel(lab.corners) - truth).max()
        )
        assert err < 1e-6


def test_points_that_are_not_an_h_fail_with_a_reason():
    collinear = np.column_stack([np.arange(12.0), np.zeros(12)])
    lab = label_corners(collinear, np.zeros(2))
    assert not lab and "convex" in lab.reason
    assert np.isnan(lab.corners).all()
    circle = np.column_stack([np.cos(np.arange(12) * np.pi / 6), np.sin(np.arange(12) * np.pi / 6)])
    assert not label_corners(circle * 50, np.zeros(2))
    assert not label_corners(np.full((12, 2), np.nan), np.zeros(2))


def test_bad_shapes_are_value_errors_naming_the_argument():
    with pytest.raises(ValueError, match="points"):
        label_corners(np.zeros((11, 2)), np.zeros(2))
    with pytest.raises(ValueError, match="center"):
        label_corners(np.zeros((12, 2)), np.zeros(3))
    with pytest.raises(ValueError, match="reference"):
        relabel_consistent(np.zeros((12, 2)), np.zeros((4, 2)))


def test_relabel_consistent_undoes_a_half_turn_per_group():
    truth = h_in_image(theta=0.2)
    mixed = truth.copy()
    mixed[0:4] = np.roll(truth[0:4], -2, axis=0)  # outer group half-turned
    mixed[8:12] = np.roll(truth[8:12], -2, axis=0)  # and the crossbar
    moved = truth + np.array([3.0, -2.0])  # the reference is last frame's, slightly off
    np.testing.assert_allclose(relabel_consistent(mixed, moved), truth)
    np.testing.assert_allclose(relabel_consistent(half_turn_relabel(truth), truth), truth)


def test_match_expected_labels_by_the_nearest_expected_corner():
    truth = h_in_image(theta=0.2)
    expected = truth + np.array([2.0, -1.5])  # a prediction a few pixels off
    shuffled = truth[np.random.default_rng(3).permutation(12)]
    np.testing.assert_array_equal(match_expected(shuffled, expected, 6.0), truth)
    # It is the labelling relabel_consistent makes of label_corners' answer.
    lab = label_corners(shuffled, CENTER)
    np.testing.assert_array_equal(relabel_consistent(lab.corners, expected), truth)


def test_match_expected_refuses_far_or_ambiguous_matches():
    truth = h_in_image(theta=0.2)
    assert match_expected(truth + 7.0, truth, 6.0) is None  # too far
    # A small H (nearest corners 9 px apart) and a 5 px error: another labelling
    # could also be within 6 px of the expected corners, so the match is not taken.
    small = h_in_image(theta=0.2, px_per_m=100.0)
    assert match_expected(small + np.array([5.0, 0.0]), small, 6.0) is None
    twice = truth.copy()
    twice[1] = truth[0] + 0.1  # two points nearest the same expected corner
    assert match_expected(twice, truth, 6.0) is None


def test_find_h_corners_with_expected_corners_gives_the_labelling_answer():
    img, truth, c = draw_pad(PAPER, 300.0, theta=0.3, ring=False)
    patch = img[120:360, 200:440]
    plain = find_h_corners(patch, origin_uv=(200, 120), center_uv=c)
    expected = half_turn_relabel(truth) + 1.0  # the other labelling, as a tracker may hold
    hc = find_h_corners(patch, origin_uv=(200, 120), center_uv=c, expected_uv=expected)
    assert hc and hc.labelling.reason == "labelled by the expected corners"
    np.testing.assert_array_equal(hc.corners_uv, relabel_consistent(plain.corners_uv, expected))
    assert hc.area_px == plain.area_px
    far = find_h_corners(patch, origin_uv=(200, 120), center_uv=c, expected_uv=expected + 9.0)
    np.testing.assert_array_equal(far.corners_uv, plain.corners_uv)  # labelled as ever


# --------------------------------------------------------------------------- extraction


def draw_pad(pad, px_per_m, size=(480, 640), center=(320.0, 240.0), theta=0.0, ring=True):
    """A pad drawn with cv2 (bright paint on a dark square on grey ground), its truth.

    Drawn 4x supersampled without anti-aliasing and area-averaged down, so edges
    are exact to a small fraction of a pixel (cv2's own LINE_AA fill bleeds ~0.5 px).
    """
    k = 4
    img = np.full((size[0] * k, size[1] * k), 110, np.uint8)
    half = pad.ground_size_m / 2
    sq = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
    to_px = lambda p: p @ rot(theta).T * px_per_m + np.asarray(center)  # noqa: E731
    # A pixel centre u maps to (u + 0.5) k - 0.5 at the fine scale; 1/16 px vertices.
    poly = lambda p: np.round(((to_px(p) + 0.5) * k - 0.5) * 16).astype(np.int32)  # noqa: E731
    cv2.fillPoly(img, [poly(sq)], 30, cv2.LINE_8, 4)
    if ring:
        a = np.linspace(0, 2 * np.pi, 721)[:-1]
        circ = np.column_stack([np.cos(a), np.sin(a)])
        cv2.fillPoly(img, [poly(circ * pad.ring_outer_radius_m)], 235, cv2.LINE_8, 4)
        cv2.fillPoly(img, [poly(circ * pad.ring_inner_radius_m)], 30, cv2.LINE_8, 4)
    cv2.fillPoly(img, [poly(pad.h_vertices_m())], 235, cv2.LINE_8, 4)
    img = cv2.resize(img, (size[1], size[0]), interpolation=cv2.INTER_AREA)
    return img, to_px(pad.corners_m()), np.asarray(center)


def test_find_h_corners_returns_labelled_corners_at_subpixel_accuracy():
    img, truth, c = draw_pad(PAPER, 300.0, theta=0.3, ring=False)
    patch = img[120:360, 200:440]
    hc = find_h_corners(patch, origin_uv=(200, 120), center_uv=c)
    assert hc
    err = np.linalg.norm(hc.corners_uv - truth, axis=1)
    assert np.median(err) < 0.5 and err.max() < 1.5
    assert hc.area_px == pytest.approx(PAPER.h_area_m2 * 300.0**2, rel=0.03)


def test_refine_h_corners_from_a_close_prediction_keeps_its_labels():
    img, truth, c = draw_pad(PAPER, 300.0, theta=0.3, ring=False)
    patch = img[120:360, 200:440]
    stroke = PAPER.h_stroke_m * 300.0
    plain = find_h_corners(patch, origin_uv=(200, 120), center_uv=c)
    # Last frame's corners in the other labelling, a fraction of a pixel off.
    expected = half_turn_relabel(plain.corners_uv) + np.array([0.15, -0.1])
    hc = refine_h_corners(patch, expected, stroke, origin_uv=(200, 120))
    assert hc and hc.labelling.reason == "refined from the expected corners"
    assert np.abs(hc.corners_uv - half_turn_relabel(plain.corners_uv)).max() < 0.3
    assert np.abs(hc.corners_uv - half_turn_relabel(truth)).max() < 1.5
    assert hc.area_px == plain.area_px  # the same component for the area check
    # A prediction 3 px off moves the corners too far: the full extraction decides.
    assert not refine_h_corners(patch, plain.corners_uv + 3.0, stroke, origin_uv=(200, 120))
    # A corner painted over (flat ground: cornerSubPix leaves it where it was)
    # is not on the H component's edge.
    u, v = np.rint(plain.corners_uv[5] - (200, 120)).astype(int)
    hidden = patch.copy()
    hidden[v - 12 : v + 13, u - 12 : u + 13] = 30
    refined = refine_h_corners(hidden, expected, stroke, origin_uv=(200, 120))
    assert not refined and refined.reason == "a corner is not on the H's edge"


def test_true_offset_of_a_patch_cut_at_the_frame_edge_is_kept():
    # The pad sits at the top-left corner; the patch is padded on the outside so the
    # origin is negative, and corners still come back in frame coordinates.
    img, truth, c = draw_pad(PAPER, 250.0, center=(40.0, 50.0), ring=False)
    patch = cv2.copyMakeBorder(img[0:110, 0:100], 30, 0, 20, 0, cv2.BORDER_CONSTANT, value=30)
    hc = find_h_corners(patch, origin_uv=(-20, -30), center_uv=c)
    assert hc
    assert np.abs(hc.corners_uv - truth).max() < 1.5


def test_on_a_thin_mat_the_largest_component_is_the_ring_unless_masked():
    img, truth, c = draw_pad(MAT, 200.0)
    r_in = MAT.ring_inner_radius_m * 200
    patch = img[130:350, 210:430]
    bare = find_h_corners(patch, origin_uv=(210, 130), center_uv=c)
    # Unmasked, the "largest component" is the ring: it has no 12 H corners.
    assert not bare or np.abs(bare.corners_uv - truth).max() > 5
    keep = np.zeros_like(patch)
    cv2.circle(keep, (110, 110), int(0.92 * r_in), 255, -1)
    hc = find_h_corners(patch, origin_uv=(210, 130), center_uv=c, keep=keep)
    assert hc and np.abs(hc.corners_uv - truth).max() < 1.5
    assert hc.area_px == pytest.approx(MAT.h_area_m2 * 200.0**2, rel=0.05)


def test_small_h_keeps_its_inner_corners_at_the_normalised_size():
    # An H 24 px tall: at native size a fixed 10 px spacing (the paper's code) would
    # merge the crossbar corners; at 228 px the spacing follows the stroke.
    img, truth, c = draw_pad(PAPER, 66.0, ring=False)
    patch = img[215:265, 295:345]
    hc = find_h_corners(patch, origin_uv=(295, 215), center_uv=c)
    assert hc
    assert np.median(np.linalg.norm(hc.corners_uv - truth, axis=1)) < 0.6


def test_extraction_failures_are_falsy_and_bad_patches_are_errors():
    assert not find_h_corners(np.zeros((60, 60), np.uint8))
    disc = np.zeros((100, 100), np.uint8)
    cv2.circle(disc, (50, 50), 30, 255, -1)
    res = find_h_corners(disc)
    assert not res and res.reason
    with pytest.raises(ValueError, match="patch"):
        find_h_corners(np.zeros((50, 50), np.float32))
    with pytest.raises(ValueError, match="keep"):
        find_h_corners(disc, keep=np.zeros((10, 10), np.uint8))
    with pytest.raises(ValueError, match="size_px"):
        CornerParams(size_px=8)
