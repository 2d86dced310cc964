"""``helipad bench zenoh``: Zenoh round-trip latency between two processes via a router.

Starts a ``helipad router`` and two echo services (``services.common.echo``) on
loopback; this process, a third client, sends a 856x480 mono8 ``CameraImage``
(the Bebop 2 stream) and a small ``VelocityCommand`` one at a time and times
each until its echo is back. ``raw`` echoes forward the bytes (Zenoh alone:
two hops each way, four in the round trip); ``typed`` echoes decode and
re-encode, and this side encodes before sending and decodes the reply (what a
service pays). Prints median and p95 in milliseconds, the machine named, and
with ``--json`` a last line of JSON. Never asserts on speed.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import time
from typing import Any

from services.benchutil import percentiles


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "zenoh", help="Zenoh round-trip latency (router + echo process) for a frame and a command"
    )
    p.add_argument("--count", type=int, default=300, help="timed round trips per case")
    p.add_argument("--json", action="store_true", help="also print a last line of JSON")
    p.set_defaults(func=run)


def _summary(samples_ms: list[float]) -> dict[str, float]:
    p50, p95 = percentiles(samples_ms).values()
    return {"median_ms": p50, "p95_ms": p95, "n": len(samples_ms)}


def _round_trips(node: Any, msg: Any, echo_vehicle: str, typed: bool, count: int) -> list[float]:
    """Time ``count`` sequential round trips of ``msg`` through the echo on ``echo_vehicle``."""
    from schemas import encode
    from schemas.keys import key_expr, spec_for_type

    name = spec_for_type(type(msg)).name
    pub = node.publisher(name, vehicle=echo_vehicle)
    if typed:
        sub = node.subscribe(name, type(msg), vehicle=f"{echo_vehicle}-echo")
    else:
        sub = node.subscribe_raw(key_expr(name, f"{echo_vehicle}-echo"), label=f"echo:{name}")
    payload = encode(msg)
    clock = time.perf_counter
    out: list[float] = []
    for i in range(count + 10):  # the first 10 warm the path and are not timed
        t0 = clock()
        if typed:
            pub.put(msg)
        else:
            pub.put_raw(payload)
        if sub.recv(timeout_s=2.0) is None:
            raise RuntimeError(f"no echo of {name} within 2 s (round trip {i})")
        if i >= 10:
            out.append((clock() - t0) * 1e3)
    return out


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from schemas import CameraImage, VelocityCommand
    from services.cli.commands.bench import machine_line
    from services.common.echo import wait_echo_ready
    from services.common.procs import client_args, start_module, start_router, stop_process
    from services.common.runner import ZenohNode
    from services.common.zenoh_config import build_config

    if args.count < 1:
        raise SystemExit("helipad bench zenoh: --count must be >= 1")
    rng = np.random.default_rng(0)
    frame = CameraImage.from_array(rng.integers(0, 256, (480, 856), np.uint8), 1, 1)
    command = VelocityCommand(1, 1, 0.1, -0.05, -0.2, 0.01)
    modes = {"raw": "bench-raw", "typed": "bench-typed"}

    procs: list[subprocess.Popen[bytes]] = []
    try:
        router, endpoint = start_router(stderr=subprocess.DEVNULL)
        procs.append(router)
        for mode, vehicle in modes.items():
            flags = [*client_args(endpoint), "--vehicle", vehicle, "--status-period-s", "0"]
            flags.append("--raw" if mode == "raw" else "--no-raw")
            procs.append(start_module("services.common.echo", flags, stderr=subprocess.DEVNULL))
        config = build_config(mode="client", connect=[endpoint], multicast_scouting=False)
        with ZenohNode.open("bench", "bench", config) as node:
            for vehicle in modes.values():
                wait_echo_ready(node, vehicle)
            results: dict[str, Any] = {"machine": machine_line(), "count": args.count}
            print(machine_line())
            for label, msg in (("image_856x480_mono8", frame), ("velocity_command", command)):
                results[label] = {}
                for mode, vehicle in modes.items():
                    stats = _summary(_round_trips(node, msg, vehicle, mode == "typed", args.count))
                    results[label][mode] = stats
                    print(
                        f"{label:<22} {mode:<6} round trip median {stats['median_ms']:7.3f} ms"
                        f"   p95 {stats['p95_ms']:7.3f} ms   (n={stats['n']})"
                    )
    finally:
        for proc in reversed(procs):
            stop_process(proc)
    if args.json:
        print(json.dumps(results))
    return 0
