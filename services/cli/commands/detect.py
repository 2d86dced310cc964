"""``helipad detect [--pad NAME|FILE] [--annotate DIR] [--json] IMAGE...``.

One line per image: JSON with ``--json`` (``image, found, center_uv, radius_px,
corners_uv, checks, ms``), else a short summary. An unreadable or non-image
file prints ``{"image": path, "error": "..."}``; the others are still
processed and the exit code is 1.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any


def register(sub: argparse._SubParsersAction) -> None:
    from helipad.pad import DEFAULT_PAD

    p = sub.add_parser("detect", help="find the helipad in image files (paper section 2)")
    p.add_argument("images", nargs="+", metavar="IMAGE", help="image files")
    p.add_argument("--pad", default=DEFAULT_PAD, help="built-in profile name or pad YAML file")
    p.add_argument("--annotate", metavar="DIR", help="write annotated copies into DIR")
    p.add_argument("--json", action="store_true", help="print one JSON object per image")
    p.set_defaults(func=run)


def annotate(image: Any, det: Any) -> Any:
    """The frame with the circle, labelled corners 0-11 and the check values drawn."""
    import cv2
    import numpy as np

    out = image.copy() if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    for cand in det.candidates:
        u, v = cand.hough_uv
        cv2.circle(out, (round(u), round(v)), max(1, round(cand.hough_radius_px)), (0, 140, 255), 1)
    if not det:
        cv2.putText(out, "no helipad", (10, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (0, 0, 255), 2)
        return out
    c = det.center_uv
    ring = det.ring
    cv2.ellipse(
        out,
        (round(c[0]), round(c[1])),
        (round(ring.inner_axes_px[0]), round(ring.inner_axes_px[1])),
        ring.angle_deg,
        0,
        360,
        (0, 255, 0),
        2,
    )
    colours = [(255, 80, 0), (0, 200, 0), (0, 0, 255)]  # outer, inner, crossbar (BGR)
    for i, (u, v) in enumerate(np.asarray(det.corners_uv)):
        cv2.circle(out, (round(u), round(v)), 3, colours[i // 4], -1)
        cv2.putText(
            out,
            str(i),
            (round(u) + 4, round(v) - 4),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.45,
            colours[i // 4],
            1,
        )
    text = "  ".join(f"{k} {v:.3f}" for k, v in det.checks.items())
    cv2.putText(out, text, (10, 25), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 255, 255), 2)
    return out


def _load_pad(spec: str) -> Any:
    from services.padfile import load_pad  # names and YAML files, errors as ValueError

    return load_pad(spec)


def run(args: argparse.Namespace) -> int:
    import cv2

    from helipad.detect import detect, detection_to_dict

    cv2.setNumThreads(1)
    try:
        pad = _load_pad(args.pad)
    except ValueError as exc:
        print(json.dumps({"error": str(exc)}) if args.json else f"error: {exc}")
        return 2
    out_dir = Path(args.annotate) if args.annotate else None
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
    status = 0
    for path in args.images:
        image: Any = cv2.imread(path, cv2.IMREAD_UNCHANGED) if Path(path).is_file() else None
        if image is not None and image.dtype != "uint8":
            image = None
        if image is not None and image.ndim == 3 and image.shape[2] == 4:
            image = cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
        if image is None:
            reason = "no such file" if not Path(path).exists() else "not a readable 8-bit image"
            print(
                json.dumps({"image": path, "error": reason})
                if args.json
                else f"{path}: error: {reason}"
            )
            status = 1
            continue
        t0 = time.perf_counter()
        try:
            det = detect(image, pad)
        except ValueError as exc:
            print(
                json.dumps({"image": path, "error": str(exc)})
                if args.json
                else f"{path}: error: {exc}"
            )
            status = 1
            continue
        ms = (time.perf_counter() - t0) * 1e3
        record = {"image": path, **detection_to_dict(det), "ms": round(ms, 3)}
        if args.json:
            print(json.dumps(record))
        elif det:
            u, v = record["center_uv"]
            print(
                f"{path}: found at ({u:.1f}, {v:.1f}) r {record['radius_px']:.1f} px, {ms:.1f} ms"
            )
        else:
            print(f"{path}: not found, {ms:.1f} ms")
        if out_dir is not None:
            cv2.imwrite(str(out_dir / (Path(path).stem + "_detect.png")), annotate(image, det))
    return status
