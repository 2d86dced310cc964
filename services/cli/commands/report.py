"""``helipad report FILE -o DIR``: PNG plots and an index.html of one run."""

from __future__ import annotations

import argparse
import json
import sys


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="plot a recorded run (error norm, commands, trajectory...)")
    p.add_argument("file", metavar="FILE", help="MCAP run file")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="directory to write into")
    p.add_argument("--vehicle", default=None, help="vehicle to report (default: the busiest)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from services.mcaptools.recover import NotMcapError
    from services.mcaptools.report import make_report

    try:
        report = make_report(args.file, args.output, vehicle=args.vehicle)
    except (NotMcapError, OSError) as exc:
        print(f"helipad report: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(
            json.dumps(
                {
                    "index_html": report.index_html,
                    "figures": report.figures,
                    "missing": report.missing,
                    "summary": report.summary,
                }
            )
        )
    else:
        print(f"wrote {report.index_html} ({len(report.figures)} plots)")
        for line in report.missing:
            print(f"missing: {line}")
    return 0
