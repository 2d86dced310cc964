"""``helipad bench range``: recall, false positives, corner error and time per height vs ArUco.

Rendered colour views of the pad scaled to a 0.60 m ring (outer diameter) at
heights 1 to 12 m: random yaw, camera tilt up to 5 degrees, the pad anywhere
with its whole ring in view, random light, noise, blur and JPEG
(``RenderConditions.random``), on colour paving, grass and concrete with
clutter. Every view is rendered twice from the same clean scene: once with
the pad, once with an ArUco DICT_4X4_50 marker as wide as the ring's outer
diameter (on a quiet zone of one cell) in the pad's place, drawn in the
pad's own darkest and lightest colours (black on white whichever of marking
and disc is the dark one), both then spoilt by the same camera artefacts with
the same noise. Pad-free views at the same heights (``--negatives``) count
the false positives. Both detectors get the same colour frames, run
single-threaded, interleaved view by view, full frame and no hint; times are
the calling thread's CPU time (robust to other processes on the machine),
wall time beside. A pad counts as found when its centre is within a fifth of
the ring radius of the truth; its corner error is measured against the truth
labelled by the same canonical rule, and a labelling that matches better
after a quarter or half turn of the labels is counted as a label-order error.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
from typing import Any

HEIGHTS_M = (1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0, 12.0)
RING_DIAMETER_M = 0.60
MAX_TILT_DEG = 5.0


def register(sub: argparse._SubParsersAction) -> None:
    from helipad.pad import DEFAULT_PAD

    p = sub.add_parser("range", help="recall per height 1-12 m, ours vs ArUco DICT_4X4_50")
    p.add_argument("--pad", default=DEFAULT_PAD, help="built-in profile name or pad YAML file")
    p.add_argument("--views", type=int, default=30, help="views per height (default 30)")
    p.add_argument(
        "--negatives", type=int, default=30, help="pad-free views per height (default 30)"
    )
    p.add_argument(
        "--heights",
        default=",".join(f"{h:g}" for h in HEIGHTS_M),
        help="comma-separated heights, metres",
    )
    p.add_argument("--seed", type=int, default=0, help="random seed of the views")
    p.add_argument("--json", action="store_true", help="also print a last line of JSON")
    p.set_defaults(func=run)


def scaled_pad(pad: Any, ring_diameter_m: float = RING_DIAMETER_M) -> Any:
    """The pad with every length scaled so its ring's outer diameter is ``ring_diameter_m``."""
    k = ring_diameter_m / (2 * pad.ring_outer_radius_m)
    lengths = {
        f.name: getattr(pad, f.name) * k for f in dataclasses.fields(pad) if f.name.endswith("_m")
    }
    return dataclasses.replace(pad, **lengths)


def _tilted_pose(rng: Any, x_m: float, y_m: float, z_m: float) -> Any:
    import numpy as np

    from helipad.geometry import CameraPose

    tilt, azimuth = np.deg2rad(rng.uniform(0, MAX_TILT_DEG)), rng.uniform(-np.pi, np.pi)
    return CameraPose(
        x_m,
        y_m,
        z_m,
        float(rng.uniform(-np.pi, np.pi)),
        float(tilt * np.cos(azimuth)),
        float(tilt * np.sin(azimuth)),
    )


def _view_pose(rng: Any, z_m: float, camera: Any, pad: Any) -> tuple[Any, Any]:
    """A camera at ``z_m`` tilted up to 5 degrees, and a pad whose ring is wholly in view."""
    import numpy as np

    from helipad.geometry import BODY_TO_CAMERA, PadPose

    pose = _tilted_pose(rng, 0.0, 0.0, z_m)
    # The marker's corners too (sqrt 2 of the ring radius), with a margin for tilt.
    r_px = pad.ring_outer_radius_m * camera.fx_px / z_m * 1.45
    u = rng.uniform(r_px, camera.width_px - r_px)
    v = rng.uniform(r_px, camera.height_px - r_px)
    ray_c = np.array([(u - camera.cx_px) / camera.fx_px, (v - camera.cy_px) / camera.fy_px, 1.0])
    ray_w = pose.rotation @ BODY_TO_CAMERA @ ray_c
    p = pose.position - pose.z_m / ray_w[2] * ray_w
    return pose, PadPose(float(p[0]), float(p[1]), float(rng.uniform(-np.pi, np.pi)))


