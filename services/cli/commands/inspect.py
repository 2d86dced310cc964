"""``helipad inspect FILE [--json]``: channels, counts, rates, gaps and decode errors."""

from __future__ import annotations

import argparse
import json
import sys


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("inspect", help="summarise an MCAP run file")
    p.add_argument("file", metavar="FILE", help="MCAP file (finished or not)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from services.mcaptools.inspect import format_text, inspect_file
    from services.mcaptools.recover import NotMcapError

    try:
        result = inspect_file(args.file)
    except (NotMcapError, OSError) as exc:
        print(f"helipad inspect: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result.to_dict()))
    else:
        print(format_text(result))
    # An unfinished file is summarised, but the exit status says it is not whole.
    return 0 if result.complete else 1
