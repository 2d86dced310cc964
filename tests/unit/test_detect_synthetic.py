"""Statistical detector accuracy on rendered views (recall, corner error and labels on
random views; no false positive on clutter)."""

from __future__ import annotations

import numpy as np
import pytest

from helipad.camera import BEBOP2
from helipad.corners import half_turn_relabel
from helipad.detect import detect
from helipad.geometry import BODY_TO_CAMERA, CameraPose, PadPose
from helipad.pad import PAPER
from helipad.render import RenderConditions, make_background, render_clutter_only, render_view

N_VIEWS = 500
#: A regression guard on fixed seeds: ``helipad bench pads`` and ``helipad bench range``
#: measure the false positives of every profile on 300 pad-free views each.
N_NEGATIVES = 100


def random_pose(rng):
    """Altitude 0.8-6 m, tilt up to 15 degrees, any yaw."""
    tilt, azimuth = np.deg2rad(rng.uniform(0, 15)), rng.uniform(-np.pi, np.pi)
    x, y, z, yaw = rng.uniform([-8, -8, 0.8, -np.pi], [8, 8, 6.0, np.pi])
    return CameraPose(x, y, z, yaw, tilt * np.cos(azimuth), tilt * np.sin(azimuth))


def pad_under_pixel(pose, rng):
    """A pad whose centre projects to a random pixel (ray through it meets the ground)."""
    u, v = rng.uniform(0, BEBOP2.width_px), rng.uniform(0, BEBOP2.height_px)
    ray_c = np.array([(u - BEBOP2.cx_px) / BEBOP2.fx_px, (v - BEBOP2.cy_px) / BEBOP2.fy_px, 1.0])
    ray_w = pose.rotation @ BODY_TO_CAMERA @ ray_c
    p = pose.position - pose.z_m / ray_w[2] * ray_w
    return PadPose(p[0], p[1], rng.uniform(-np.pi, np.pi))


@pytest.fixture(scope="module")
def backgrounds():
    rng = np.random.default_rng(2024)
    return [
        make_background(BEBOP2, rng, kind=k, size_m=24.0, px_per_m=70.0)
        for k in ("paving", "grass", "concrete", "paving")
    ]


@pytest.mark.slow
def test_paper_pad_recall_corner_error_and_labels_on_random_views(backgrounds):
    rng = np.random.default_rng(11)
    found, errors, n = 0, [], 0
    while n < N_VIEWS:
        pose = random_pose(rng)
        r = render_view(
            PAPER,
            BEBOP2,
            pose,
            pad_under_pixel(pose, rng),
            rng,
            RenderConditions.random(rng),
            background=backgrounds[n % 4],
        )
        if not r.fully_visible:
            continue
        n += 1
        det = detect(r.image, PAPER)
        if not det or np.linalg.norm(det.center_uv - r.center_uv) > 0.2 * det.radius_px:
            continue
        found += 1
        direct = np.linalg.norm(det.corners_uv - r.corners_uv, axis=1)
        turned = np.linalg.norm(half_turn_relabel(det.corners_uv) - r.corners_uv, axis=1)
        err = direct if direct.max() <= turned.max() else turned
        assert err.max() < 5.0, f"labels disagree with the truth beyond the half turn: {err}"
        errors.extend(err)
    recall = found / N_VIEWS
    print(
        f"recall {recall:.3f}, corner error median {np.median(errors):.2f} px, "
        f"p95 {np.percentile(errors, 95):.2f} px"
    )
    assert recall >= 0.99
    assert np.median(errors) <= 1.0
    assert np.percentile(errors, 95) <= 2.5


@pytest.mark.slow
def test_no_false_positive_on_clutter_only_views(backgrounds):
    rng = np.random.default_rng(12)
    false = 0
    for i in range(N_NEGATIVES):
        image = render_clutter_only(
            BEBOP2,
            random_pose(rng),
            rng,
            RenderConditions.random(rng),
            background=backgrounds[i % 4],
        )
        false += bool(detect(image, PAPER))
    assert false == 0
