"""``helipad bench e2e``: frame -> command latency, tracker drops and CPU, across processes.

Runs the whole system twice, each for ``--seconds`` of flight after take-off: on one
router, then split across an air and a ground router on loopback. Latency is the
bridge's own measurement (frame capture stamp -> velocity command received by the
bridge, one clock); drops are frames the tracker never processed (gaps in its ``track``
seqs); CPU is each service process's user+system time over the window, in percent of
one core (psutil). Printed, never asserted.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from typing import Any


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("e2e", help="end-to-end latency, drops and CPU per service (sim)")
    p.add_argument("--seconds", type=float, default=15.0, help="flight time measured per run")
    p.add_argument("--seed", type=int, default=0, help="sim trial seed")
    p.add_argument("--json", action="store_true", help="also print a last line of JSON")
    p.set_defaults(func=run)


def _measure(split_run: bool, seconds: float, seed: int, tmp: Path) -> dict[str, Any]:
    import psutil

    from services.launch import (
        SERVICES,
        Observer,
        RunOptions,
        client_node,
        one_machine,
        split,
        wait_alive,
    )

    name = "split" if split_run else "one"
    opts = RunOptions(seed=seed, stats_file=str(tmp / f"{name}-stats.json"), log_level="WARNING")
    logs = tmp / f"{name}-logs"
    ctx = split(opts, logs) if split_run else one_machine(opts, logs)
    with ctx as started:
        stack, endpoint = started[0], started[1]
        with client_node(endpoint, "bench", opts.vehicle) as node:
            observer = Observer(node)
            wait_alive(node, SERVICES, stack)
            observer.take_off(stack)
            procs = {p.name: psutil.Process(p.popen.pid) for p in stack.services}
            cpu0 = {n: sum(p.cpu_times()[:2]) for n, p in procs.items()}
            t0 = time.monotonic()
            observer.until_landed(stack, seconds)
            wall = time.monotonic() - t0
            cpu = {n: round(100.0 * (sum(p.cpu_times()[:2]) - cpu0[n]) / wall, 1)
                   for n, p in procs.items()}  # fmt: skip
            dropped = observer.obs.dropped()
    stats = json.loads(Path(opts.stats_file or "").read_text(encoding="utf-8"))
    lat = stats["latency_ms"]
    return {"latency_ms": {k: lat[k] for k in ("p50", "p95", "p99")}, "n": lat["n"],
            "dropped": dropped, "cpu_pct": cpu, "window_s": round(wall, 1),
            "frames": stats["frames_published"]}  # fmt: skip


def run(args: argparse.Namespace) -> int:
    from services.cli.commands.bench import machine_line

    if not args.seconds > 0:
        print("helipad bench e2e: --seconds must be positive")
        return 2
    with tempfile.TemporaryDirectory(prefix="helipad-e2e-") as tmp:
        one = _measure(False, args.seconds, args.seed, Path(tmp))
        two = _measure(True, args.seconds, args.seed, Path(tmp))
    print(f"machine: {machine_line()}")
    for label, r in (("one router", one), ("split air/ground", two)):
        lat = r["latency_ms"]
        print(f"{label}: latency frame->command p50 {lat['p50']} ms  p95 {lat['p95']} ms  "
              f"p99 {lat['p99']} ms  ({r['n']} commands, {r['window_s']} s, {r['frames']} frames)")
        print(f"  frames dropped by the tracker: {r['dropped']}")
        print("  cpu % of one core: " + ", ".join(f"{k} {v}" for k, v in r["cpu_pct"].items()))
    if args.json:
        print(json.dumps({"seconds": args.seconds, "latency_ms": one["latency_ms"],
                          "split_latency_ms": two["latency_ms"], "dropped": one["dropped"],
                          "split_dropped": two["dropped"], "cpu_pct": one["cpu_pct"],
                          "split_cpu_pct": two["cpu_pct"]}))  # fmt: skip
    return 0
