"""``helipad bench sim``: simulated seconds per wall second of the closed loop.

Flies a few ``static`` trials with the real vision chain (renderer ->
detector -> tracker -> IBVS -> landing -> PCMD -> dynamics) and, for
comparison, with oracle features (control and dynamics alone). Prints the
per-trial rate's median and p95, the machine named, and with ``--json`` a
last line of JSON. Never asserts on speed.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any


def register(sub: argparse._SubParsersAction) -> None:
    from helipad.sim.scenarios import DEFAULT_SCENARIO

    p = sub.add_parser("sim", help="simulated seconds per wall second of the closed loop")
    p.add_argument("--trials", type=int, default=3, help="trials per perception (default 3)")
    p.add_argument(
        "--scenario", default=DEFAULT_SCENARIO, help=f"scenario (default {DEFAULT_SCENARIO})"
    )
    p.add_argument("--json", action="store_true", help="also print a last line of JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from helipad.evaluate import run_one
    from services.benchutil import median_p95
    from services.cli.commands.bench import machine_line

    if args.trials < 1:
        raise SystemExit("helipad bench sim: --trials must be >= 1")
    results: dict[str, Any] = {
        "machine": machine_line(),
        "trials": args.trials,
        "scenario": args.scenario,
    }
    print(machine_line())
    for perception in ("vision", "oracle"):
        rates, frame_ms = [], []
        for seed in range(args.trials):
            t0 = time.perf_counter()
            r = run_one(args.scenario, seed, perception=perception)
            wall = time.perf_counter() - t0
            sim_s = r.series["t_s"][-1] if r.series["t_s"] else 0.0
            rates.append(sim_s / wall)
            # frames that ran perception and control (not the drone's own land manoeuvre)
            end_s = r.land_issued_s if r.land_issued_s is not None else float("inf")
            frames = sum(1 for t in r.series["t_s"] if t <= end_s)
            frame_ms.append(1e3 * wall / max(frames, 1))
        stats = {
            **median_p95("sim_s_per_wall_s", rates),
            **median_p95("wall_ms_per_frame", frame_ms),
        }
        results[perception] = stats
        print(
            f"{perception:<7} sim s / wall s  median {stats['sim_s_per_wall_s_median']:7.2f}  "
            f"p95 {stats['sim_s_per_wall_s_p95']:7.2f}   wall per frame  median "
            f"{stats['wall_ms_per_frame_median']:6.1f} ms  p95 "
            f"{stats['wall_ms_per_frame_p95']:6.1f} ms"
        )
    if args.json:
        print(json.dumps(results))
    return 0
