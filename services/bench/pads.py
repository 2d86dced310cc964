"""``helipad bench pads``: every built-in profile in colour, and pads learnt from photos.

Three measurements on rendered colour (BGR) frames of the Bebop camera
(856x480, ``helipad.camera.BEBOP2``), each through ``helipad.detect.detect`` with its
appearance front-end:

* recall per built-in profile and height: nadir views with tilt up to 5
  degrees, any yaw, the pad anywhere with its whole ring in view, random
  light (``RenderConditions.random``), on colour paving, grass and concrete
  with clutter; a hit is a detection whose centre is within 20 % of its
  radius of the truth;
* false positives per built-in profile on pad-free cluttered colour views
  from 1 to 6 m;
* ``helipad pad learn`` on one top-down colour photo of each of four
  designs (white on orange, white on blue, black on white, the mat), then the
  learnt profile's recall on close views of that design.

Last line JSON with every figure (``--json``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from collections.abc import Iterator
from typing import Any

#: Heights of the recall table (metres).
HEIGHTS_M = (1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0, 12.0)
#: Heights of the learnt-profile check ("close range": where today's detector works).
CLOSE_HEIGHTS_M = (1.5, 2.0, 2.5, 3.0)
_MAX_TILT_DEG = 5.0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("pads", help="recall of every built-in profile in colour, and learnt pads")
    p.add_argument("--views", type=int, default=30, help="views per profile and height")
    p.add_argument("--negatives", type=int, default=300, help="pad-free views per profile")
    p.add_argument(
        "--heights",
        default=",".join(f"{h:g}" for h in HEIGHTS_M),
        help="comma-separated heights, metres",
    )
    p.add_argument("--json", action="store_true", help="also print a last line of JSON")
    p.set_defaults(func=run)


def designs() -> dict[str, Any]:
    """The four designs learnt from photos: built-in orange, print and mat, and a blue one."""
    from helipad.appearance import projection_from_colors
    from helipad.pad import MAT, ORANGE, PRINT

    blue_bgr = (190, 95, 20)
    blue = dataclasses.replace(
        ORANGE,
        name="blue",
        ground_bgr=blue_bgr,
        ground_gray=round(0.114 * 190 + 0.587 * 95 + 0.299 * 20),
        projection_bgr=projection_from_colors(ORANGE.color_bgr("h"), blue_bgr),
    )
    return {"white on orange": ORANGE, "white on blue": blue, "black on white": PRINT, "mat": MAT}


def backgrounds(seed: int = 2024) -> list[Any]:
    """Colour paving, grass and concrete with clutter, 24 m tiles."""
    import numpy as np

    from helipad.camera import BEBOP2
    from helipad.render import make_background

    rng = np.random.default_rng(seed)
    return [
        make_background(BEBOP2, rng, kind=k, size_m=24.0, px_per_m=70.0)
        for k in ("paving", "grass", "concrete")
    ]


def view(pad: Any, z_m: float, rng: Any, background: Any, *, attempts: int = 200) -> Any:
    """One colour view of ``pad`` from ``z_m`` with the whole ring in view, or None."""
    import numpy as np

    from helipad.camera import BEBOP2
    from helipad.geometry import BODY_TO_CAMERA, CameraPose, PadPose, project_pad_points
    from helipad.render import RenderConditions, render_view

    for _ in range(attempts):
        tilt = np.deg2rad(rng.uniform(0, _MAX_TILT_DEG))
        az = rng.uniform(-np.pi, np.pi)
        pose = CameraPose(
            rng.uniform(-6, 6),
            rng.uniform(-6, 6),
            z_m,
            rng.uniform(-np.pi, np.pi),
            tilt * np.cos(az),
            tilt * np.sin(az),
        )
        u, v = rng.uniform(0, BEBOP2.width_px), rng.uniform(0, BEBOP2.height_px)
        ray_c = np.array([(u - BEBOP2.cx_px) / BEBOP2.fx_px, (v - BEBOP2.cy_px) / BEBOP2.fy_px, 1])
        ray_w = pose.rotation @ BODY_TO_CAMERA @ ray_c
        p = pose.position - pose.z_m / ray_w[2] * ray_w
        pad_pose = PadPose(p[0], p[1], rng.uniform(-np.pi, np.pi))
        ring = project_pad_points(BEBOP2, pose, pad_pose, _ring_m(pad.ring_outer_radius_m))
        if not (np.all(ring >= 0) and np.all(ring <= [BEBOP2.width_px - 1, BEBOP2.height_px - 1])):
            continue  # not rendered: only views with the whole ring in view count
        r = render_view(
            pad,
            BEBOP2,
            pose,
            pad_pose,
            rng,
            RenderConditions.random(rng),
            background=background,
            color=True,
        )
        if r.fully_visible:
            return r
    return None


def negative_views(n: int, bgs: list[Any], seed: int = 77) -> Iterator[Any]:
    """The ``n`` pad-free cluttered colour views false positives are counted on, in order."""
    import numpy as np

    from helipad.camera import BEBOP2
    from helipad.geometry import CameraPose
    from helipad.render import RenderConditions, render_clutter_only

    rng = np.random.default_rng(seed)
    for i in range(n):
        z = float(rng.uniform(1.0, 6.0))
        tilt, az = np.deg2rad(rng.uniform(0, _MAX_TILT_DEG)), rng.uniform(-np.pi, np.pi)
        pose = CameraPose(
            rng.uniform(-8, 8),
            rng.uniform(-8, 8),
            z,
            rng.uniform(-np.pi, np.pi),
            tilt * np.cos(az),
            tilt * np.sin(az),
        )
        yield render_clutter_only(
            BEBOP2, pose, rng, RenderConditions.random(rng), background=bgs[i % 3], color=True
        )


def _ring_m(radius_m: float) -> Any:
    import numpy as np

    t = np.linspace(0, 2 * np.pi, 96, endpoint=False)
    return radius_m * np.column_stack([np.cos(t), np.sin(t)])


def is_hit(det: Any, truth: Any) -> bool:
    """A detection within 20 % of its radius of the true centre."""
    import numpy as np

    return bool(det) and float(np.linalg.norm(det.center_uv - truth.center_uv)) < 0.2 * float(
        det.radius_px
    )


def recall(pad: Any, z_m: float, n: int, seed: int, bgs: list[Any], detect_pad: Any = None) -> Any:
    """Hits and views of ``detect_pad`` (default ``pad``) on ``n`` views of ``pad`` at ``z_m``."""
    import numpy as np

    from helipad.detect import detect

    rng = np.random.default_rng(seed)
    hits = views = 0
    for i in range(n):
        r = view(pad, z_m, rng, bgs[i % len(bgs)])
        if r is None:
            break  # the ring does not fit in the frame from this height
        views += 1
        hits += is_hit(detect(r.image, detect_pad or pad), r)
    return hits, views


def photo(pad: Any, seed: int, kind: str = "concrete") -> Any:
    """A top-down colour photo of ``pad`` on a cluttered ground (square-pixel camera)."""
    import numpy as np

    from helipad.camera import CameraIntrinsics
    from helipad.geometry import CameraPose, PadPose
    from helipad.render import RenderConditions, make_background, render_view

    cam = CameraIntrinsics(800, 800, 1000.0, 1000.0, 399.5, 399.5)
    rng = np.random.default_rng(seed)
    clear = ((0.0, 0.0, 0.75 * pad.ground_size_m),)
    bg = make_background(cam, rng, kind=kind, size_m=4, px_per_m=150, keep_clear=clear)
    z = 2.0 * pad.ground_size_m  # the disc about half the photo across
    cond = RenderConditions(noise_sigma=2.0, jpeg_quality=85, vignetting=0.2, gradient=0.2)
    return render_view(
        pad, cam, CameraPose(0.0, 0.0, z, 0.4), PadPose(), rng, cond, background=bg, color=True
    ).image


def run(args: argparse.Namespace) -> int:
    import sys

    from helipad.detect import detect
    from helipad.pad import PROFILES
    from helipad.padlearn import learn_pad
    from services.cli.commands.bench import machine_line

    try:
        heights = [float(h) for h in args.heights.split(",") if h.strip()]
    except ValueError:
        print(
            f"helipad bench pads: --heights must be numbers, got {args.heights!r}", file=sys.stderr
        )
        return 1
    if args.views < 1 or args.negatives < 0 or not heights or min(heights) <= 0:
        print("helipad bench pads: --views >= 1, --negatives >= 0, heights > 0", file=sys.stderr)
        return 1
    print(machine_line())
    bgs = backgrounds()
    out: dict[str, Any] = {
        "heights_m": heights,
        "recall": {},
        "views": {},
        "false_positives": {},
        "negatives": args.negatives,
        "learnt": {},
    }
    print("recall (hits/views) per height, m: " + "  ".join(f"{h:g}" for h in heights))
    for name, pad in PROFILES.items():
        cells, rates, counts = [], [], []
        for k, z in enumerate(heights):
            hits, views = recall(pad, z, args.views, 1000 + k, bgs)
            cells.append(f"{hits}/{views}")
            rates.append(round(hits / views, 4) if views else None)
            counts.append(views)
        out["recall"][name], out["views"][name] = rates, counts
        print(f"{name:<7} " + "  ".join(cells), flush=True)
    for name, pad in PROFILES.items():
        false = sum(bool(detect(image, pad)) for image in negative_views(args.negatives, bgs))
        out["false_positives"][name] = false
        print(f"false positives {name:<7} {false}/{args.negatives}", flush=True)
    for k, (label, pad) in enumerate(designs().items()):
        learned = learn_pad(photo(pad, 500 + k), size_m=2 * pad.ring_outer_radius_m, name="learnt")
        if not learned or learned.pad is None:
            out["learnt"][label] = {"learnt": False, "reason": learned.reason}
            print(f"learnt {label:<15} refused: {learned.reason}")
            continue
        hits = views = 0
        for j, z in enumerate(CLOSE_HEIGHTS_M):
            h, v = recall(pad, z, args.views, 2000 + 10 * k + j, bgs, detect_pad=learned.pad)
            hits, views = hits + h, views + v
        out["learnt"][label] = {
            "learnt": True,
            "hits": hits,
            "views": views,
            "recall": round(hits / max(views, 1), 4),
        }
        print(
            f"learnt {label:<15} recall {hits}/{views} at {CLOSE_HEIGHTS_M} m "
            f"(view {learned.measured_px.get('view')})",
            flush=True,
        )
    if args.json:
        print(json.dumps(out))
    return 0
