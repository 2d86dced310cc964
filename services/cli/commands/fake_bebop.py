"""``helipad fake-bebop``: a fake Parrot Bebop 2 on loopback, flying the simulator."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    from services.fake_bebop.__main__ import add_arguments

    p = sub.add_parser(
        "fake-bebop",
        help="run a fake Bebop 2 (ARSDK3 + H.264 RTP on loopback) that flies the simulator",
    )
    add_arguments(p)
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from services.fake_bebop.__main__ import run

    return run(args)
