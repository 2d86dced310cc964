"""The renderer: exact geometry, consistent ground, conditions, determinism, bad input."""

import cv2
import numpy as np
import pytest

from helipad.camera import BEBOP2, CameraIntrinsics
from helipad.geometry import CameraPose, PadPose, pad_to_image_homography, project_pad_points
from helipad.pad import MAT, PAPER
from helipad.render import (
    BACKGROUND_KINDS,
    FLAT_GROUND_GRAY,
    RenderConditions,
    make_background,
    pad_texture,
    render_clutter_only,
    render_view,
)


def _sample(image, uv):
    """Bilinear samples of a grey image at pixel positions ``(N, 2)``."""
    map_u = uv[:, 0].astype(np.float32).reshape(-1, 1)
    map_v = uv[:, 1].astype(np.float32).reshape(-1, 1)
    return cv2.remap(image.astype(np.float32), map_u, map_v, cv2.INTER_LINEAR).ravel()


def _project(H, xy):
    q = H @ np.array([xy[0], xy[1], 1.0])
    return q[:2] / q[2]


def _crossing_px(image, H, p_m, normal_m, level):
    """Signed distance (px) along the image normal from the projection of pad
    point ``p_m`` to where the image crosses ``level``."""
    uv0 = _project(H, p_m)
    n_uv = _project(H, p_m + 1e-4 * normal_m) - uv0
    n_uv /= np.linalg.norm(n_uv)
    s = np.linspace(-2.0, 2.0, 81)
    profile = _sample(image, uv0 + s[:, None] * n_uv)
    crossings = np.flatnonzero(np.diff(np.sign(profile - level)))
    assert len(crossings) == 1, f"{len(crossings)} crossings near {p_m}"
    i = crossings[0]
    frac = (level - profile[i]) / (profile[i + 1] - profile[i])
    return s[i] + frac * (s[i + 1] - s[i])


def _edge_offsets_px(pad, image, H):
    """Offsets (px) of the rendered H edges from where the homography puts them,
    at three points along each of the 12 outline edges."""
    vertices = pad.h_vertices_m()
    mid_level = (pad.h_gray + pad.ground_gray) / 2
    offsets = []
    for k in range(12):
        a, b = vertices[k], vertices[(k + 1) % 12]
        along = (b - a) / np.linalg.norm(b - a)
        normal = np.array([-along[1], along[0]])
        for t in (0.3, 0.5, 0.7):
            offsets.append(_crossing_px(image, H, a + t * (b - a), normal, mid_level))
    return np.array(offsets)


@pytest.mark.parametrize(
    ("pad", "pose"),
    [
        (PAPER, CameraPose(0.0, 0.0, 0.8, 0.0)),
        (PAPER, CameraPose(0.1, -0.2, 2.0, 0.7, roll_rad=0.1, pitch_rad=-0.2)),
        (PAPER, CameraPose(0.3, 0.1, 4.5, 2.0, roll_rad=0.2, pitch_rad=0.1)),
        (MAT, CameraPose(0.0, 0.1, 1.0, 0.3)),
        (MAT, CameraPose(0.2, 0.1, 2.5, -1.0, roll_rad=0.1, pitch_rad=0.1)),
    ],
)
def test_h_edges_lie_where_the_homography_puts_them(pad, pose):
    result = render_view(pad, BEBOP2, pose, PadPose(0.05, -0.03, 0.4), np.random.default_rng(0))
    offsets = _edge_offsets_px(pad, result.image, result.homography)
    assert np.max(np.abs(offsets)) < 0.3
    assert abs(np.mean(offsets)) < 0.1  # no systematic growth or shrink of the H


def test_ring_edges_lie_at_the_profile_radii():
    pose = CameraPose(0.1, 0.0, 1.5, 0.5, pitch_rad=0.1)
    result = render_view(PAPER, BEBOP2, pose, PadPose(), np.random.default_rng(0))
    level = (PAPER.ring_gray + PAPER.ground_gray) / 2
    offsets = []
    for radius in (PAPER.ring_outer_radius_m, PAPER.ring_inner_radius_m):
        for angle in np.linspace(0, 2 * np.pi, 16, endpoint=False):
            d = np.array([np.cos(angle), np.sin(angle)])
            offsets.append(_crossing_px(result.image, result.homography, radius * d, d, level))
    assert np.max(np.abs(offsets)) < 0.3


def test_truth_is_the_projection_of_the_label_order_corners():
    pose = CameraPose(0.4, -0.3, 3.0, 1.1, roll_rad=0.05, pitch_rad=-0.08)
    pad_pose = PadPose(0.2, 0.1, -0.6)
    result = render_view(MAT, BEBOP2, pose, pad_pose, np.random.default_rng(3))
    assert result.corners_uv.shape == (12, 2)
    expected = project_pad_points(BEBOP2, pose, pad_pose, MAT.corners_m())
    assert np.allclose(result.corners_uv, expected)
    assert np.allclose(result.center_uv, project_pad_points(BEBOP2, pose, pad_pose, [[0, 0]])[0])
    assert np.allclose(result.homography, pad_to_image_homography(BEBOP2, pose, pad_pose))


