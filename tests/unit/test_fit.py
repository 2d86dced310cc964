"""The pad model fit at range (helipad.fit) and the detector on small pads
(docs/architecture.md §7.3)."""

from __future__ import annotations

import argparse

import cv2
import numpy as np
import pytest

from helipad.camera import BEBOP2
from helipad.corners import label_corners
from helipad.detect import detect
from helipad.fit import FitParams, fit_pad, h_axis_rad
from helipad.geometry import BODY_TO_CAMERA, CameraPose, PadPose
from helipad.pad import MAT, ORANGE, PAPER
from helipad.render import RenderConditions, make_background, render_clutter_only, render_view
from services.bench import range as bench_range
from services.bench.range import corner_errors, scaled_pad

PAD = scaled_pad(PAPER)  # a 0.60 m ring, as in docs/architecture.md §7.3


@pytest.fixture(scope="module")
def ground():
    return make_background(
        BEBOP2, np.random.default_rng(7), kind="paving", size_m=20.0, px_per_m=40.0
    )


def small_view(rng, ring_px, ground, conditions=None, tilt_deg=5.0, pad=PAD):
    """A view of ``pad`` with its ring's outer radius about ``ring_px``, anywhere, any yaw."""
    z = pad.ring_outer_radius_m * BEBOP2.fx_px / ring_px
    tilt, az = np.deg2rad(rng.uniform(0, tilt_deg)), rng.uniform(-np.pi, np.pi)
    pose = CameraPose(0.0, 0.0, z, rng.uniform(-np.pi, np.pi), tilt * np.cos(az), tilt * np.sin(az))
    m = 1.5 * ring_px
    u, v = rng.uniform(m, BEBOP2.width_px - m), rng.uniform(m, BEBOP2.height_px - m)
    ray_w = (
        pose.rotation
        @ BODY_TO_CAMERA
        @ np.array([(u - BEBOP2.cx_px) / BEBOP2.fx_px, (v - BEBOP2.cy_px) / BEBOP2.fy_px, 1.0])
    )
    p = pose.position - z / ray_w[2] * ray_w
    pad_pose = PadPose(p[0], p[1], rng.uniform(-np.pi, np.pi))
    return render_view(pad, BEBOP2, pose, pad_pose, rng, conditions, background=ground)


def truth(r):
    return label_corners(r.corners_uv, r.center_uv).corners


@pytest.mark.parametrize("pad", [PAD, scaled_pad(MAT)], ids=["bold", "thin-stroke"])
def test_fit_reads_the_12_corners_of_a_14_to_20_px_pad_in_label_order(ground, pad):
    rng = np.random.default_rng(3)
    for ring_px in np.linspace(14, 20, 4):
        r = small_view(
            rng, ring_px, ground, RenderConditions(noise_sigma=2.0, blur_px=1.5), pad=pad
        )
        r_in = ring_px * pad.ring_inner_radius_m / pad.ring_outer_radius_m
        # A rough start, as a Hough circle gives: a pixel off, the radius 10 % off.
        start = r.center_uv + rng.uniform(-1, 1, 2)
        fit = fit_pad(r.image, start, r_in * rng.uniform(0.9, 1.1), pad)
        assert fit, fit.reason
        err, shift = corner_errors(fit.corners_uv, truth(r))
        assert shift == 0, "labels not in the paper's order"
        assert err.max() < 0.6, err
        assert np.linalg.norm(fit.center_uv - r.center_uv) < 0.3
        assert fit.inner_radius_px == pytest.approx(r_in, rel=0.05)
        # The paper's checks, as measured on the fitted pad (area from the paint's mass).
        assert fit.checks["diag_offset"] <= 1.5 / r_in  # the start was up to sqrt(2) px off
        assert fit.checks["centroid_offset"] <= pad.center_tolerance
        assert pad.area_ratio_min <= fit.checks["area_ratio"] <= pad.area_ratio_max


def test_fit_refuses_a_ring_with_no_h_or_a_letter_in_it():
    for letter in ("", "X", "O", "8"):
        img = np.full((120, 160), 30, np.uint8)
        cv2.circle(img, (80, 60), 15, 230, 3, cv2.LINE_AA)
        if letter:
            cv2.putText(img, letter, (74, 66), cv2.FONT_HERSHEY_SIMPLEX, 0.45, 230, 2, cv2.LINE_AA)
        fit = fit_pad(img, (80.0, 60.0), 13.5, PAD)
        assert not fit, f"fitted a ring with {letter or 'nothing'!r} in it"
        assert fit.reason


def test_h_axis_is_recovered_modulo_a_quarter_turn():
    for angle_deg in (0.0, 17.0, 44.0, 71.0, -30.0):
        img = np.full((80, 80), 20.0, np.float32)
        rot = cv2.getRotationMatrix2D((40, 40), -angle_deg, 1.0)  # u towards v positive
        for x0, y0, x1, y1 in ((24, 20, 32, 60), (48, 20, 56, 60), (32, 36, 48, 44)):
            quad = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], np.float64)
            pts = quad @ rot[:, :2].T + rot[:, 2]
            cv2.fillPoly(img, [np.round(pts * 16).astype(np.int32)], 220.0, cv2.LINE_AA, 4)
        got = np.degrees(h_axis_rad(img, (40, 40), 30))
        diff = (got - angle_deg + 45) % 90 - 45
        assert abs(diff) < 4.0, (angle_deg, got)  # a start for the fit, well inside its reach


