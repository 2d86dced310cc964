"""``helipad bench render``: cost of one simulated camera frame (856x480)."""

from __future__ import annotations

import argparse
import itertools
import json
from collections.abc import Iterator


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("render", help="renderer cost per 856x480 frame, grey and colour")
    p.add_argument("--frames", type=int, default=200, help="timed frames per case")
    p.add_argument("--json", action="store_true", help="also print a last line of JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np

    from helipad.camera import BEBOP2
    from helipad.geometry import CameraPose, PadPose
    from helipad.pad import PAPER
    from helipad.render import RenderConditions, make_background, render_view
    from services.benchutil import percentiles, time_calls_ms
    from services.cli.commands.bench import machine_line

    cv2.setNumThreads(1)
    rng = np.random.default_rng(0)
    background = make_background(BEBOP2, rng, kind="paving")
    poses = [
        CameraPose(float(x), float(y), float(z), float(yaw))
        for x, y, z, yaw in rng.uniform([-0.5, -0.5, 1.0, -np.pi], [0.5, 0.5, 5.0, np.pi], (64, 4))
    ]
    cases = {
        "grey_clean": (RenderConditions.clean(), False),
        "grey_random": (RenderConditions.random(np.random.default_rng(1)), False),
        "bgr_clean": (RenderConditions.clean(), True),
    }
    print(machine_line())
    result: dict[str, object] = {"frames": args.frames}
    for name, (cond, color) in cases.items():
        pose_cycle = itertools.cycle(poses)

        def one(
            cond: RenderConditions = cond, color: bool = color, cycle: Iterator = pose_cycle
        ) -> None:
            pose = next(cycle)
            render_view(
                PAPER, BEBOP2, pose, PadPose(), rng, cond, background=background, color=color
            )

        stats = percentiles(time_calls_ms(one, args.frames))
        result[f"{name}_ms"] = stats
        print(f"{name:<12} median {stats['p50']:6.2f} ms   p95 {stats['p95']:6.2f} ms")
    if args.json:
        print(json.dumps(result))
    return 0
