"""``python -m services.fake_bebop``: run a fake Bebop 2 until SIGINT/SIGTERM."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING

from services.bebop_bridge.arsdk.discovery import DEFAULT_DISCOVERY_PORT
from services.common import fakes

if TYPE_CHECKING:
    from services.fake_bebop.server import FakeConfig

log = logging.getLogger("services.fake_bebop")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The fake's flags (shared by ``helipad fake-bebop``)."""
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument(
        "--discovery-port",
        type=int,
        default=DEFAULT_DISCOVERY_PORT,
        help=f"TCP handshake port (default {DEFAULT_DISCOVERY_PORT}, 0 = any free port)",
    )
    fakes.add_scene_arguments(p)
    p.add_argument(
        "--background",
        default=None,
        help="ground: paving, grass, concrete, flat (default: drawn from the seed)",
    )
    p.add_argument("--no-clutter", action="store_true", help="no distractors on the ground")
    p.add_argument(
        "--test-pattern",
        action="store_true",
        help="stream a cheap test pattern instead of rendering the scene",
    )
    p.add_argument("--no-video", action="store_true", help="never stream video")
    p.add_argument(
        "--link",
        choices=("ideal", "bebop"),
        default="ideal",
        help="the Wi-Fi: ideal (default), or bebop: the video 120-250 ms late (drawn from "
        "the seed) with jitter and burst losses, PCMDs 20 ± 10 ms with burst losses "
        "(helipad's scenario bebop)",
    )
    p.add_argument(
        "--video-latency-ms",
        type=float,
        default=None,
        metavar="N",
        help="the video's mean capture-to-send latency, 0-2000 ms (the link's jitter and "
        "losses kept)",
    )
    p.add_argument(
        "--clock-offset-s",
        type=float,
        default=0.0,
        metavar="S",
        help="the drone's clock ahead of this machine's by S seconds, 0-1e6 (its RTP "
        "timestamps and RTCP; default 0)",
    )
    p.add_argument(
        "--no-rtcp", action="store_true", help="send no RTCP (a controller stamps by arrival)"
    )


def config_from_args(args: argparse.Namespace) -> FakeConfig:
    """The fake's configuration; ValueError for a bad latency or clock offset."""
    from dataclasses import replace

    from helipad.sim.scenarios import get_scenario, wifi_links
    from helipad.sim.video import VideoLinkParams
    from services.fake_bebop.server import FakeConfig

    scene = fakes.scene_from_args(args, background=args.background, clutter=not args.no_clutter)
    video = command = VideoLinkParams()
    if args.link == "bebop":
        video, command = wifi_links(get_scenario("bebop"), scene.seed)
    if args.video_latency_ms is not None:
        if not 0 <= args.video_latency_ms <= 2000:
            raise ValueError(
                f"--video-latency-ms must be in [0, 2000], got {args.video_latency_ms}"
            )
        video = replace(video, latency_s=args.video_latency_ms / 1e3)
    if not 0 <= args.clock_offset_s <= 1e6:  # also refuses NaN
        raise ValueError(f"--clock-offset-s must be in [0, 1e6], got {args.clock_offset_s}")
    return FakeConfig(
        host=args.host,
        discovery_port=args.discovery_port,
        render=not args.test_pattern,
        video=not args.no_video,
        scene=scene,
        video_link=video,
        command_link=command,
        clock_offset_s=args.clock_offset_s,
        rtcp=not args.no_rtcp,
    )


def run(args: argparse.Namespace) -> int:
    """Serve until SIGINT/SIGTERM. Prints one JSON line with the ports when ready, and one
    at exit with where the drone is (``FakeBebop.report``)."""
    from services.fake_bebop.server import FakeBebop

    if not 0 <= args.discovery_port < 65536:
        print(f"--discovery-port must be in [0, 65535], got {args.discovery_port}", file=sys.stderr)
        return 2
    try:
        config = config_from_args(args)
    except ValueError as exc:
        print(f"fake-bebop: {exc}", file=sys.stderr)
        return 2
    stop = fakes.stop_event()
    try:
        fake = FakeBebop(config)
    except OSError as exc:
        print(
            f"fake-bebop: cannot listen on {args.host}:{args.discovery_port}: {exc}",
            file=sys.stderr,
        )
        return 1
    try:
        ready = {
            "discovery_port": fake.discovery_port,
            "c2d_port": fake.c2d_port,
            "host": args.host,
        }
        print(json.dumps(ready), flush=True)
        log.info("fake Bebop listening on %s:%d", args.host, fake.discovery_port)
        fakes.wait_for(stop)
    finally:
        fake.close()
        print(json.dumps(fake.report()), flush=True)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return fakes.tool_main(
        argv,
        prog="python -m services.fake_bebop",
        description="A fake Parrot Bebop 2 on loopback.",
        add_arguments=add_arguments,
        run=run,
    )


if __name__ == "__main__":
    sys.exit(main())
