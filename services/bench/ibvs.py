"""``helipad bench ibvs``: time of one servo step (and one landing-logic step).

Times ``IbvsController.step`` on 12 projected corners (the 24x4 interaction
matrix, its pseudo-inverse, the bounds and the integral term) and
``LandingController.step`` around it, over a few thousand iterations with
slightly varying features. Prints median and p95 in microseconds, the
machine named, and with ``--json`` a last line of JSON. Never asserts on speed.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

from services.benchutil import percentiles


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("ibvs", help="time of one IBVS step (24x4 law) and one landing step")
    p.add_argument("--iterations", type=int, default=5000, help="timed iterations per case")
    p.add_argument("--json", action="store_true", help="also print a last line of JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from helipad.camera import BEBOP2
    from helipad.geometry import CameraPose, PadPose, project_pad_points
    from helipad.ibvs import IbvsController
    from helipad.landing import LandingController
    from helipad.pad import PAPER
    from helipad.reference import reference_from_pose
    from services.cli.commands.bench import machine_line

    if args.iterations < 1:
        raise SystemExit("helipad bench ibvs: --iterations must be >= 1")
    ref = reference_from_pose(PAPER, BEBOP2, 1.0)
    uv = project_pad_points(BEBOP2, CameraPose(0.2, -0.1, 2.0, 0.4), PadPose(), PAPER.corners_m())
    rng = np.random.default_rng(0)
    views = [BEBOP2.normalise(uv + rng.normal(0, 0.5, uv.shape)) for _ in range(64)]
    servo = IbvsController()
    landing = LandingController(ref)
    landing.on_altitude(0, 2.0)
    results: dict[str, Any] = {"machine": machine_line(), "iterations": args.iterations}
    print(machine_line())
    cases = {
        "ibvs_step": lambda i, s: servo.step(views[i % 64], 2.0, ref.xy, ref.z_m, s),
        "landing_step": lambda i, s: landing.step(s, views[i % 64]),
    }
    for name, fn in cases.items():
        for i in range(200):
            fn(i, i * 33_000_000)
        samples = []
        clock = time.perf_counter_ns
        for i in range(args.iterations):
            stamp = (200 + i) * 33_000_000
            if name == "landing_step":
                landing.on_altitude(stamp, 2.0)
            t0 = clock()
            fn(i, stamp)
            samples.append((clock() - t0) / 1e3)
        p50, p95 = percentiles(samples).values()
        stats = {"median_us": p50, "p95_us": p95}
        results[name] = stats
        print(f"{name:<14} median {stats['median_us']:8.1f} us   p95 {stats['p95_us']:8.1f} us")
    if args.json:
        print(json.dumps(results))
    return 0
