"""``helipad bench calibrate``: calibration accuracy and cost on rendered 856x480 boards.

For each case (chessboard through a pinhole camera with plumb_bob distortion, ChArUco
through the same, chessboard through a fisheye), renders ``--views`` board views through
a camera of known intrinsics (``helipad.sim.boards``), calibrates, and prints the
recovered fx, fy, cx, cy with their errors (%) and the RMS reprojection error. Then the
costs: board detection per frame beside ArUco ``detectMarkers`` on the same frames (the
reference), and the bridge's rectification (one ``cv2.remap``) per grey and BGR frame.
"""

from __future__ import annotations

import argparse
import itertools
import json


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("calibrate", help="calibration accuracy on rendered boards; its costs")
    p.add_argument("--views", type=int, default=20, help="rendered views per case (default 20)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="also print a last line of JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np

    from helipad.calibrate import Board, Rectifier, calibrate, find_board
    from helipad.camera import CameraIntrinsics, CameraModel
    from helipad.sim.boards import BoardRenderer, random_poses
    from services.benchutil import percentiles, time_calls_ms
    from services.cli.commands.bench import machine_line

    cv2.setNumThreads(1)
    pinhole = CameraModel(
        CameraIntrinsics(856, 480, 537.29, 527.0, 431.8, 236.4),
        "plumb_bob",
        (-0.12, 0.04, 0.001, -0.0008, 0.0),
    )
    fisheye = CameraModel(
        CameraIntrinsics(856, 480, 310.0, 308.0, 430.2, 241.7),
        "equidistant",
        (0.04, -0.012, 0.006, -0.0015),
    )
    chess = Board("chessboard", 9, 7, 0.025)
    charuco = Board("charuco", 9, 7, 0.03, 0.022, "DICT_5X5_100")
    cases = {
        "chessboard_pinhole": (chess, pinhole, "pinhole"),
        "charuco_pinhole": (charuco, pinhole, "pinhole"),
        "chessboard_fisheye": (chess, fisheye, "fisheye"),
    }
    print(machine_line())
    result: dict[str, object] = {"views": args.views}
    frames = []
    for name, (board, camera, model) in cases.items():
        rng = np.random.default_rng(args.seed)
        renderer = BoardRenderer(board, camera)
        images = [renderer.render(p, rng) for p in random_poses(board, camera, args.views, rng)]
        frames += images
        views = [find_board(im, board) for im in images]
        cal = calibrate(views, 856, 480, model)
        if not cal or cal.camera is None:
            print(f"{name:<19} no calibration: {cal.reason}")
            result[name] = {"error": cal.reason}
            continue
        found, truth = cal.camera.intrinsics, camera.intrinsics
        errors = {
            f: 100 * (getattr(found, f) / getattr(truth, f) - 1)
            for f in ("fx_px", "fy_px", "cx_px", "cy_px")
        }
        result[name] = {
            "views_used": cal.views_used,
            "rms_px": cal.rms_px,
            **{f: getattr(found, f) for f in errors},
            **{f"{f}_err_pct": e for f, e in errors.items()},
        }
        text = "  ".join(
            f"{f[:2]} {getattr(found, f):.3f} ({getattr(truth, f):.2f}, {e:+.3f} %)"
            for f, e in errors.items()
        )
        print(f"{name:<19} {cal.views_used} views  RMS {cal.rms_px:.4f} px  {text}")
    aruco = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_5X5_100))
    costs = {
        "find_chessboard": lambda im: find_board(im, chess),
        "find_charuco": lambda im: find_board(im, charuco),
        "aruco_detectMarkers (reference)": lambda im: aruco.detectMarkers(im),
    }

    def per_frame(fn, images=frames):
        cycle = itertools.cycle(images)
        return percentiles(time_calls_ms(lambda: fn(next(cycle)), len(images)))

    costs_frames = {k: per_frame(f) for k, f in costs.items()}
    rectify = Rectifier(pinhole)
    rect_grey = per_frame(rectify, frames[:100])
    rect_bgr = per_frame(rectify, [cv2.cvtColor(f, cv2.COLOR_GRAY2BGR) for f in frames[:100]])
    ref = costs_frames["aruco_detectMarkers (reference)"]["p50"]
    for k, s in [
        *costs_frames.items(),
        ("rectify_grey_856x480", rect_grey),
        ("rectify_bgr_856x480", rect_bgr),
    ]:
        ratio = s["p50"] / ref if ref else float("nan")
        print(
            f"{k:<33} median {s['p50']:7.2f} ms  p95 {s['p95']:7.2f} ms  "
            f"({ratio:.2f}x detectMarkers)"
        )
        result[f"{k.split(' ')[0]}_ms"] = s
    if args.json:
        print(json.dumps(result))
    return 0
