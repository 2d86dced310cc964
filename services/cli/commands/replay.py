"""``helipad replay FILE [--speed X | --fast] [--keys PATTERN] [--with-services] [--compare]``.

Republishes the recorded inputs of a run (``camera/image``, ``camera/info``,
``altitude``, ``state``) on their original keys with their original bytes,
paced by the recorded log times (``--speed``) or as fast as the services keep
up without dropping (``--fast``: each frame waits for its ``track``; see
``services.replay.engine``). ``--with-services`` starts a router, the tracker,
the detector and the ibvs itself; otherwise it connects with the Zenoh flags.
``--compare`` reproduces what each service consumed live (``services.replay.plan``)
and compares the fresh outputs with the recorded ones, matched by frame seq.
Without ``--with-services`` it expects a detector on vehicle ``<vehicle>.replay``.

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
    pace = p.add_mutually_exclusive_group()
    pace.add_argument("--speed", type=float, default=1.0, metavar="X",
                      help="time scale of the recorded times (default 1: real time)")
    pace.add_argument("--fast", action="store_true",
                      help="as fast as the services keep up, without dropping")
    p.add_argument("--keys", default=None, metavar="PATTERN",
                   help="restrict the inputs: comma-separated globs over key names, "
                        "e.g. 'camera/*,altitude'")  # fmt: skip
    p.add_argument("--with-services", action="store_true",
                   help="start a router, the tracker, the detector and the ibvs")
    p.add_argument("--compare", action="store_true",
                   help="compare the fresh outputs with the recorded ones")
    p.add_argument("--vehicle", default=None, help="vehicle to replay if the file holds several")
    p.add_argument("--pad", default=DEFAULT_PAD, help="pad profile of the started services")
    p.add_argument("--timeout", type=float, default=5.0, metavar="S",
                   help="longest wait for a frame's track in --fast mode (default 5)")
    p.add_argument("--log-dir", default=None, help="keep the started services' logs here")
    p.add_argument("--list", type=int, default=5, metavar="N",
                   help="differing messages listed (default 5)")
    p.add_argument("--json", action="store_true", help="last stdout line is the JSON summary")
    add_zenoh_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from services.common.zenoh_config import config_from_args
    from services.replay.engine import ReplayOptions
    from services.replay.recording import ReplayError
    from services.replay.run import ReplayRequest, replay

    try:
        options = ReplayOptions(speed=args.speed, fast=args.fast, frame_timeout_s=args.timeout)
        config = None if args.with_services else config_from_args(args)
        request = ReplayRequest(args.file, options, args.keys, args.with_services, args.compare,
                                args.vehicle, args.pad, config, args.log_dir)  # fmt: skip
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
    print(f"{summary['frames']} frames, {summary['recorded_s']} s recorded in "
          f"{summary['wall_s']} s ({summary['x_realtime']} x real time, "
          f"{summary['frames_per_s']} frames/s); timeouts {summary['timeouts']['required']} "
          f"required, {summary['timeouts']['optional']} optional")  # fmt: skip
    if summary["skipped_live"]:
        print(f"{summary['skipped_live']} frames not sent: the tracker skipped them live")
    if summary["search_skipped_live"]:
        print(f"{summary['search_skipped_live']} search frames not sent: "
              "the detector never answered them live")
    if summary["no_subscriber"]:
        print("warning: nobody subscribed to the replayed keys when sending started")
    c = summary["compare"]
    if c is None:
        return
    print(f"compare: {c['identical']} identical, {c['different']} different "
          f"(max corner difference {c['max_corner_diff_px']:.4g} px, "
          f"max velocity difference {c['max_velocity_diff']:.4g})")  # fmt: skip
    for name, k in c["per_key"].items():
        print(f"  {name:14s} recorded {k['recorded']:5d} fresh {k['fresh']:5d} "
              f"identical {k['identical']:5d} different {k['different']:4d} "
              f"missing {k['missing']:4d} extra {k['extra']:4d}")  # fmt: skip
    for line in c["first_differences"][:n_listed]:
        print(f"  {line}")
