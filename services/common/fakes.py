"""What the fake vehicles' command lines share: the scene flags, the stop signal, ``main``.

``services.fake_bebop`` and ``services.fake_autopilot`` are stand-alone tools (no Zenoh):
each puts the simulated drone and pad on a scene set by the same flags, serves until
SIGINT or SIGTERM, and has the same ``python -m`` entry point.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from services.fake_bebop.drone import Scene


def add_scene_arguments(p: argparse.ArgumentParser) -> None:
    """``--seed``, ``--start``, ``--start-yaw`` and ``--pad``: where the drone and pad are."""
    p.add_argument("--seed", type=int, default=0, help="seeds the ground texture and noise")
    p.add_argument(
        "--start",
        type=float,
        nargs=2,
        default=(0.3, -0.2),
        metavar=("X_M", "Y_M"),
        help="drone start on the ground, world metres",
    )
    p.add_argument("--start-yaw", type=float, default=0.2, help="drone start yaw, rad (CCW)")
    p.add_argument(
        "--pad",
        type=float,
        nargs=3,
        default=(0.0, 0.0, 0.0),
        metavar=("X_M", "Y_M", "YAW_RAD"),
        help="pad pose on the ground",
    )


def scene_from_args(args: argparse.Namespace, **extra: Any) -> Scene:
    """The ``Scene`` the flags of :func:`add_scene_arguments` (and ``extra`` fields) name."""
    from helipad.geometry import PadPose
    from services.fake_bebop.drone import Scene

    return Scene(
        start_xy_m=(float(args.start[0]), float(args.start[1])),
        start_yaw_rad=float(args.start_yaw),
        pad=PadPose(float(args.pad[0]), float(args.pad[1]), float(args.pad[2])),
        seed=int(args.seed),
        **extra,
    )


def stop_event() -> threading.Event:
    """An event that SIGINT and SIGTERM set (handlers installed now, before serving)."""
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    return stop


def wait_for(stop: threading.Event, poll_s: float = 0.5) -> None:
    """Block until ``stop`` is set, waking every ``poll_s`` so signal handlers run."""
    while not stop.wait(poll_s):
        pass


def tool_main(
    argv: Sequence[str] | None,
    *,
    prog: str,
    description: str,
    add_arguments: Callable[[argparse.ArgumentParser], None],
    run: Callable[[argparse.Namespace], int],
) -> int:
    """A tool's ``python -m`` entry: its flags and ``--log-level``, logging to stderr, ``run``."""
    parser = argparse.ArgumentParser(prog=prog, description=description)
    parser.add_argument("--log-level", default="WARNING")
    add_arguments(parser)
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=args.log_level.upper(),
        stream=sys.stderr,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    return run(args)
