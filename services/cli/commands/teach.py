"""``helipad teach IMAGE --pad NAME -o ref.yaml``: save the features seen at the final pose.

As in the paper (section 6): put the drone where it should be just before
landing, take a frame, and the pad's 12 labelled corners in it become the
IBVS reference ``s*``. The image is read here; the library does no I/O.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    from helipad.pad import DEFAULT_PAD

    p = sub.add_parser("teach", help="save the pad features of an image as the IBVS reference")
    p.add_argument("image", type=Path, help="a frame taken at the final pose")
    p.add_argument("--pad", default=DEFAULT_PAD, help=f"pad profile (default {DEFAULT_PAD})")
    p.add_argument("-o", "--output", type=Path, required=True, help="reference YAML to write")
    p.add_argument(
        "--altitude",
        type=float,
        default=None,
        help="altitude at the final pose in metres (default: from the pad's size)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np
    import yaml

    from helipad.camera import BEBOP2
    from helipad.detect import detect
    from helipad.pad import get_profile
    from helipad.reference import reference_from_features

    try:
        pad = get_profile(args.pad)
    except ValueError as exc:
        print(f"helipad teach: {exc}", file=sys.stderr)
        return 2
    if args.altitude is not None and not args.altitude > 0:
        print("helipad teach: --altitude must be positive", file=sys.stderr)
        return 2
    loaded = cv2.imread(str(args.image), cv2.IMREAD_COLOR)
    if loaded is None or loaded.dtype != np.uint8:
        print(f"helipad teach: cannot read image {args.image}", file=sys.stderr)
        return 2
    image = np.asarray(loaded, dtype=np.uint8)
    h, w = image.shape[:2]
    camera = BEBOP2 if (w, h) == (BEBOP2.width_px, BEBOP2.height_px) else BEBOP2.scaled(w, h)
    det = detect(image, pad)
    if not det:
        print(f"helipad teach: no pad {pad.name!r} found in {args.image}", file=sys.stderr)
        return 1
    ref = reference_from_features(camera.normalise(det.corners_uv), pad, args.altitude)
    doc = {
        "pad": pad.name,
        "image": str(args.image),
        "camera": {
            "width_px": w,
            "height_px": h,
            "fx_px": camera.fx_px,
            "fy_px": camera.fy_px,
            "cx_px": camera.cx_px,
            "cy_px": camera.cy_px,
        },
        "corners_uv": det.corners_uv.tolist(),
        "reference": ref.to_dict(),
    }
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(yaml.safe_dump(doc, sort_keys=False))
    print(
        f"{args.output}: 12 features at z {ref.z_m:.3f} m "
        f"({'given' if args.altitude is not None else 'estimated from the pad size'})"
    )
    return 0
