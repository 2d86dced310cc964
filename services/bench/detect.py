"""``helipad bench detect``: full-frame detection vs OpenCV ArUco on the same 856x480 frames."""

from __future__ import annotations

import argparse
import json
from typing import Any


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("detect", help="helipad detection vs ArUco DICT_4X4_50, 856x480 frames")
    p.add_argument("--frames", type=int, default=100, help="rendered frames")
    p.add_argument("--json", action="store_true", help="also print a last line of JSON")
    p.set_defaults(func=run)


def _frames(n: int) -> tuple[list[Any], list[Any]]:
    """Rendered paper-pad views and the same views with an ArUco marker of the pad's size."""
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
    pads, arucos = [], []
    for _ in range(n):
        z = float(rng.uniform(1.0, 5.0))
        pose = CameraPose(float(rng.uniform(-5, 5)), float(rng.uniform(-5, 5)), z,
                          float(rng.uniform(-np.pi, np.pi)))  # fmt: skip
        pad_pose = PadPose(pose.x_m, pose.y_m, float(rng.uniform(-np.pi, np.pi)))
        r = render_view(PAPER, BEBOP2, pose, pad_pose, rng, RenderConditions.random(rng),
                        background=background)  # fmt: skip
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
    return pads, arucos


def run(args: argparse.Namespace) -> int:
    import itertools

    import cv2

    from helipad.detect import detect
    from helipad.pad import PAPER
    from services.benchutil import percentiles, time_calls_ms
    from services.cli.commands.bench import machine_line

    if args.frames < 1:
        print("error: --frames must be >= 1")
        return 2
    cv2.setNumThreads(1)
    pads, arucos = _frames(args.frames)
    detector = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), cv2.aruco.DetectorParameters()
    )
    found = sum(bool(detect(im, PAPER)) for im in pads)
    marker_found = sum(detector.detectMarkers(im)[1] is not None for im in arucos)
    pad_cycle, aruco_cycle = itertools.cycle(pads), itertools.cycle(arucos)
    det_ms = percentiles(time_calls_ms(lambda: detect(next(pad_cycle), PAPER), args.frames, 5))
    aru_ms = percentiles(time_calls_ms(lambda: detector.detectMarkers(next(aruco_cycle)),
                                       args.frames, 5))  # fmt: skip
    print(machine_line())
    print(f"frames {args.frames} (856x480, single thread)")
    print(f"helipad detect  median {det_ms['p50']:6.2f} ms   p95 {det_ms['p95']:6.2f} ms   "
          f"found {found}/{args.frames}")  # fmt: skip
    print(f"aruco 4x4_50    median {aru_ms['p50']:6.2f} ms   p95 {aru_ms['p95']:6.2f} ms   "
          f"found {marker_found}/{args.frames}")  # fmt: skip
    if args.json:
        print(json.dumps({"frames": args.frames, "detect_ms": det_ms, "aruco_ms": aru_ms}))
    return 0
