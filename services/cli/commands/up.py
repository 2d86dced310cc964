"""``helipad up``: one landing end to end, every service its own process.

Starts a router and every service on loopback (free ports, scouting off), or with
``--split`` an air and a ground router joined over loopback; waits for every liveliness
token and for the bridge's first ``state``; sends ``cmd/takeoff``; the ibvs service's
landing logic then drives the drone down. When it has landed (or ``--timeout`` passed)
everything is stopped and a summary printed; with ``--json`` the last stdout line is::

    {"landed", "pos_err_m", "yaw_err_deg", "time_s", "frames",
     "latency_ms": {"p50", "p95", "p99"}, "dropped", "record"}

``latency_ms`` is frame capture -> velocity command received by the bridge (the
bridge's own measurement, from its stats file); ``dropped`` counts frames the tracker
never processed (gaps in the seqs of its ``track`` messages); ``pos_err_m`` and
``yaw_err_deg`` come from ``sim/truth`` at touchdown (null with the bebop backend).
Exit code 0 only when the drone landed. Ctrl-C or SIGTERM lands the drone (sim) or
hovers it (bebop), then stops everything.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path
from typing import Any


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("up", help="run a landing end to end (router + every service)")
    p.add_argument("--backend", choices=["sim", "bebop"], default="sim")
    p.add_argument("--scenario", default="static", help="sim scenario (default static)")
    p.add_argument("--seed", type=int, default=0, help="sim trial seed (default 0)")
    p.add_argument("--pad", default="paper", help="pad profile name or YAML file")
    p.add_argument("--vehicle", default="bebop1", help="vehicle name: helipad/<vehicle>/...")
    p.add_argument("--record", default=None, metavar="PATH", help="record the run to MCAP")
    p.add_argument("--timeout", type=float, default=90.0, help="give up after S seconds")
    p.add_argument("--split", action="store_true",
                   help="air and ground routers joined over loopback (config/*-router.json5)")
    p.add_argument("--log-dir", default=None, help="keep every process's log here")
    p.add_argument("--json", action="store_true", help="last stdout line is the JSON summary")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from services.launch import RunOptions, fly

    if args.timeout <= 0:
        print("helipad up: error: --timeout must be positive", file=sys.stderr)
        return 2
    record = None
    if args.record:
        record = str(Path(args.record).resolve())
        if not Path(record).parent.is_dir():
            print(f"helipad up: error: --record: no directory {Path(record).parent}",
                  file=sys.stderr)  # fmt: skip
            return 2
    with tempfile.TemporaryDirectory(prefix="helipad-up-") as tmp:
        log_dir = Path(args.log_dir) if args.log_dir else Path(tmp)
        opts = RunOptions(vehicle=args.vehicle, backend=args.backend, scenario=args.scenario,
                          seed=args.seed, pad=args.pad, record=record,
                          stats_file=str(Path(tmp) / "bridge-stats.json"))  # fmt: skip
        try:
            summary = fly(opts, log_dir, timeout_s=args.timeout, split_run=args.split)
        except (RuntimeError, ValueError) as exc:
            print(f"helipad up: {exc}", file=sys.stderr)
            return 1
    _print(summary, args.json)
    if summary.get("interrupted"):
        return 130
    return 0 if summary["landed"] else 1


def _print(summary: dict[str, Any], as_json: bool) -> None:
    lat = summary["latency_ms"]
    print(f"landed: {summary['landed']}  time {summary['time_s']} s  "
          f"position error {summary['pos_err_m']} m  yaw error {summary['yaw_err_deg']} deg")
    print(f"frames {summary['frames']}  dropped by the tracker {summary['dropped']}  "
          f"latency frame->command p50 {lat['p50']} p95 {lat['p95']} p99 {lat['p99']} ms")
    if summary.get("record"):
        print(f"recorded to {summary['record']}")
    if as_json:
        print(json.dumps(summary, sort_keys=True))
    sys.stdout.flush()
