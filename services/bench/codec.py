"""``helipad bench codec``: encode + decode time of the wire codec.

Times a full 856x480 mono8 ``CameraImage`` (the Bebop 2 stream) and a small
``VelocityCommand``, each as encode, decode and the round trip, over a few
thousand iterations. Prints median and p95 in microseconds, the machine
named, and with ``--json`` a last line of JSON. Never asserts on speed.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from functools import partial
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from schemas import Message

from services.benchutil import percentiles


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("codec", help="msgpack encode+decode time of a 856x480 frame and a command")
    p.add_argument("--iterations", type=int, default=3000, help="timed iterations per case")
    p.add_argument("--json", action="store_true", help="also print a last line of JSON")
    p.set_defaults(func=run)


def _time_us(fn: Callable[[], object], iterations: int) -> list[float]:
    for _ in range(min(100, iterations)):  # warm caches and allocator
        fn()
    out = []
    clock = time.perf_counter_ns
    for _ in range(iterations):
        t0 = clock()
        fn()
        out.append((clock() - t0) / 1e3)
    return out


def _round_trip(msg: Message) -> Message:
    from schemas import decode, encode

    return decode(encode(msg), type(msg))


def _summary(samples_us: list[float]) -> dict[str, float]:
    p50, p95 = percentiles(samples_us).values()
    return {"median_us": p50, "p95_us": p95}


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from schemas import CameraImage, VelocityCommand, decode, encode
    from services.cli.commands.bench import machine_line

    if args.iterations < 1:
        raise SystemExit("helipad bench codec: --iterations must be >= 1")
    rng = np.random.default_rng(0)
    frame = CameraImage.from_array(rng.integers(0, 256, (480, 856), np.uint8), 1, 1)
    command = VelocityCommand(1, 1, 0.1, -0.05, -0.2, 0.01)
    results: dict[str, Any] = {"machine": machine_line(), "iterations": args.iterations}
    print(machine_line())
    for label, msg in (("image_856x480_mono8", frame), ("velocity_command", command)):
        msg_type = type(msg)
        data = encode(msg)
        cases: dict[str, Callable[[], object]] = {
            "encode": partial(encode, msg),
            "decode": partial(decode, data, msg_type),
            "encode_decode": partial(_round_trip, msg),
        }
        results[label] = {"bytes": len(data)}
        for case, fn in cases.items():
            stats = _summary(_time_us(fn, args.iterations))
            results[label][case] = stats
            print(
                f"{label:<22} {case:<14} median {stats['median_us']:8.1f} us   "
                f"p95 {stats['p95_us']:8.1f} us   ({len(data)} bytes)"
            )
    if args.json:
        print(json.dumps(results))
    return 0
