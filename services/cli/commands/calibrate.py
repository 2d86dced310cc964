"""``helipad calibrate SOURCE --board chessboard|charuco --cols C --rows R --square-m S
[--marker-m M --dict D] [--model pinhole|fisheye] --out camera.yaml``.

Intrinsics and distortion (``helipad.calibrate``) from a video file or a folder of images
of a calibration board, written as a camera-info YAML in the ROS ``camera_info`` layout
(``services.camerainfo``), which the bridge publishes with ``--camera-info FILE``.
Frames the board is not found in, unreadable images and frames of another size are
reported (count and names), not fatal. Exit 2, with one line on stderr, when the source
cannot be read or too few distinct views remain. The summary goes to stdout (the last
line is JSON with ``--json``).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm", ".webp")
#: Names listed per kind of skipped frame in the text summary (all of them in the JSON).
LISTED = 10


class SourceError(ValueError):
    """A calibration source that cannot be read at all."""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("calibrate", help="camera intrinsics from views of a calibration board")
    p.add_argument("source", metavar="SOURCE", help="a video file or a folder of images")
    p.add_argument("--board", choices=["chessboard", "charuco"], required=True)
    p.add_argument(
        "--cols", type=int, required=True, help="squares across the board (inner corners: cols - 1)"
    )
    p.add_argument(
        "--rows", type=int, required=True, help="squares down the board (inner corners: rows - 1)"
    )
    p.add_argument("--square-m", type=float, required=True, help="side of a square, metres")
    p.add_argument(
        "--marker-m",
        type=float,
        default=0.0,
        help="charuco: side of a marker, metres (default 0.75 of the square)",
    )
    p.add_argument(
        "--dict",
        default="DICT_5X5_100",
        dest="dictionary",
        help="charuco: ArUco dictionary (default DICT_5X5_100)",
    )
    p.add_argument(
        "--model",
        choices=["pinhole", "fisheye"],
        default="pinhole",
        help="pinhole (plumb_bob distortion, default) or fisheye (equidistant)",
    )
    p.add_argument("--out", required=True, metavar="FILE", help="camera-info YAML to write")
    p.add_argument(
        "--name", default=None, help="camera_name in the file (default: the output file's stem)"
    )
    p.add_argument("--every", type=int, default=1, help="use every N-th video frame (default 1)")
    p.add_argument(
        "--max-views",
        type=int,
        default=40,
        help="most views calibrated from, spread over the ones found (default 40)",
    )
    p.add_argument("--json", action="store_true", help="last stdout line is a JSON summary")
    p.set_defaults(func=run)


def frames(source: str, every: int = 1) -> Iterator[tuple[str, Any]]:
    """``(name, grey image or None if unreadable)`` for each frame of ``source``.

    Raises
    ------
    SourceError
        No such path, a folder without images, a file that is neither video nor image.
    """
    import cv2

    path = Path(source)
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not files:
            raise SourceError(f"no images ({', '.join(IMAGE_SUFFIXES)}) in folder {source}")
        for f in files:
            yield f.name, cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        return
    if not path.exists():
        raise SourceError(f"no such file or folder: {source}")
    if path.suffix.lower() in IMAGE_SUFFIXES:
        yield path.name, cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        return
    cap = cv2.VideoCapture(str(path))
    try:
        ok, image = cap.read() if cap.isOpened() else (False, None)
        if not ok:
            raise SourceError(f"cannot read {source} as a video")
        index = 0
        while ok:
            if image is not None:
                yield f"frame {index}", cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
            for _ in range(every - 1):  # skipped frames are not decoded in full
                index += 1
                if not cap.grab():
                    return
            ok, image = cap.read()
            index += 1
    finally:
        cap.release()


def _fail(message: str) -> int:
    print(f"helipad calibrate: error: {message}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    import cv2

    from helipad import calibrate as cal
    from services.camerainfo import write_camera_info

    cv2.setNumThreads(1)
    if args.every < 1 or args.max_views < 8:
        return _fail("--every must be >= 1 and --max-views >= 8")
    out = Path(args.out)
    if not out.parent.is_dir():
        return _fail(f"--out: no directory {out.parent}")
    try:
        board = cal.Board(
            args.board, args.cols, args.rows, args.square_m, args.marker_m, args.dictionary
        )
    except ValueError as exc:
        return _fail(f"board: {exc}")
    skipped: dict[str, list[str]] = {"not_found": [], "unreadable": [], "wrong_size": []}
    views, names, feats = [], [], []
    size: tuple[int, int] | None = None
    total = 0
    try:
        for name, image in frames(args.source, args.every):
            total += 1
            if image is None:
                skipped["unreadable"].append(name)
                continue
            h, w = image.shape[:2]
            size = size or (w, h)
            if (w, h) != size:
                skipped["wrong_size"].append(name)
                continue
            view = cal.find_board(image, board)
            try:
                feat = cal.view_features(view, w, h) if view else None
            except ValueError:  # degenerate corners: no view of the board's plane
                feat = None
            if feat is None:
                skipped["not_found"].append(name)
                continue
            views.append(view)
            names.append(name)
            feats.append(feat)
    except SourceError as exc:
        return _fail(str(exc))
    if size is None:
        return _fail(f"no readable image in {args.source}")
    keep = cal.select_views(feats, args.max_views)
    problem = cal.check_views([feats[i] for i in keep])
    if problem:
        return _fail(
            f"{problem} ({len(views)} of {total} frames show the board; "
            "move and tilt the board more between frames)"
        )
    result = cal.calibrate([views[i] for i in keep], size[0], size[1], args.model)
    if not result or result.camera is None:
        return _fail(result.reason)
    cam = result.camera
    name = args.name or out.stem
    comment = (
        f"helipad calibrate: {args.model} from {result.views_used} views of a "
        f"{board.cols}x{board.rows} {board.kind} ({board.square_m} m squares), "
        f"RMS reprojection error {result.rms_px:.4f} px"
    )
    try:
        write_camera_info(out, cam, name, comment)
    except OSError as exc:
        return _fail(f"cannot write {out}: {exc}")
    k = cam.intrinsics
    summary = {
        "out": str(out),
        "model": args.model,
        "distortion_model": cam.distortion_model,
        "width_px": k.width_px,
        "height_px": k.height_px,
        "fx_px": k.fx_px,
        "fy_px": k.fy_px,
        "cx_px": k.cx_px,
        "cy_px": k.cy_px,
        "distortion": list(cam.distortion),
        "rms_px": result.rms_px,
        "frames": total,
        "board_found": len(views),
        "views_used": result.views_used,
        "views": [names[i] for i in keep],
        **skipped,
    }
    _print(summary, args.json)
    return 0


def _print(s: dict[str, Any], as_json: bool) -> None:
    print(
        f"calibrated ({s['model']}, {s['distortion_model']}) from {s['views_used']} views "
        f"({s['board_found']} of {s['frames']} frames show the board): "
        f"RMS reprojection error {s['rms_px']:.4f} px"
    )
    print(
        f"{s['width_px']}x{s['height_px']}  fx {s['fx_px']:.3f}  fy {s['fy_px']:.3f}  "
        f"cx {s['cx_px']:.3f}  cy {s['cy_px']:.3f}  distortion "
        f"[{', '.join(f'{d:.5f}' for d in s['distortion'])}]"
    )
    for kind, label in (
        ("not_found", "board not found in"),
        ("unreadable", "unreadable:"),
        ("wrong_size", "another image size:"),
    ):
        names = s[kind]
        if names:
            more = f" ... ({len(names) - LISTED} more)" if len(names) > LISTED else ""
            print(f"{label} {len(names)} frames: {', '.join(names[:LISTED])}{more}")
    print(f"wrote {s['out']}")
    if as_json:
        print(json.dumps(s, sort_keys=True))
    sys.stdout.flush()
