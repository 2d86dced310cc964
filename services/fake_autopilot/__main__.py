"""``python -m services.fake_autopilot``: run a fake PX4 vehicle until SIGINT/SIGTERM."""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING

from services.bebop_bridge.mavlink_defaults import PEER_CONNECT, PEER_VIDEO_TO
from services.common import fakes

if TYPE_CHECKING:
    from services.fake_autopilot.server import FakeAutopilotConfig

log = logging.getLogger("services.fake_autopilot")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The fake's flags (shared by ``helipad fake-autopilot``)."""
    p.add_argument(
        "--connect",
        default=PEER_CONNECT,
        help=f"its MAVLink endpoint (default {PEER_CONNECT}, where PX4 SITL "
        "sends to a companion; udpin:/tcpin:HOST:PORT listen)",
    )
    p.add_argument(
        "--video-to",
        default=PEER_VIDEO_TO,
        help=f"HOST:PORT the H.264/RTP camera stream is sent to (default "
        f"{PEER_VIDEO_TO}; '' for none)",
    )
    p.add_argument(
        "--rtsp-port",
        type=int,
        default=None,
        help="also serve the camera over RTSP at rtsp://127.0.0.1:PORT/camera (RTP over "
        "UDP or interleaved TCP; 0 picks a free port, printed at start)",
    )
    # Unset flags keep the vehicle's own defaults (AutopilotParams), read only when the
    # fake starts: that module loads pymavlink, which every CLI start would pay for.
    p.add_argument("--system-id", type=int, default=None, help="MAVLink system id (default 1)")
    p.add_argument(
        "--takeoff-alt",
        type=float,
        default=None,
        help="take-off altitude, m (PX4's MIS_TAKEOFF_ALT; default 2.0)",
    )
    p.add_argument(
        "--offboard-loss-action",
        choices=["hold", "land"],
        default=None,
        help="failsafe when the OFFBOARD setpoints stop for 0.5 s (default hold)",
    )
    p.add_argument("--no-rangefinder", action="store_true", help="send no DISTANCE_SENSOR")
    fakes.add_scene_arguments(p)
    p.add_argument(
        "--stats-file",
        default="",
        help="at exit, write the counters and the intervals between the setpoints "
        "and LANDING_TARGETs received (median, p95) here as JSON",
    )
    p.add_argument(
        "--test-pattern",
        action="store_true",
        help="stream a cheap test pattern instead of rendering the scene",
    )


def config_from_args(args: argparse.Namespace) -> FakeAutopilotConfig:
    from services.bebop_bridge.mavproto import parse_connect
    from services.fake_autopilot.server import FakeAutopilotConfig, parse_host_port
    from services.fake_autopilot.vehicle import AutopilotParams

    given = {
        "system_id": args.system_id,
        "takeoff_alt_m": args.takeoff_alt,
        "offboard_loss_action": args.offboard_loss_action,
    }
    params = AutopilotParams(
        **{k: v for k, v in given.items() if v is not None}, rangefinder=not args.no_rangefinder
    )
    parse_connect(args.connect)
    if args.video_to:
        parse_host_port(args.video_to)
    if args.rtsp_port is not None and not 0 <= args.rtsp_port < 65536:
        raise ValueError(f"--rtsp-port: must be in [0, 65535], got {args.rtsp_port}")
    return FakeAutopilotConfig(
        connect=args.connect,
        video_to=args.video_to,
        rtsp_port=args.rtsp_port,
        render=not args.test_pattern,
        params=params,
        scene=fakes.scene_from_args(args),
    )


def run(args: argparse.Namespace) -> int:
    """Serve until SIGINT/SIGTERM; prints one JSON line when ready."""
    from services.fake_autopilot.server import FakeAutopilot

    try:
        config = config_from_args(args)
    except ValueError as exc:
        print(f"fake-autopilot: {exc}", file=sys.stderr)
        return 2
    stop = fakes.stop_event()
    try:
        fake = FakeAutopilot(config)
    except OSError as exc:
        print(f"fake-autopilot: cannot open {exc}", file=sys.stderr)
        return 1
    try:
        ready = {"connect": args.connect, "video_to": args.video_to, "system_id": args.system_id}
        if fake.rtsp is not None:
            ready["rtsp"] = fake.rtsp.url
        print(json.dumps(ready), flush=True)
        log.info("fake PX4 autopilot on %s", args.connect)
        fakes.wait_for(stop)
    finally:
        fake.close()
        if args.stats_file:
            _write_stats(fake, args.stats_file)
    return 0


def _write_stats(fake: object, path: str) -> None:
    import numpy as np

    from helipad.stats import percentiles

    def gaps(times: object) -> dict[str, float | int | None]:
        d = np.diff(np.asarray(times, dtype=np.float64)) * 1e3
        d = d[d < 1000.0]  # a pause between two streams is not an interval of either
        p50, p95 = percentiles(d, ndigits=2).values()
        return {
            "n": int(d.size),
            "median_ms": p50,
            "p95_ms": p95,
            "covered_s": round(float(d.sum()) / 1e3, 1),
        }

    world = fake.vehicle.sim.world  # type: ignore[attr-defined]
    drone, pad = world.drone.state, world.pad_pose()
    stats = {
        # Where the vehicle's centre stands from the pad's (ground truth), once landed.
        "flying_state": drone.flying_state,
        "pad_error_m": round(
            math.hypot(drone.position_m[0] - pad.x_m, drone.position_m[1] - pad.y_m), 4
        ),
        "counters": dict(fake.counters),  # type: ignore[attr-defined]
        "setpoint_intervals": gaps(fake.setpoint_times),  # type: ignore[attr-defined]
        "landing_target_intervals": gaps(fake.target_times),  # type: ignore[attr-defined]
        "modes": [m for _, m in fake.vehicle.events.modes],  # type: ignore[attr-defined]
        "failsafes": [r for _, r in fake.vehicle.events.failsafes],  # type: ignore[attr-defined]
    }
    try:
        with open(path, "w", encoding="utf-8") as f:
            json.dump(stats, f)
    except OSError as exc:
        print(f"fake-autopilot: cannot write --stats-file {path}: {exc}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    return fakes.tool_main(
        argv,
        prog="python -m services.fake_autopilot",
        description="A fake PX4 autopilot (MAVLink 2) on loopback.",
        add_arguments=add_arguments,
        run=run,
    )


if __name__ == "__main__":
    sys.exit(main())
