"""``helipad replay FILE [--compare] [--processes | --bus] [--speed X | --fast] [--keys PATTERN]``.

By default in one process: each service's class (tracker, detector, ibvs) is fed its
recorded inputs in the order it consumed them live, lock-step, through the same
handlers the live process runs (``services.replay.inprocess``). ``--processes``
starts a router and the services as processes and publishes the recorded inputs to
them over Zenoh with their original bytes, paced by the recorded log times
(``--speed``) or as fast as they keep up without dropping (``--fast``); ``--bus``
publishes them to whatever the Zenoh flags connect to (a detector on vehicle
``<vehicle>.replay`` answers the search frames with ``--compare``). ``--compare``
compares the fresh outputs with the recorded ones, matched by frame seq.

Exit status: 0 done (with ``--compare``: every output identical), 1 outputs
differ or a service did not answer, 2 the file cannot be replayed or bad flags.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any


def register(sub: argparse._SubParsersAction) -> None:
    from helipad.pad import DEFAULT_PAD
    from services.common.zenoh_config import add_zenoh_args

    p = sub.add_parser("replay", help="replay a recorded run through the services")
    p.add_argument("file", metavar="FILE", help="MCAP run file (helipad up --record)")
    where = p.add_mutually_exclusive_group()
    where.add_argument(
        "--processes",
        action="store_true",
        help="start a router and the services, replay through them over Zenoh",
    )
    where.add_argument(
        "--bus",
        action="store_true",
        help="publish the inputs over Zenoh (the Zenoh flags say where)",
    )
    pace = p.add_mutually_exclusive_group()
    pace.add_argument(
        "--speed",
        type=float,
        default=None,
        metavar="X",
        help="over a bus: time scale of the recorded times (default 1: real time)",
    )
    pace.add_argument(
        "--fast",
        action="store_true",
        help="over a bus: as fast as the services keep up, without dropping",
    )
    p.add_argument(
        "--keys",
        default=None,
        metavar="PATTERN",
        help="over a bus: restrict the inputs, comma-separated globs over key "
        "names, e.g. 'camera/*,altitude'",
    )
    p.add_argument(
        "--compare", action="store_true", help="compare the fresh outputs with the recorded ones"
    )
    p.add_argument("--vehicle", default=None, help="vehicle to replay if the file holds several")
    p.add_argument("--pad", default=DEFAULT_PAD, help="pad profile of the started services")
    p.add_argument(
        "--timeout",
        type=float,
        default=None,
        metavar="S",
        help="over a bus: longest wait for a frame's track with --fast (default 5)",
    )
    p.add_argument("--log-dir", default=None, help="keep the started services' logs here")
    p.add_argument(
        "--list", type=int, default=5, metavar="N", help="differing messages listed (default 5)"
    )
    p.add_argument("--json", action="store_true", help="last stdout line is the JSON summary")
    add_zenoh_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from services.common.zenoh_config import config_from_args
    from services.replay.recording import ReplayError
    from services.replay.run import ReplayRequest, replay

    mode = "processes" if args.processes else "bus" if args.bus else "in-process"
    try:
        options = None
        if mode != "in-process":
            from services.replay.engine import ReplayOptions

            options = ReplayOptions(
                speed=1.0 if args.speed is None else args.speed,
                fast=args.fast,
                frame_timeout_s=args.timeout or 5.0,
            )
        elif args.speed is not None or args.fast or args.timeout is not None:
            raise ValueError(
                "--speed, --fast and --timeout pace a replay over a bus: add --processes or --bus"
            )
        config = config_from_args(args) if mode == "bus" else None
        request = ReplayRequest(
            args.file,
            options,
            args.keys,
            mode,
            args.compare,
            args.vehicle,
            args.pad,
            config,
            args.log_dir,
        )
        summary = replay(request)
    except ReplayError as exc:
        print(f"helipad replay: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"helipad replay: error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        print(f"helipad replay: {exc}", file=sys.stderr)
        return 1
    _print(summary, args.list)
    if args.json:
        print(json.dumps(summary, sort_keys=True))
    sys.stdout.flush()
    failed = summary["timeouts"]["required"] > 0
    if summary["compare"] is not None:
        failed = failed or not summary["compare"]["all_identical"]
    return 1 if failed else 0


def _print(summary: dict[str, Any], n_listed: int) -> None:
    sent = ", ".join(f"{k} {v}" for k, v in summary["sent"].items())
    print(f"replayed {summary['file']} ({summary['vehicle']}, {summary['mode']}): {sent}")
    timeouts = summary["timeouts"]
    print(
        f"{summary['frames']} frames, {summary['recorded_s']} s recorded in "
        f"{summary['wall_s']} s ({summary['x_realtime']} x real time, "
        f"{summary['frames_per_s']} frames/s)"
        + (
            ""
            if summary["mode"] == "in-process"
            else f"; timeouts {timeouts['required']} required, {timeouts['optional']} optional"
        )
    )
    if summary["library_errors"]:
        print(f"warning: {summary['library_errors']} library errors in the services' handlers")
    if summary["skipped_live"]:
        print(f"{summary['skipped_live']} frames not fed: the tracker skipped them live")
    if summary["search_skipped_live"]:
        print(
            f"{summary['search_skipped_live']} search frames not fed: "
            "the detector never answered them live"
        )
    if summary["no_subscriber"]:
        print("warning: nobody subscribed to the replayed keys when sending started")
    v = summary.get("video")
    if v is not None:
        lost = v["bad_messages"] + v["units_lost"] + v["skipped_to_idr"] + v["decode_errors"]
        print(
            f"camera from H.264 ({', '.join(v['sources'])}): {v['units']} units -> "
            f"{v['frames']} frames, {'exact' if v['exact'] else 'NOT the live frames'}"
            + (
                f"; {v['bad_messages']} unreadable, {v['units_lost']} lost, "
                f"{v['skipped_to_idr']} skipped to an IDR, {v['decode_errors']} decode errors"
                if lost
                else ""
            )
        )
    c = summary["compare"]
    if c is None:
        return
    print(
        f"compare: {c['identical']} identical, {c['different']} different "
        f"(max corner difference {c['max_corner_diff_px']:.4g} px, "
        f"max velocity difference {c['max_velocity_diff']:.4g})"
    )
    for name, k in c["per_key"].items():
        print(
            f"  {name:14s} recorded {k['recorded']:5d} fresh {k['fresh']:5d} "
            f"identical {k['identical']:5d} different {k['different']:4d} "
            f"missing {k['missing']:4d} extra {k['extra']:4d}"
            + (
                f" (+{k['cut_at_end']} of the last step, cut by the run's stop)"
                if k.get("cut_at_end")
                else ""
            )
        )
    for line in c["first_differences"][:n_listed]:
        print(f"  {line}")
