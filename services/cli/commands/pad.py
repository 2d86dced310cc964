"""``helipad pad``: show a pad profile, or learn one from a top-down photo."""

from __future__ import annotations

import argparse
import json
import sys


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("pad", help="show a pad profile or learn one from a photo")
    psub = p.add_subparsers(dest="pad_command", metavar="ACTION", required=True)

    show = psub.add_parser("show", help="print a built-in profile or a pad file")
    show.add_argument("pad", metavar="NAME|FILE", help="built-in profile name or YAML pad file")
    show.add_argument("--json", action="store_true", help="print one JSON object")
    show.set_defaults(func=run_show)

    learn = psub.add_parser("learn", help="derive a pad file from one top-down photo")
    learn.add_argument(
        "image", metavar="IMAGE", help="top-down photo (colour or grey), the whole ring in view"
    )
    learn.add_argument("-o", "--output", required=True, help="YAML pad file to write")
    learn.add_argument(
        "--size-m",
        type=float,
        required=True,
        help="one known length in metres: the ring's outer diameter (see --size-of)",
    )
    learn.add_argument(
        "--size-of",
        choices=("ring", "square", "disc"),
        default="ring",
        help="what --size-m measures: the ring's outer diameter, or the side (square) or "
        "diameter (round) of the disc the H and ring are painted on",
    )
    learn.add_argument("--name", default=None, help="profile name (default: the output's stem)")
    learn.add_argument("--json", action="store_true", help="print the result as JSON")
    learn.set_defaults(func=run_learn)


def _describe(pad: object) -> dict:
    from helipad.pad import PadSpec

    assert isinstance(pad, PadSpec)
    return {
        **pad.to_dict(),
        "area_ratio": round(pad.area_ratio, 4),
        "marking": pad.marking,
        "stroke_weight": pad.stroke_weight,
        "corners_m": [[round(float(v), 5) for v in c] for c in pad.corners_m()],
    }


def run_show(args: argparse.Namespace) -> int:
    from services.padfile import PadFileError, load_pad

    try:
        pad = load_pad(args.pad)
    except PadFileError as exc:
        print(f"helipad pad show: {exc}", file=sys.stderr)
        return 1
    info = _describe(pad)
    if args.json:
        print(json.dumps(info))
    else:
        for key, value in info.items():
            print(f"{key}: {value}")
    return 0


def run_learn(args: argparse.Namespace) -> int:
    from pathlib import Path

    import cv2
    import numpy as np

    from helipad.padlearn import learn_pad
    from services.padfile import PadFileError, save_pad

    raw = cv2.imread(args.image, cv2.IMREAD_COLOR)
    if raw is None:
        print(f"helipad pad learn: cannot read image {args.image}", file=sys.stderr)
        return 1
    image = np.asarray(raw, dtype=np.uint8)
    name = args.name or Path(args.output).stem
    try:
        learned = learn_pad(image, size_m=args.size_m, size_of=args.size_of, name=name)
    except ValueError as exc:
        print(f"helipad pad learn: {exc}", file=sys.stderr)
        return 1
    if not learned or learned.pad is None:
        print(
            f"helipad pad learn: no pad learnt from {args.image}: {learned.reason}", file=sys.stderr
        )
        return 1
    try:
        save_pad(learned.pad, args.output)
    except PadFileError as exc:
        print(f"helipad pad learn: {exc}", file=sys.stderr)
        return 1
    if args.json:
        result = {"output": args.output, "pad": _describe(learned.pad)}
        print(json.dumps(result | {"measured_px": learned.measured_px}))
    else:
        print(f"wrote {args.output}")
        for key, value in _describe(learned.pad).items():
            print(f"{key}: {value}")
    return 0
