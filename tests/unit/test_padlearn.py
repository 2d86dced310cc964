"""Learning a pad profile from a top-down photo: renders, a real frame, bad input."""

import json

import cv2
import numpy as np
import pytest

from helipad.camera import CameraIntrinsics
from helipad.geometry import CameraPose, PadPose
from helipad.pad import MAT, PAPER
from helipad.padlearn import learn_pad
from helipad.render import RenderConditions, make_background, render_view
from services.cli import main
from services.padfile import load_pad
from tests.datasets import HELIPORT_LANDING

DATASET = HELIPORT_LANDING
FRAME = DATASET / "images" / "frame148.jpg"  # the largest whole-mat view

#: A square-pixel camera: a top-down photo of a round ring is round.
PHOTO_CAMERA = CameraIntrinsics(800, 800, 1000.0, 1000.0, 399.5, 399.5)
GEOMETRY = (
    "ring_outer_radius_m",
    "ring_inner_radius_m",
    "h_height_m",
    "h_width_m",
    "h_stroke_m",
    "h_crossbar_m",
    "ground_size_m",
)


def _photo(pad, z_m, yaw_rad, seed):
    rng = np.random.default_rng(seed)
    bg = make_background(PHOTO_CAMERA, rng, kind="concrete", clutter=False, size_m=4, px_per_m=150)
    cond = RenderConditions(noise_sigma=2.0, jpeg_quality=85)
    pose = CameraPose(0.02, -0.01, z_m, yaw_rad)
    return render_view(pad, PHOTO_CAMERA, pose, PadPose(), rng, cond, background=bg).image


@pytest.mark.parametrize(("pad", "z_m", "yaw_rad"), [(PAPER, 1.4, 0.4), (MAT, 1.6, -1.2)])
def test_learns_the_geometry_of_a_rendered_pad(pad, z_m, yaw_rad):
    learned = learn_pad(_photo(pad, z_m, yaw_rad, 1), size_m=2 * pad.ring_outer_radius_m, name="x")
    assert learned and learned.pad is not None, learned.reason
    for name in GEOMETRY:
        assert getattr(learned.pad, name) == pytest.approx(getattr(pad, name), rel=0.03), name
    assert abs(learned.pad.h_gray - pad.h_gray) <= 6
    assert abs(learned.pad.ground_gray - pad.ground_gray) <= 6
    # the learnt ranges hold the pad's own ratio, as the built-in profiles do
    assert learned.pad.area_ratio_min < pad.area_ratio < learned.pad.area_ratio_max


def test_square_side_as_the_known_length_gives_the_same_scale():
    photo = _photo(PAPER, 1.4, 0.0, 2)
    learned = learn_pad(photo, size_m=PAPER.ground_size_m, size_of="square")
    assert learned and learned.pad is not None, learned.reason
    assert learned.pad.ring_outer_radius_m == pytest.approx(PAPER.ring_outer_radius_m, rel=0.02)


def test_learns_the_mat_from_a_real_frame():
    image = cv2.imread(str(FRAME))
    assert image is not None, f"dataset frame missing: {FRAME}"
    crop = image[40:650, 330:950]
    learned = learn_pad(np.asarray(crop, np.uint8), size_m=2 * MAT.ring_outer_radius_m)
    assert learned and learned.pad is not None, learned.reason
    for name in ("ring_inner_radius_m", "h_height_m", "h_width_m", "h_stroke_m"):
        assert getattr(learned.pad, name) == pytest.approx(getattr(MAT, name), rel=0.05), name
    # the crossbar in this frame runs along a fold of the mat and measures thinner
    assert learned.pad.h_crossbar_m == pytest.approx(MAT.h_crossbar_m, rel=0.15)
    assert 0.07 < learned.measured_px["area_ratio"] < 0.1
    assert learned.measured_px["h_center_offset"] < 0.02