def _marker_in_view(homography: Any, pad: Any, camera: Any) -> bool:
    import numpy as np

    r = pad.ring_outer_radius_m
    q = np.array([[-r, -r, 1], [r, -r, 1], [r, r, 1], [-r, r, 1]]) @ homography.T
    uv = q[:, :2] / q[:, 2:]
    return bool(np.all((uv >= 0) & (uv <= [camera.width_px - 1, camera.height_px - 1])))


def marker_colors(pad: Any) -> tuple[Any, Any]:
    """The marker's black and white: the darker and the lighter of the pad's marking
    and disc colours (BGR), so every pad's marker is black on white in its own contrast."""
    import numpy as np

    mark, disc = (np.asarray(pad.color_bgr(p), np.float32) for p in ("h", "ground"))
    return (mark, disc) if pad.marking == "dark" else (disc, mark)


def _marker_scene(clean: Any, homography: Any, pad: Any) -> Any:
    """The clean frame with a 4x4 marker (ring-outer-diameter wide) over the pad, float32."""
    import cv2
    import numpy as np

    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    cells = 6  # 4x4 bits and a one-cell black border
    px_cell = 64
    marker = cv2.aruco.generateImageMarker(dictionary, 7, cells * px_cell, borderBits=1)
    quiet = cv2.copyMakeBorder(
        marker, px_cell, px_cell, px_cell, px_cell, cv2.BORDER_CONSTANT, value=255
    )
    n = quiet.shape[0]
    half_m = pad.ring_outer_radius_m * (cells + 2) / cells  # the marker plus its quiet zone
    black, white = marker_colors(pad)
    t = quiet.astype(np.float32) / 255.0
    if clean.ndim == 3:
        tex = black + (white - black) * t[..., None]
    else:
        lo, hi = sorted((float(pad.ground_gray), float(pad.h_gray)))
        tex = lo + (hi - lo) * t
    tex = np.ascontiguousarray(tex, np.float32)
    # Texel centres to pad-plane metres, then to pixels.
    k = 2 * half_m / n
    to_plane = np.array([[k, 0, 0.5 * k - half_m], [0, k, 0.5 * k - half_m], [0, 0, 1.0]])
    M = homography @ to_plane
    h, w = clean.shape[:2]
    # Supersample 4x then average: an antialiased marker like the pad's texture.
    up = np.diag([4.0, 4.0, 1.0]) @ np.array([[1, 0, 1.5 / 4], [0, 1, 1.5 / 4], [0, 0, 1]])
    big = (w * 4, h * 4)
    warped = cv2.warpPerspective(tex, up @ M, big, flags=cv2.INTER_LINEAR)
    alpha = cv2.warpPerspective(
        np.ones(tex.shape[:2], np.float32), up @ M, big, flags=cv2.INTER_LINEAR
    )
    warped = cv2.resize(warped, (w, h), interpolation=cv2.INTER_AREA)
    alpha = cv2.resize(alpha, (w, h), interpolation=cv2.INTER_AREA)
    if clean.ndim == 3:
        alpha = alpha[..., None]
    scene = clean.astype(np.float32)
    return scene * (1 - alpha) + warped


def _grounds(seed: int) -> list[Any]:
    """Colour paving, grass and concrete with clutter, 40 m tiles."""
    import numpy as np

    from helipad.camera import BEBOP2
    from helipad.render import make_background

    rng = np.random.default_rng(seed)
    return [
        make_background(BEBOP2, rng, kind=k, size_m=40.0, px_per_m=50.0)
        for k in ("paving", "grass", "concrete")
    ]


