"""Pad appearance: the front-end, colour projections, coloured profiles and their renders."""

import cv2
import numpy as np
import pytest

from helipad.appearance import fit_projection, pad_gray, project, projection_matrix, separation
from helipad.camera import BEBOP2
from helipad.detect import detect
from helipad.geometry import CameraPose, PadPose
from helipad.pad import MAT, ORANGE, PAPER, PRINT, PROFILES, PadSpec
from helipad.render import FLAT_GROUND_GRAY, RenderConditions, render_clutter_only, render_view
from services.bench.pads import is_hit, view
from services.cli import main
from services.padfile import load_pad, save_pad


@pytest.fixture(scope="module")
def frame():
    rng = np.random.default_rng(0)
    return rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)


@pytest.fixture(scope="module")
def grounds():
    from helipad.render import make_background

    rng = np.random.default_rng(2024)
    return [
        make_background(BEBOP2, rng, kind=k, size_m=14.0, px_per_m=60.0)
        for k in ("paving", "grass", "concrete")
    ]


def test_grey_profiles_see_exactly_the_frame_they_saw_before(frame):
    gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    for pad in (PAPER, MAT):
        assert pad_gray(gray, pad) is gray
        assert np.array_equal(pad_gray(frame, pad), gray)
        assert np.array_equal(pad_gray(gray[..., None], pad), gray)


def test_a_dark_marking_is_inverted_in_grey_and_colour_with_its_darkest_pixels_black(frame):
    gray = (40 + cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) // 2).astype(np.uint8)  # 40..167
    colour = np.repeat(gray[..., None], 3, axis=2)
    assert PRINT.marking == "dark" and PRINT.projection_bgr is None
    inverted = 255 - gray.astype(int)
    for image in (gray, colour):
        out = pad_gray(image, PRINT).astype(int)
        floor = int(inverted.max() - out.max())
        assert floor >= 88  # the inverted frame's darkest pixels were 88
        assert np.array_equal(out, np.maximum(inverted - floor, 0))  # inverted, then offset
        assert np.mean(out == 0) >= 0.005


def test_only_a_projection_with_an_offset_is_shifted_to_black():
    rng = np.random.default_rng(2)
    orange = np.array(ORANGE.color_bgr("ground"), float)
    frame = np.clip(orange + rng.normal(0, 3, (40, 40, 3)), 0, 255).astype(np.uint8)
    frame[:10] = ORANGE.color_bgr("h")
    assert np.array_equal(pad_gray(frame, ORANGE), project(frame, ORANGE.projection_bgr))
    signed = PadSpec.from_dict(ORANGE.to_dict() | {"projection_bgr": [0.6, 0.5, -0.1]})
    out, raw = pad_gray(frame, signed), project(frame, signed.projection_bgr)
    assert raw[20:].min() > 40 and out[20:].min() == 0
    floor = int(raw[0, 0]) - int(out[0, 0])
    assert np.array_equal(out, np.maximum(raw.astype(int) - floor, 0))


def test_projection_maps_the_colour_cube_onto_0_255_without_clipping():
    corners = np.array(
        [[[b, g, r] for b in (0, 255) for g in (0, 255) for r in (0, 255)]], np.uint8
    )
    for w in ((1, 0, 0), (-1, 0, 1), (0.2, -0.5, 0.3), (-1, -1, -1)):
        out = project(corners, w)
        assert out.min() == 0 and out.max() == 255, w
    m = projection_matrix((2, -2, 0))
    assert np.allclose(m, [[0.5, -0.5, 0, 127.5]])


def test_orange_projection_puts_white_above_grey_ground_above_orange():
    colours = np.array(
        [[ORANGE.color_bgr("h"), (150, 150, 152), ORANGE.color_bgr("ground")]], np.uint8
    )
    white, concrete, orange = project(colours, ORANGE.projection_bgr)[0]
    assert white > concrete > orange and white - orange > 150
    # the grey frame barely tells orange from concrete: that is why the colour is used
    grey = cv2.cvtColor(colours, cv2.COLOR_BGR2GRAY)[0]
    assert abs(int(grey[2]) - int(grey[1])) < 20


def test_fit_projection_beats_luminance_on_a_colour_pad_and_signs_the_marking_up():
    rng = np.random.default_rng(1)
    white = rng.normal((230, 230, 230), 12, (500, 3))
    yellow = rng.normal((40, 210, 230), 12, (500, 3))  # lighter than white in nothing but blue
    w, d_prime = fit_projection(white, yellow)
    assert sum(abs(v) for v in w) == pytest.approx(1.0)
    assert white.mean(axis=0) @ w > yellow.mean(axis=0) @ w
    assert d_prime > 3 * separation(white, yellow, (0.114, 0.587, 0.299))
    with pytest.raises(ValueError, match="8 samples"):
        fit_projection(white[:3], yellow)