def test_fully_visible_is_false_once_the_ring_leaves_the_frame():
    rng = np.random.default_rng(0)
    centred = render_view(PAPER, BEBOP2, CameraPose(0, 0, 2.0, 0), PadPose(), rng)
    # pad 1 m to the drone's left: it appears at the image's left edge
    edge = render_view(PAPER, BEBOP2, CameraPose(0, -1.5, 2.0, 0), PadPose(), rng)
    assert centred.fully_visible
    assert not edge.fully_visible
    assert edge.center_uv[0] < 100


def test_texture_is_box_filtered_coverage():
    texture, half_m = pad_texture(PAPER, 100.0)
    alpha = texture[..., 1].astype(float) / 255
    # the dark square's area, summed over texels, is its geometric area
    assert alpha.sum() / 100.0**2 == pytest.approx(PAPER.ground_size_m**2, rel=2e-3)
    assert texture.shape[0] / 100.0 == pytest.approx(2 * half_m)


def _shift_px(a, b):
    (du, dv), _ = cv2.phaseCorrelate(a.astype(np.float64), b.astype(np.float64))
    return np.array([du, dv])


def test_ground_moves_with_the_camera_like_a_plane():
    bg = make_background(BEBOP2, np.random.default_rng(5), kind="paving", size_m=6, px_per_m=150)
    rng = np.random.default_rng(1)
    z = 3.0
    a = render_clutter_only(BEBOP2, CameraPose(0.0, 0.0, z, 0.0), rng, background=bg)
    # 10 cm forward: the ground slides down the image by fy * 0.1 / z
    b = render_clutter_only(BEBOP2, CameraPose(0.1, 0.0, z, 0.0), rng, background=bg)
    assert np.allclose(_shift_px(a, b), [0.0, BEBOP2.fy_px * 0.1 / z], atol=0.3)
    # 10 cm to the left: the ground slides right
    c = render_clutter_only(BEBOP2, CameraPose(0.0, 0.1, z, 0.0), rng, background=bg)
    assert np.allclose(_shift_px(a, c), [BEBOP2.fx_px * 0.1 / z, 0.0], atol=0.3)


def test_ground_is_one_plane_seen_from_any_pose_even_across_the_tile_seam():
    bg = make_background(BEBOP2, np.random.default_rng(6), kind="concrete", size_m=5, px_per_m=150)
    rng = np.random.default_rng(2)
    pose_a = CameraPose(2.4, 2.3, 2.5, 0.3)  # looking at the tile corner: the wrap is in view
    pose_b = CameraPose(2.6, 2.1, 2.2, 0.9, roll_rad=0.08, pitch_rad=-0.05)
    a = render_clutter_only(BEBOP2, pose_a, rng, background=bg)
    b = render_clutter_only(BEBOP2, pose_b, rng, background=bg)
    H_a = pad_to_image_homography(BEBOP2, pose_a, PadPose())
    H_b = pad_to_image_homography(BEBOP2, pose_b, PadPose())
    a_in_b = cv2.warpPerspective(a, H_b @ np.linalg.inv(H_a), (BEBOP2.width_px, BEBOP2.height_px))
    valid = cv2.warpPerspective(
        np.ones_like(a), H_b @ np.linalg.inv(H_a), (BEBOP2.width_px, BEBOP2.height_px)
    )
    valid = cv2.erode(valid, np.ones((5, 5), np.uint8)).astype(bool)
    assert valid.mean() > 0.3
    diff = np.abs(a_in_b.astype(float) - b.astype(float))[valid]
    # same plane: differences are resampling only (the ground texture has ~20 levels of contrast)
    assert np.median(diff) < 2.0
    wrong = np.abs(np.roll(b, 15, axis=1).astype(float) - b.astype(float))[valid]
    assert np.median(wrong) > 2 * np.median(diff)


def test_presets_span_low_light_to_bright():
    rng = np.random.default_rng(0)
    pose = CameraPose(0, 0, 2.0, 0)
    means = {}
    for name in ("low_light", "clean", "bright"):
        cond = getattr(RenderConditions, name)()
        means[name] = render_view(PAPER, BEBOP2, pose, PadPose(), rng, cond).image.mean()
    assert means["low_light"] < 0.5 * means["clean"] < 0.5 * means["bright"] * 1.6
    gains = [RenderConditions.random(np.random.default_rng(s)).gain for s in range(200)]
    assert min(gains) < 0.35 and max(gains) > 1.4
    artefacts = [RenderConditions.random(np.random.default_rng(s)) for s in range(200)]
    assert any(c.jpeg_quality is not None for c in artefacts)
    assert any(c.blur_px > 2 for c in artefacts)
    assert any(c.shadow > 0 for c in artefacts)