def make_views(
    pad: Any, n_per_height: int, seed: int, heights: Any = HEIGHTS_M, *, color: bool = True
) -> list[dict[str, Any]]:
    """Per view: height, truth, the pad frame and the marker frame (same artefacts)."""
    import numpy as np

    from helipad.camera import BEBOP2
    from helipad.corners import label_corners
    from helipad.render import (
        RenderConditions,
        _apply_camera,  # the renderer's own camera model, applied to both scenes alike
        render_view,
    )

    rng = np.random.default_rng(seed)
    grounds = _grounds(seed)
    views = []
    for z in heights:
        made = 0
        while made < n_per_height:
            pose, pad_pose = _view_pose(rng, z, BEBOP2, pad)
            clean = render_view(
                pad,
                BEBOP2,
                pose,
                pad_pose,
                rng,
                RenderConditions.clean(),
                background=grounds[made % 3],
                color=color,
            )
            if not (clean.fully_visible and _marker_in_view(clean.homography, pad, BEBOP2)):
                continue
            made += 1
            cond = RenderConditions.random(rng)
            state = rng.bit_generator.state
            image = _apply_camera(clean.image.astype(np.float32), cond, rng, BEBOP2)
            rng.bit_generator.state = state  # the same noise on the marker frame
            marker = _apply_camera(
                _marker_scene(clean.image, clean.homography, pad), cond, rng, BEBOP2
            )
            truth = label_corners(clean.corners_uv, clean.center_uv)
            ring_px = pad.ring_outer_radius_m * BEBOP2.fx_px / z
            views.append(
                {
                    "z_m": z,
                    "image": image,
                    "marker": marker,
                    "ring_px": ring_px,
                    "center_uv": clean.center_uv,
                    "corners_uv": truth.corners,
                }
            )
    return views


def make_negatives(n_per_height: int, seed: int, heights: Any = HEIGHTS_M) -> list[dict[str, Any]]:
    """Pad-free colour views of the cluttered grounds at each height: ``z_m``, ``image``."""
    import numpy as np

    from helipad.camera import BEBOP2
    from helipad.render import RenderConditions, render_clutter_only

    rng = np.random.default_rng(seed + 7919)
    grounds = _grounds(seed + 1)
    out = []
    for z in heights:
        for i in range(n_per_height):
            pose = _tilted_pose(rng, float(rng.uniform(-20, 20)), float(rng.uniform(-20, 20)), z)
            image = render_clutter_only(
                BEBOP2,
                pose,
                rng,
                RenderConditions.random(rng),
                background=grounds[i % 3],
                color=True,
            )
            out.append({"z_m": z, "image": image})
    return out


def corner_errors(found_uv: Any, truth_uv: Any) -> tuple[Any, int]:
    """Per-corner error (12,) and the label shift (0 = the paper's order) that fits best.

    Shift k rotates every group's labels by k places (2: the half turn).
    """
    import numpy as np

    from helipad.corners import GROUPS

    errs = []
    for k in range(4):
        moved = np.concatenate([np.roll(found_uv[g], -k, axis=0) for g in GROUPS])
        errs.append(np.linalg.norm(moved - truth_uv, axis=1))
    best = int(np.argmin([e.max() for e in errs]))
    return errs[0], best


def _heights(text: str) -> list[float]:
    heights = [float(h) for h in text.split(",") if h.strip()]
    if not heights or min(heights) <= 0:
        raise ValueError("heights must be positive numbers")
    return heights


