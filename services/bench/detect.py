"""``helipad bench detect``: full-frame detection vs OpenCV ArUco on the same 856x480 frames.

Both detectors run single-threaded (``cv2.setNumThreads(1)``), interleaved frame
by frame so a loaded machine slows both alike. Each call is timed twice: wall
time (what a user waits) and the calling thread's CPU time (what the call
costs, robust to other processes competing for the cores). The load average
is printed with the figures.
"""

from __future__ import annotations

import argparse
import json
import os
from typing import Any


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("detect", help="helipad detection vs ArUco DICT_4X4_50, 856x480 frames")
    p.add_argument("--frames", type=int, default=100, help="rendered frames")
    p.add_argument("--json", action="store_true", help="also print a last line of JSON")
    p.set_defaults(func=run)


def _frames(n: int) -> tuple[list[Any], list[Any], list[float]]:
    """Rendered paper-pad views, the same views with an ArUco marker of the pad's size, and
    the altitude hint of each (the ring's expected outer radius, pixels)."""
    import cv2
    import numpy as np

    from helipad.camera import BEBOP2
    from helipad.geometry import CameraPose, PadPose
    from helipad.pad import PAPER
    from helipad.render import RenderConditions, make_background, render_view

    rng = np.random.default_rng(0)
    background = make_background(BEBOP2, rng, kind="paving", size_m=24.0, px_per_m=70.0)
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    marker = cv2.aruco.generateImageMarker(dictionary, 7, 240, borderBits=1)
    pads, arucos, hints = [], [], []
    for _ in range(n):
        z = float(rng.uniform(1.0, 5.0))
        pose = CameraPose(
            float(rng.uniform(-5, 5)),
            float(rng.uniform(-5, 5)),
            z,
            float(rng.uniform(-np.pi, np.pi)),
        )
        pad_pose = PadPose(pose.x_m, pose.y_m, float(rng.uniform(-np.pi, np.pi)))
        r = render_view(
            PAPER, BEBOP2, pose, pad_pose, rng, RenderConditions.random(rng), background=background
        )
        pads.append(r.image)
        # Same frame, a marker as wide as the ring's outer diameter over the pad.
        side = 2 * PAPER.ring_outer_radius_m * BEBOP2.fx_px / z
        src = np.array([[0, 0], [239, 0], [239, 239], [0, 239]], np.float32)
        a = pad_pose.yaw_rad - pose.yaw_rad
        rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        dst = (np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * side / 2) @ rot.T + r.center_uv
        H = cv2.getPerspectiveTransform(src, dst.astype(np.float32))
        img = r.image.copy()
        warped = cv2.warpPerspective(marker, H, (img.shape[1], img.shape[0]))
        mask = cv2.warpPerspective(np.full_like(marker, 255), H, (img.shape[1], img.shape[0]))
        img[mask > 127] = warped[mask > 127]
        arucos.append(img)
        hints.append(PAPER.ring_outer_radius_m * BEBOP2.fx_px / z)
    return pads, arucos, hints


def run(args: argparse.Namespace) -> int:
    import cv2

    from helipad.detect import detect
    from helipad.pad import PAPER
    from services.benchutil import percentiles, timed_ms
    from services.cli.commands.bench import machine_line

    if args.frames < 1:
        print("error: --frames must be >= 1")
        return 2
    cv2.setNumThreads(1)
    pads, arucos, hints = _frames(args.frames)
    detector = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), cv2.aruco.DetectorParameters()
    )
    for im, am in zip(pads[:5], arucos[:5], strict=False):  # warm-up
        detect(im, PAPER)
        detector.detectMarkers(am)
    load_before = os.getloadavg()
    det_wall, det_cpu, aru_wall, aru_cpu, hint_wall, hint_cpu = [], [], [], [], [], []
    found = marker_found = hint_found = 0
    for im, am, hint in zip(pads, arucos, hints, strict=True):  # interleaved: load hits all alike
        det, wall, cpu = timed_ms(lambda x: detect(x, PAPER), im)
        found += bool(det)
        det_wall.append(wall)
        det_cpu.append(cpu)
        det, wall, cpu = timed_ms(lambda x, h=hint: detect(x, PAPER, radius_hint_px=h), im)
        hint_found += bool(det)
        hint_wall.append(wall)
        hint_cpu.append(cpu)
        res, wall, cpu = timed_ms(detector.detectMarkers, am)
        marker_found += res[1] is not None
        aru_wall.append(wall)
        aru_cpu.append(cpu)
    load = os.getloadavg()
    stats = {
        name: percentiles(v)
        for name, v in (
            ("detect_ms", det_wall),
            ("aruco_ms", aru_wall),
            ("detect_cpu_ms", det_cpu),
            ("aruco_cpu_ms", aru_cpu),
            ("hint_ms", hint_wall),
            ("hint_cpu_ms", hint_cpu),
        )
    }
    print(machine_line())
    after = " ".join(f"{x:.2f}" for x in load)
    print(
        f"frames {args.frames} (856x480, single thread), "
        f"load average {load_before[0]:.2f} before, {after} after"
    )
    for label, key, n_found in (
        ("helipad detect", "detect", found),
        ("  with a hint ", "hint", hint_found),
        ("aruco 4x4_50  ", "aruco", marker_found),
    ):
        w, c = stats[f"{key}_ms"], stats[f"{key}_cpu_ms"]
        print(
            f"{label}  wall median {w['p50']:6.2f} ms  p95 {w['p95']:6.2f} ms   "
            f"cpu median {c['p50']:6.2f} ms  p95 {c['p95']:6.2f} ms   "
            f"found {n_found}/{args.frames}"
        )
    # Ratios of medians to ArUco's on the same frames (CPU time: robust to other load).
    ratio = stats["detect_cpu_ms"]["p50"] / stats["aruco_cpu_ms"]["p50"]
    ratio_hint = stats["hint_cpu_ms"]["p50"] / stats["aruco_cpu_ms"]["p50"]
    ratio_wall = stats["detect_ms"]["p50"] / stats["aruco_ms"]["p50"]
    ratio_hint_wall = stats["hint_ms"]["p50"] / stats["aruco_ms"]["p50"]
    print(
        f"ratio to aruco (cpu medians): no hint {ratio:.2f}x, altitude hint {ratio_hint:.2f}x; "
        f"(wall medians: {ratio_wall:.2f}x, {ratio_hint_wall:.2f}x)"
    )
    if args.json:
        print(
            json.dumps(
                {
                    "frames": args.frames,
                    **stats,
                    "found": found,
                    "hint_found": hint_found,
                    "ratio": round(ratio, 3),
                    "ratio_hint": round(ratio_hint, 3),
                    "aruco_found": marker_found,
                    "loadavg": [round(x, 2) for x in load],
                }
            )
        )
    return 0
