"""``helipad up``: the whole landing, every service as its own process."""

from __future__ import annotations

import argparse
import sys


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("up", help="run a landing end to end (router + every service)")
    p.add_argument("--backend", choices=["sim", "bebop"], default="sim")
    p.add_argument("--scenario", default="static")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--record", default=None)
    p.add_argument("--timeout", type=float, default=120.0)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    print(
        "helipad up: the multi-process landing is not built yet (services issue open); "
        "nothing was flown.",
        file=sys.stderr,
    )
    return 2