def run(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np

    from helipad.camera import BEBOP2
    from helipad.detect import detect
    from services.benchutil import percentiles, timed_ms
    from services.cli.commands.bench import machine_line
    from services.padfile import load_pad

    if args.views < 1 or args.negatives < 0:
        print("error: --views must be >= 1 and --negatives >= 0")
        return 2
    try:
        heights = _heights(args.heights)
    except ValueError:
        print(f"error: --heights must be comma-separated positive numbers, got {args.heights!r}")
        return 2
    try:
        pad = scaled_pad(load_pad(args.pad))
    except ValueError as exc:
        print(f"error: {exc}")
        return 2
    cv2.setNumThreads(1)
    views = make_views(pad, args.views, args.seed, heights)
    negatives = make_negatives(args.negatives, args.seed, heights)
    aruco = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), cv2.aruco.DetectorParameters()
    )
    for v in views[:3]:  # warm-up
        detect(v["image"], pad)
        aruco.detectMarkers(v["marker"])
    det_ms, aru_ms, det_wall, aru_wall, neg_ms, neg_aru_ms = [], [], [], [], [], []
    rows: dict[float, dict[str, Any]] = {
        z: {"n": 0, "found": 0, "aruco": 0, "errors": [], "label_errors": 0, "neg": 0, "false": 0}
        for z in heights
    }
    for v in views:  # interleaved: a loaded machine slows both alike
        det, wall, ms = timed_ms(detect, v["image"], pad)
        det_ms.append(ms)
        det_wall.append(wall)
        (_, ids, _), wall, ms = timed_ms(aruco.detectMarkers, v["marker"])
        aru_ms.append(ms)
        aru_wall.append(wall)
        row = rows[v["z_m"]]
        row["n"] += 1
        row["aruco"] += ids is not None and 7 in ids.ravel()
        if det and np.linalg.norm(det.center_uv - v["center_uv"]) <= 0.2 * v["ring_px"]:
            row["found"] += 1
            err, shift = corner_errors(det.corners_uv, v["corners_uv"])
            row["label_errors"] += shift != 0
            if shift == 0:
                row["errors"].extend(err.tolist())
    for v in negatives:
        det, _, ms = timed_ms(detect, v["image"], pad)
        neg_ms.append(ms)
        _, _, ms = timed_ms(aruco.detectMarkers, v["image"])
        neg_aru_ms.append(ms)
        rows[v["z_m"]]["neg"] += 1
        rows[v["z_m"]]["false"] += bool(det)
    print(machine_line())
    print(
        f"pad {pad.name} scaled to a {RING_DIAMETER_M:.2f} m ring, {args.views} views and "
        f"{args.negatives} pad-free views per height, 856x480 colour, "
        "tilt <= 5 deg, single thread, full frame, no hint"
    )
    print(
        " height  ring px  recall  aruco   corner err median/p95 px  label errors  false positives"
    )
    recall, aruco_recall, err_med, err_p95, label_err, false = [], [], [], [], [], []
    for z in heights:
        row = rows[z]
        rec, arec = row["found"] / row["n"], row["aruco"] / row["n"]
        e = percentiles(row["errors"])
        recall.append(round(rec, 4))
        aruco_recall.append(round(arec, 4))
        err_med.append(round(e["p50"], 3) if row["errors"] else None)  # JSON has no NaN
        err_p95.append(round(e["p95"], 3) if row["errors"] else None)
        label_err.append(row["label_errors"])
        false.append(row["false"])
        ring_px = pad.ring_outer_radius_m * BEBOP2.fx_px / z
        print(
            f"{z:6.1f} m {ring_px:7.1f} {100 * rec:6.1f} % {100 * arec:5.1f} %   "
            f"{e['p50']:8.2f} / {e['p95']:5.2f}          {row['label_errors']:<13} "
            f"{row['false']}/{row['neg']}"
        )
    d, a = percentiles(det_ms), percentiles(aru_ms)
    dw, aw = percentiles(det_wall), percentiles(aru_wall)
    print(
        f"cpu time per frame with a pad: ours median {d['p50']:.2f} ms p95 {d['p95']:.2f} ms; "
        f"aruco median {a['p50']:.2f} ms p95 {a['p95']:.2f} ms; "
        f"ratio median {d['p50'] / a['p50']:.2f} p95 {d['p95'] / a['p95']:.2f}"
    )
    nd, na = percentiles(neg_ms), percentiles(neg_aru_ms)
    if neg_ms:
        print(
            f"cpu time per pad-free frame: ours median {nd['p50']:.2f} ms p95 "
            f"{nd['p95']:.2f} ms; aruco median {na['p50']:.2f} ms p95 {na['p95']:.2f} ms; "
            f"ratio median {nd['p50'] / na['p50']:.2f} "
            f"p95 {nd['p95'] / na['p95']:.2f}"
        )
    print(
        f"wall time per frame: ours median {dw['p50']:.2f} ms; aruco median {aw['p50']:.2f} ms; "
        f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}"
    )
    if args.json:
        nan_free = {k: (round(x, 3) if np.isfinite(x) else None) for k, x in nd.items()}
        nan_free_a = {k: (round(x, 3) if np.isfinite(x) else None) for k, x in na.items()}
        print(
            json.dumps(
                {
                    "heights_m": list(heights),
                    "recall": recall,
                    "aruco_recall": aruco_recall,
                    "detect_ms": d,
                    "aruco_ms": a,
                    "false_positives": false,
                    "negatives_per_height": args.negatives,
                    "negative_detect_ms": nan_free,
                    "negative_aruco_ms": nan_free_a,
                    "corner_error_px": {"p50": err_med, "p95": err_p95},
                    "label_errors": label_err,
                    "views_per_height": args.views,
                    "pad": pad.name,
                }
            )
        )
    return 0