def test_bright_light_clips_the_h_but_not_the_ground():
    pose = CameraPose(0, 0, 2.0, 0)
    result = render_view(
        PAPER, BEBOP2, pose, PadPose(), np.random.default_rng(0), RenderConditions(gain=1.6)
    )
    u, v = np.round(result.center_uv).astype(int)
    assert result.image[v, u] == 255  # the crossbar's centre, saturated
    assert result.image[5, 5] == round(FLAT_GROUND_GRAY * 1.6)


@pytest.mark.parametrize(
    "conditions",
    [
        RenderConditions(blur_px=5.0, blur_angle_rad=0.7),
        RenderConditions(jpeg_quality=40, noise_sigma=4.0),
        RenderConditions(defocus_sigma_px=1.5, vignetting=0.3),
    ],
)
def test_blur_noise_and_jpeg_do_not_move_the_pad(conditions):
    pose = CameraPose(0.05, 0.02, 2.0, 0.3)
    result = render_view(PAPER, BEBOP2, pose, PadPose(), np.random.default_rng(0), conditions)
    clean = render_view(PAPER, BEBOP2, pose, PadPose(), np.random.default_rng(0))
    box = np.s_[100:380, 250:600]
    for img in (result.image, clean.image):
        m = cv2.moments((img[box] > 140).astype(np.uint8), binaryImage=True)
        centroid = np.array([m["m10"] / m["m00"] + 250, m["m01"] / m["m00"] + 100])
        assert np.allclose(centroid, result.center_uv, atol=0.35)


def test_same_seed_same_image_other_seed_other_noise():
    cond = RenderConditions(noise_sigma=3.0, jpeg_quality=80, blur_px=2.0)
    bg = make_background(BEBOP2, np.random.default_rng(9), size_m=4, px_per_m=100)
    pose = CameraPose(0.1, 0, 2.0, 0.2)

    def frame(seed):
        rng = np.random.default_rng(seed)
        return render_view(PAPER, BEBOP2, pose, PadPose(), rng, cond, background=bg).image

    assert np.array_equal(frame(4), frame(4))
    assert not np.array_equal(frame(4), frame(5))
    again = make_background(BEBOP2, np.random.default_rng(9), size_m=4, px_per_m=100)
    assert np.array_equal(again.levels_bgr[0], bg.levels_bgr[0])
    assert again.clutter == bg.clutter


def test_noise_has_the_requested_sigma():
    cond = RenderConditions(noise_sigma=5.0)
    rng = np.random.default_rng(0)
    bg = make_background(BEBOP2, rng, size_m=2, px_per_m=20, kind="concrete", clutter=False)
    img = render_clutter_only(BEBOP2, CameraPose(0, 0, 2, 0), rng, cond, background=bg)
    flat = render_view(PAPER, BEBOP2, CameraPose(9, 9, 2, 0), PadPose(), rng, cond).image
    assert np.std(flat.astype(float)) == pytest.approx(5.0, rel=0.05)
    assert img.dtype == np.uint8


def test_every_background_kind_renders_with_texture_and_clutter():
    rng = np.random.default_rng(11)
    for kind in BACKGROUND_KINDS:
        bg = make_background(BEBOP2, rng, kind=kind, size_m=6, px_per_m=64)
        assert bg.kind == kind and len(bg.clutter) >= 4
        gray = render_clutter_only(BEBOP2, CameraPose(0, 0, 4, 0), rng, background=bg)
        colour = render_clutter_only(BEBOP2, CameraPose(0, 0, 4, 0), rng, background=bg, color=True)
        assert gray.shape == (480, 856) and colour.shape == (480, 856, 3)
        assert gray.std() > 8


def test_fresh_negative_has_clutter_in_view():
    rng = np.random.default_rng(12)
    for _ in range(3):
        img = render_clutter_only(BEBOP2, CameraPose(0, 0, float(rng.uniform(1, 6)), 0), rng)
        assert img.shape == (480, 856)
        assert (img > 190).mean() > 0.002 or (img < 60).mean() > 0.002


def test_keep_clear_leaves_the_disc_untouched_by_clutter():
    def bg(clutter):
        return make_background(
            BEBOP2,
            np.random.default_rng(21),
            kind="grass",
            size_m=6,
            px_per_m=64,
            clutter=clutter,
            keep_clear=((1.0, -0.5, 0.8),),
            n_clutter=40,
        )

    with_clutter, plain = bg(True), bg(False)
    col, row = with_clutter.world_to_texel(np.array([[1.0, -0.5]]))[0]
    v, u = np.mgrid[0:384, 0:384]
    disc = np.hypot(u - col, v - row) < 0.8 * 64
    changed = np.any(with_clutter.levels_bgr[0] != plain.levels_bgr[0], axis=-1)
    assert changed.mean() > 0.02  # clutter was drawn ...
    assert not changed[disc].any()  # ... but not in the kept-clear disc


