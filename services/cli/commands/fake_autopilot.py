"""``helipad fake-autopilot``: a fake PX4 vehicle (MAVLink 2 + H.264 RTP) flying the simulator."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    from services.fake_autopilot.__main__ import add_arguments

    p = sub.add_parser(
        "fake-autopilot",
        help="run a fake PX4 autopilot (MAVLink 2, camera as H.264 RTP) that flies the simulator",
    )
    add_arguments(p)
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from services.fake_autopilot.__main__ import run

    return run(args)