def test_no_pad_in_clutter_or_blank_images_is_a_falsy_result_with_a_reason():
    rng = np.random.default_rng(3)
    blank = np.full((300, 400), 128, np.uint8)
    assert not learn_pad(blank, size_m=1.0)
    assert "contrast" in learn_pad(blank, size_m=1.0).reason
    noise = rng.integers(0, 256, (300, 400), dtype=np.uint8)
    assert not learn_pad(noise, size_m=1.0).pad
    ring_only = np.zeros((400, 400), np.uint8)
    cv2.circle(ring_only, (200, 200), 150, 255, 20)
    result = learn_pad(ring_only, size_m=1.0)
    assert not result and "H" in result.reason
    ring_with_letter = ring_only.copy()
    cv2.putText(ring_with_letter, "O", (140, 250), cv2.FONT_HERSHEY_SIMPLEX, 4, 255, 20)
    assert not learn_pad(ring_with_letter, size_m=1.0)


def test_cut_off_ring_is_refused():
    photo = _photo(PAPER, 1.4, 0.0, 4)
    result = learn_pad(photo[:, :330], size_m=0.72)
    assert not result and "ring" in result.reason


@pytest.mark.parametrize(
    ("image", "kwargs", "name"),
    [
        (np.zeros((100, 100), np.float32), {}, "uint8"),
        (np.zeros((100, 100, 4), np.uint8), {}, "shape"),
        (np.zeros((10, 10), np.uint8), {}, "32x32"),
        ([[0, 1], [2, 3]], {}, "numpy array"),
        (np.zeros((100, 100), np.uint8), {"size_m": 0.0}, "size_m"),
        (np.zeros((100, 100), np.uint8), {"size_of": "rim"}, "size_of"),
        (np.zeros((100, 100), np.uint8), {"name": ""}, "name"),
    ],
)
def test_bad_input_raises_value_error_naming_the_argument(image, kwargs, name):
    args = {"size_m": 1.0} | kwargs
    with pytest.raises(ValueError, match=name):
        learn_pad(image, **args)


def test_cli_learn_writes_a_pad_file_that_load_pad_reads(tmp_path, capsys):
    photo = tmp_path / "pad.png"
    cv2.imwrite(str(photo), _photo(MAT, 1.6, 0.3, 5))
    out = tmp_path / "mine.yaml"
    assert main(["pad", "learn", str(photo), "-o", str(out), "--size-m", "0.99", "--json"]) == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    pad = load_pad(str(out))
    assert pad.name == "mine" and report["pad"]["name"] == "mine"
    assert pad.h_stroke_m == pytest.approx(MAT.h_stroke_m, rel=0.03)


def test_cli_learn_reports_unreadable_images_and_no_pad(tmp_path, capsys):
    junk = tmp_path / "junk.png"
    junk.write_text("not an image")
    assert main(["pad", "learn", str(junk), "-o", str(tmp_path / "o.yaml"), "--size-m", "1"]) == 1
    assert "cannot read image" in capsys.readouterr().err
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((200, 200), 90, np.uint8))
    assert main(["pad", "learn", str(blank), "-o", str(tmp_path / "o.yaml"), "--size-m", "1"]) == 1
    assert "no pad learnt" in capsys.readouterr().err
    assert not (tmp_path / "o.yaml").exists()


# --------------------------------------------------------------------------- any pad, in colour

#: A smaller square-pixel camera for colour photos: keeps each learning well under a second.
SMALL_PHOTO = CameraIntrinsics(480, 480, 600.0, 600.0, 239.5, 239.5)


def _colour_photo(pad, kind, seed):
    rng = np.random.default_rng(seed)
    clear = ((0.0, 0.0, 0.75 * pad.ground_size_m),)
    bg = make_background(SMALL_PHOTO, rng, kind=kind, size_m=4, px_per_m=100, keep_clear=clear)
    cond = RenderConditions(noise_sigma=2.0, jpeg_quality=85, vignetting=0.2, gradient=0.2)
    pose = CameraPose(0.01, -0.02, 1.95 * pad.ground_size_m, 0.4)  # the disc 60 % across
    return render_view(
        pad, SMALL_PHOTO, pose, PadPose(), rng, cond, background=bg, color=True
    ).image


