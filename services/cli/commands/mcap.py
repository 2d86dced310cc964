"""``helipad mcap recover IN OUT``: rebuild a valid MCAP file from an unfinished one."""

from __future__ import annotations

import argparse
import json
import sys


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("mcap", help="MCAP file tools (recover)")
    msub = p.add_subparsers(dest="mcap_command", metavar="ACTION", required=True)
    r = msub.add_parser(
        "recover",
        help="copy every whole chunk of an unfinished recording into a new, valid file",
    )
    r.add_argument("input", metavar="IN", help="the unfinished (e.g. SIGKILLed) MCAP file")
    r.add_argument("output", metavar="OUT", help="the MCAP file to write")
    r.add_argument("--compression", choices=["zstd", "lz4", "none"], default="zstd")
    r.add_argument("--json", action="store_true", help="print the result as JSON")
    r.set_defaults(func=run_recover)


def run_recover(args: argparse.Namespace) -> int:
    from services.mcaptools.recover import NotMcapError, recover

    try:
        result = recover(args.input, args.output, compression=args.compression)
    except (NotMcapError, ValueError, OSError) as exc:
        print(f"helipad mcap recover: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result.__dict__))
    else:
        state = "was complete" if result.input_complete else f"was unfinished ({result.problem})"
        print(f"{args.input} {state}")
        print(
            f"wrote {args.output}: {result.messages} messages from {result.chunks_kept} chunks, "
            f"{result.chunks_dropped} unreadable chunks dropped"
        )
    return 0