def test_pad_gray_rejects_bad_frames():
    with pytest.raises(ValueError, match="uint8"):
        pad_gray(np.zeros((32, 32), np.float32), ORANGE)
    with pytest.raises(ValueError, match="shape"):
        pad_gray(np.zeros((32, 32, 4), np.uint8), ORANGE)
    with pytest.raises(ValueError, match="weights"):
        project(np.zeros((4, 4, 3), np.uint8), (0, 0, 0))


def test_appearance_fields_are_checked_by_name():
    cases = [
        ({"h_bgr": (300, 0, 0)}, "h_bgr"),
        ({"ground_bgr": (1, 2)}, "ground_bgr"),
        ({"ground_shape": "oval"}, "ground_shape"),
        ({"projection_bgr": (0, 0, 0)}, "projection_bgr"),
        ({"projection_bgr": (float("nan"), 0, 1)}, "projection_bgr"),
        ({"projection_bgr": [-0.6, -0.4, 0.0]}, "brighter than the disc"),
        ({"h_gray": 100}, "brighter, or both darker"),
    ]
    for changes, message in cases:
        with pytest.raises(ValueError, match=message):
            PadSpec.from_dict(ORANGE.to_dict() | changes)


def test_grey_profile_files_are_unchanged_and_colour_ones_round_trip(tmp_path):
    assert not {"h_bgr", "ground_shape", "projection_bgr"} & set(PAPER.to_dict())
    assert set(MAT.to_dict()) == set(PAPER.to_dict())
    for pad in (ORANGE, PRINT):
        path = tmp_path / f"{pad.name}.yaml"
        save_pad(pad, path)
        back = load_pad(str(path))
        assert back == pad and hash(back) == hash(pad)
        assert isinstance(back.h_bgr, tuple)


def test_builtin_profiles_describe_their_appearance():
    assert (ORANGE.marking, ORANGE.ground_shape, ORANGE.stroke_weight) == ("light", "round", "bold")
    assert (PRINT.marking, MAT.stroke_weight, PAPER.stroke_weight) == ("dark", "thin", "bold")
    for pad in PROFILES.values():
        assert pad.area_ratio_min < pad.area_ratio < pad.area_ratio_max


def test_cli_pad_show_lists_the_new_profiles_with_their_colours(capsys):
    assert main(["pad", "show", "orange"]) == 0
    out = capsys.readouterr().out
    assert "ground_bgr: [30, 105, 230]" in out and "marking: light" in out


def test_every_builtin_profile_renders_in_its_colours():
    rng = np.random.default_rng(0)
    pose = CameraPose(0, 0, 2.0, 0)
    for pad in PROFILES.values():
        r = render_view(pad, BEBOP2, pose, PadPose(), rng, color=True)
        u, v = np.round(r.center_uv).astype(int)
        assert tuple(r.image[v, u]) == pad.color_bgr("h"), pad.name  # the crossbar's middle
        # between the H's bar and the ring, on the disc
        du = round(0.5 * (pad.h_width_m / 2 + pad.ring_inner_radius_m) * BEBOP2.fx_px / 2.0)
        assert tuple(r.image[v, u + du]) == pad.color_bgr("ground"), pad.name
        grey = render_view(pad, BEBOP2, pose, PadPose(), rng).image
        assert grey[v, u] == pad.h_gray and grey[v, u + du] == pad.ground_gray
    # the orange disc is round: the corner of its bounding square is ground
    r = render_view(ORANGE, BEBOP2, pose, PadPose(), rng, color=True)
    g = 0.95 * ORANGE.ground_size_m / 2 * BEBOP2.fx_px / 2.0
    corner = np.round(r.center_uv + np.array([g, g * BEBOP2.fy_px / BEBOP2.fx_px])).astype(int)

    assert tuple(r.image[corner[1], corner[0]]) == (FLAT_GROUND_GRAY,) * 3


@pytest.mark.parametrize("name", sorted(PROFILES))
def test_every_builtin_profile_is_found_in_colour_and_grey_views(name, grounds):
    pad = PROFILES[name]
    rng = np.random.default_rng(sorted(PROFILES).index(name))
    for k, z in enumerate((2.0, 3.0)):
        r = view(pad, z, rng, grounds[k])
        assert r is not None
        assert is_hit(detect(r.image, pad), r), (name, z)
        assert is_hit(detect(cv2.cvtColor(r.image, cv2.COLOR_BGR2GRAY), pad), r), (name, z, "grey")


def test_no_builtin_profile_fires_on_cluttered_colour_ground(grounds):
    rng = np.random.default_rng(9)
    for i in range(4):
        pose = CameraPose(rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(1.5, 5), 0.3 * i)
        image = render_clutter_only(
            BEBOP2, pose, rng, RenderConditions.random(rng), background=grounds[i % 3], color=True
        )
        for pad in PROFILES.values():
            assert not detect(image, pad), (pad.name, i)
