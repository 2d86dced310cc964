"""``helipad bench replay [FILE] [--in-process] [--json]``: how fast a replay goes.

Replays a run file (default: a synthetic landing of ``--seconds`` written to a
temporary file, ``services.mcaptools.synthetic``) through freshly started
services (``--processes``: router, tracker, detector, ibvs) with flow
control, ``--repeat`` times, and prints frames per second and the multiple
of real time, median and p95 over the repeats, plus the flow-control timeouts.
With ``--compare`` the compare-mode plan is timed (detector lane included). With
``--in-process`` the default ``helipad replay`` is timed instead: each service's class
fed in this process, no bus.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile

from services.benchutil import percentiles
from services.cli.commands.bench import machine_line


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("replay", help="replay speed with --fast (frames/s, x real time)")
    p.add_argument("file", nargs="?", default=None, help="run file (default: synthetic run)")
    p.add_argument("--seconds", type=float, default=6.0, help="length of the synthetic run")
    p.add_argument("--repeat", type=int, default=3, help="replays timed (default 3)")
    p.add_argument("--compare", action="store_true", help="time the compare-mode replay")
    p.add_argument(
        "--in-process",
        action="store_true",
        help="time the in-process replay instead (no bus, lock-step)",
    )
    p.add_argument("--json", action="store_true", help="end with one JSON line")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from services.mcaptools.synthetic import SyntheticRun, synthetic_run
    from services.mcaptools.writer import RunWriter
    from services.replay.engine import ReplayOptions
    from services.replay.run import ReplayRequest, replay

    if args.repeat < 1 or args.seconds <= 0:
        raise SystemExit("helipad bench replay: --repeat and --seconds must be positive")
    with tempfile.TemporaryDirectory(prefix="helipad-bench-replay-") as tmp:
        path = args.file
        if path is None:
            path = os.path.join(tmp, "synthetic.mcap")
            with RunWriter(path) as writer:
                for key, payload, log_ns in synthetic_run(SyntheticRun(duration_s=args.seconds)):
                    writer.write(key, payload, log_ns)
        if args.in_process:
            request = ReplayRequest(path, compare=args.compare)
        else:
            request = ReplayRequest(
                path, ReplayOptions(fast=True), mode="processes", compare=args.compare
            )
        runs = [replay(request) for _ in range(args.repeat)]
    fps = percentiles([r["frames_per_s"] for r in runs])
    xrt = percentiles([r["x_realtime"] for r in runs])
    result = {
        "machine": machine_line(),
        "file": args.file or f"synthetic {args.seconds} s",
        "compare": args.compare,
        "mode": runs[0]["mode"],
        "frames": runs[0]["frames"],
        "recorded_s": runs[0]["recorded_s"],
        "frames_per_s": fps,
        "x_realtime": xrt,
        "timeouts_required": sum(r["timeouts"]["required"] for r in runs),
        "timeouts_optional": sum(r["timeouts"]["optional"] for r in runs),
    }
    print(result["machine"])
    how = "in one process" if args.in_process else "--processes --fast"
    print(
        f"replay {how} of {result['file']}: {result['frames']} frames "
        f"({result['recorded_s']} s recorded), {args.repeat} replays"
    )
    print(f"frames/s  median {fps['p50']:.1f}  p95 {fps['p95']:.1f}")
    print(f"x real time  median {xrt['p50']:.2f}  p95 {xrt['p95']:.2f}")
    print(
        f"flow-control timeouts: {result['timeouts_required']} required, "
        f"{result['timeouts_optional']} optional"
    )
    if args.json:
        print(json.dumps(result))
    return 0