def test_fit_rejects_bad_arguments():
    with pytest.raises(ValueError, match="gray"):
        fit_pad(np.zeros((10, 10), np.float32), (5, 5), 3.0, PAD)
    with pytest.raises(ValueError, match="finite"):
        fit_pad(np.zeros((40, 40), np.uint8), (np.nan, 5), 3.0, PAD)
    with pytest.raises(ValueError, match="radius"):
        fit_pad(np.zeros((40, 40), np.uint8), (20, 20), -1.0, PAD)
    with pytest.raises(ValueError, match="work_radius_px"):
        FitParams(work_radius_px=2)
    # A flat frame is a falsy result, never an exception.
    assert not fit_pad(np.full((60, 60), 90, np.uint8), (30.0, 30.0), 10.0, PAD)


def test_detect_finds_14_to_20_px_pads_with_labels_in_order(ground):
    rng = np.random.default_rng(5)
    for ring_px in (14.0, 15.5, 17.0, 20.0):
        r = small_view(rng, ring_px, ground, RenderConditions.random(rng))
        det = detect(r.image, PAD)
        assert det, [c.reason for c in det.candidates]
        assert np.linalg.norm(det.center_uv - r.center_uv) < 0.1 * ring_px
        err, shift = corner_errors(det.corners_uv, truth(r))
        assert shift == 0
        assert np.median(err) < 0.6


def test_altitude_hint_finds_a_small_pad_too(ground):
    rng = np.random.default_rng(6)
    r = small_view(rng, 16.0, ground, RenderConditions(noise_sigma=2.0))
    det = detect(r.image, PAD, radius_hint_px=16.0)
    assert det and np.linalg.norm(det.center_uv - r.center_uv) < 1.0


def test_no_detection_on_pad_free_cluttered_views_from_1_to_12_m():
    rng = np.random.default_rng(8)
    # Rings without an H, an H without a ring, letters in rings: 0.24-1.1 m across.
    clutter = make_background(BEBOP2, rng, size_m=30.0, px_per_m=30.0, n_clutter=60)
    for z in (1.0, 3.0, 6.0, 9.0, 12.0):
        pose = CameraPose(rng.uniform(-9, 9), rng.uniform(-9, 9), z, rng.uniform(-np.pi, np.pi))
        image = render_clutter_only(
            BEBOP2, pose, rng, RenderConditions.random(rng), background=clutter
        )
        assert not detect(image, PAD)


def test_bench_range_refuses_bad_arguments_with_one_line(capsys):
    good = {"pad": "paper", "views": 1, "negatives": 0, "heights": "12", "seed": 0, "json": False}
    for bad in (
        {"views": 0},
        {"negatives": -1},
        {"heights": "3,x"},
        {"heights": "-2"},
        {"pad": "no-such-pad"},
    ):
        assert bench_range.run(argparse.Namespace(**{**good, **bad})) == 2
        out = capsys.readouterr().out.strip().splitlines()
        assert len(out) == 1 and out[0].startswith("error:")


def test_corner_errors_tell_a_half_turn_or_shift_of_the_labels():
    c = PAD.corners_m() * 100 + 200
    assert corner_errors(c, c)[1] == 0
    turned = np.concatenate(
        [np.roll(c[g], -2, axis=0) for g in (slice(0, 4), slice(4, 8), slice(8, 12))]
    )
    assert corner_errors(turned, c)[1] == 2


@pytest.mark.parametrize("design", [ORANGE, MAT], ids=["orange", "mat"])
def test_fit_measures_the_area_ratio_of_a_13_to_16_px_colour_pad(design):
    # The disc's level is taken clear of the paint's blur and, on a round disc, on the
    # disc only: taking the blur's lift for the disc hid a third of the H at 12 m.
    # (The print pad measures 1.1-1.35 here: its 1.7 px ring loses paint to the blur.)
    from helipad.appearance import pad_gray

    pad = scaled_pad(design)
    ground = make_background(
        BEBOP2, np.random.default_rng(11), kind="grass", size_m=20.0, px_per_m=40.0, clutter=False
    )
    rng = np.random.default_rng(5)
    nominal = pad.h_area_m2 / (np.pi * pad.ring_inner_radius_m**2)
    ratios = []
    for ring_px in (13.4, 14.5, 16.0):
        z = pad.ring_outer_radius_m * BEBOP2.fx_px / ring_px
        pose = CameraPose(0.0, 0.0, z, rng.uniform(-np.pi, np.pi))
        r = render_view(
            pad,
            BEBOP2,
            pose,
            PadPose(0.3, -0.2, rng.uniform(-np.pi, np.pi)),
            rng,
            RenderConditions(noise_sigma=2.0, blur_px=1.5),
            background=ground,
            color=True,
        )
        r_in = ring_px * pad.ring_inner_radius_m / pad.ring_outer_radius_m
        fit = fit_pad(pad_gray(r.image, pad), r.center_uv, r_in, pad)
        assert fit, fit.reason
        ratios.append(fit.checks["area_ratio"] / nominal)
    assert np.all(np.abs(np.array(ratios) - 1) < 0.25), ratios


def test_fit_starts_from_the_best_of_several_radius_guesses(ground):
    rng = np.random.default_rng(4)
    r = small_view(rng, 14.0, ground, RenderConditions(noise_sigma=2.0))
    rough = 14.0 * PAD.ring_inner_radius_m / PAD.ring_outer_radius_m
    r_in = fit_pad(r.image, r.center_uv, rough * np.linspace(0.8, 1.2, 5), PAD).inner_radius_px
    assert np.isfinite(r_in)
    assert not fit_pad(r.image, r.center_uv, 1.3 * r_in, PAD)  # too far from the truth
    single = fit_pad(r.image, r.center_uv, r_in, PAD)
    fit = fit_pad(r.image, r.center_uv, [1.3 * r_in, r_in], PAD)
    assert single and fit
    np.testing.assert_allclose(fit.corners_uv, single.corners_uv)
    with pytest.raises(ValueError):
        fit_pad(r.image, r.center_uv, [r_in, -1.0], PAD)
