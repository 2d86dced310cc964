"""``helipad router``: run a Zenoh router (see :mod:`services.router`)."""

from __future__ import annotations

import argparse
import logging


def register(sub: argparse._SubParsersAction) -> None:
    from services.router import add_router_args

    p = sub.add_parser(
        "router",
        help="run a Zenoh router (routing, downsampling, access control) in a Python session",
        description="Run a Zenoh router; listens on tcp/0.0.0.0:7447 unless told otherwise.",
    )
    add_router_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from services import router

    # The CLI logs at WARNING by default; the router's connect/disconnect lines are its output.
    router_log = logging.getLogger("helipad.router")
    if router_log.getEffectiveLevel() > logging.INFO:
        router_log.setLevel(logging.INFO)
    return router.run(args)