def test_colour_render_is_bgr_with_a_grey_pad():
    result = render_view(
        PAPER, BEBOP2, CameraPose(0, 0, 2, 0), PadPose(), np.random.default_rng(0), color=True
    )
    assert result.image.shape == (480, 856, 3) and result.image.dtype == np.uint8
    u, v = np.round(result.center_uv).astype(int)
    assert np.all(result.image[v, u] == PAPER.h_gray)


def test_bad_arguments_raise_value_error_naming_the_argument():
    rng = np.random.default_rng(0)
    ok_pose = CameraPose(0, 0, 2, 0)
    cases = [
        (lambda: render_view(PAPER, BEBOP2, CameraPose(0, 0, 0.0, 0), PadPose(), rng), "z_m"),
        (lambda: render_view(PAPER, BEBOP2, CameraPose(0, 0, -1, 0), PadPose(), rng), "z_m"),
        (lambda: render_view(PAPER, BEBOP2, CameraPose(0, 0, np.nan, 0), PadPose(), rng), "pose"),
        (
            lambda: render_view(
                PAPER, BEBOP2, CameraPose(0, 0, 2, 0, roll_rad=1.3), PadPose(), rng
            ),
            "horizon",
        ),
        (lambda: render_view("paper", BEBOP2, ok_pose, PadPose(), rng), "pad"),  # type: ignore[arg-type]
        (lambda: render_view(PAPER, "bebop", ok_pose, PadPose(), rng), "camera"),  # type: ignore[arg-type]
        (lambda: render_view(PAPER, BEBOP2, (0, 0, 2), PadPose(), rng), "pose"),  # type: ignore[arg-type]
        (lambda: render_view(PAPER, BEBOP2, ok_pose, (0, 0), rng), "pad_pose"),  # type: ignore[arg-type]
        (lambda: render_view(PAPER, BEBOP2, ok_pose, PadPose(), 42), "rng"),  # type: ignore[arg-type]
        (lambda: render_view(PAPER, BEBOP2, ok_pose, PadPose(), rng, {"gain": 2}), "conditions"),  # type: ignore[arg-type]
        (
            lambda: render_view(
                PAPER,
                BEBOP2,
                ok_pose,
                PadPose(),
                rng,
                background=np.zeros((9, 9)),  # type: ignore[arg-type]
            ),
            "background",
        ),
        (lambda: RenderConditions(gain=0.0), "gain"),
        (lambda: RenderConditions(gamma=-1.0), "gamma"),
        (lambda: RenderConditions(noise_sigma=-1.0), "noise_sigma"),
        (lambda: RenderConditions(blur_px=float("nan")), "blur_px"),
        (lambda: RenderConditions(jpeg_quality=0), "jpeg_quality"),
        (lambda: RenderConditions(jpeg_quality=95.0), "jpeg_quality"),  # type: ignore[arg-type]
        (lambda: RenderConditions(vignetting=1.0), "vignetting"),
        (lambda: RenderConditions.random(0), "rng"),  # type: ignore[arg-type]
        (lambda: make_background(BEBOP2, rng, kind="lava"), "kind"),
        (lambda: make_background(BEBOP2, rng, size_m=0.0), "size_m"),
        (lambda: make_background(BEBOP2, rng, px_per_m=-3.0), "px_per_m"),
        (lambda: make_background(BEBOP2, rng, size_m=100.0, px_per_m=1000.0), "size_m"),
        (lambda: make_background(BEBOP2, rng, keep_clear=((1.0, 2.0),)), "keep_clear"),  # type: ignore[arg-type]
        (lambda: make_background(None, rng), "camera"),  # type: ignore[arg-type]
        (lambda: pad_texture(PAPER, 0.0), "px_per_m"),
    ]
    for call, name in cases:
        with pytest.raises(ValueError, match=name):
            call()


def test_square_pixel_camera_draws_a_round_ring():
    cam = CameraIntrinsics(400, 400, 500.0, 500.0, 199.5, 199.5)
    result = render_view(PAPER, cam, CameraPose(0, 0, 1.2, 0), PadPose(), np.random.default_rng(0))
    ring_px = PAPER.ring_outer_radius_m * 500.0 / 1.2
    row = result.image[200, :].astype(float)
    bright = np.flatnonzero(row > (PAPER.ring_gray + PAPER.ground_gray) / 2)
    assert bright[-1] - bright[0] + 1 == pytest.approx(2 * ring_px, abs=1.0)