@pytest.mark.parametrize(
    ("label", "kind"),
    [
        ("white on orange", "concrete"),
        ("white on blue", "grass"),
        ("black on white", "paving"),
        ("mat", "concrete"),
    ],
)
def test_learns_each_design_from_one_colour_photo_and_then_finds_it(label, kind):
    from helipad.camera import BEBOP2
    from helipad.detect import detect
    from services.bench.pads import designs, is_hit, view

    pad = designs()[label]
    learned = learn_pad(_colour_photo(pad, kind, 7), size_m=2 * pad.ring_outer_radius_m)
    assert learned and learned.pad is not None, learned.reason
    got = learned.pad
    for name in GEOMETRY:
        assert getattr(got, name) == pytest.approx(getattr(pad, name), rel=0.04), name
    assert (got.marking, got.ground_shape) == (pad.marking, pad.ground_shape)
    assert (got.projection_bgr is None) == (pad.projection_bgr is None)
    assert (
        max(
            abs(a - b)
            for a, b in zip(got.color_bgr("ground"), pad.color_bgr("ground"), strict=True)
        )
        <= 12
    )
    rng = np.random.default_rng(3)
    bg = make_background(BEBOP2, rng, kind="paving", size_m=8, px_per_m=60)
    for z in (2.0, 3.0):
        r = view(pad, z, rng, bg)
        assert is_hit(detect(r.image, got), r), z


def test_learns_an_orange_pad_on_grass_the_grey_only_learner_refused():
    # This photo: the grey-only learner said "no whole ring in view (a bright
    # region touches the image edge)": at Otsu's level the orange disc and the
    # grass fell on the same side.
    from services.bench.pads import designs

    pad = designs()["white on orange"]
    rng = np.random.default_rng(0)
    bg = make_background(
        PHOTO_CAMERA, rng, kind="grass", size_m=4, px_per_m=150, keep_clear=((0, 0, 0.5),)
    )
    cond = RenderConditions(noise_sigma=2.0, jpeg_quality=85, vignetting=0.2, gradient=0.2)
    image = render_view(
        pad,
        PHOTO_CAMERA,
        CameraPose(0.0, 0.0, 1.6, 0.3),
        PadPose(),
        rng,
        cond,
        background=bg,
        color=True,
    ).image
    learned = learn_pad(image, size_m=0.68)
    assert learned and learned.pad is not None, learned.reason
    assert learned.pad.h_stroke_m == pytest.approx(pad.h_stroke_m, rel=0.04)
    assert learned.pad.ground_size_m == pytest.approx(pad.ground_size_m, rel=0.03)


def test_size_of_disc_scales_by_the_round_disc_diameter():
    from services.bench.pads import designs

    pad = designs()["white on orange"]
    learned = learn_pad(_colour_photo(pad, "concrete", 8), size_m=0.8, size_of="disc")
    assert learned and learned.pad is not None, learned.reason
    assert learned.pad.ring_outer_radius_m == pytest.approx(pad.ring_outer_radius_m, rel=0.02)


def test_cli_learn_of_a_colour_photo_writes_a_profile_with_its_appearance(tmp_path, capsys):
    from services.bench.pads import designs

    photo = tmp_path / "orange.png"
    cv2.imwrite(str(photo), _colour_photo(designs()["white on orange"], "concrete", 9))
    out = tmp_path / "orange.yaml"
    assert main(["pad", "learn", str(photo), "-o", str(out), "--size-m", "0.68"]) == 0
    pad = load_pad(str(out))
    assert pad.projection_bgr is not None and pad.ground_shape == "round"
    assert [p.name for p in tmp_path.iterdir()] != [] and not list(tmp_path.glob(".*.tmp"))
