"""``helipad up``: one landing end to end, every service its own process.

Starts a router and every service on loopback (free ports, scouting off), or with
``--split`` an air and a ground router joined over loopback; waits for every liveliness
token and for the bridge's first ``state``; sends ``cmd/takeoff``; the ibvs service's
landing logic then drives the drone down. When it has landed (or ``--timeout`` passed)
everything is stopped and a summary printed; with ``--json`` the last stdout line is::

    {"landed", "pos_err_m", "yaw_err_deg", "time_s", "frames",
     "latency_ms": {"p50", "p95", "p99"}, "latency_from", "dropped", "record"}

``frames`` and ``latency_ms`` come from the bridge's last ``bridge/status`` (published
at touchdown; the bridge's stats file is the fallback). ``latency_ms`` is the frame's
stamp -> velocity command received by the bridge (its own measurement); ``latency_from``
says what that stamp is, as the bridge counted it: ``capture`` with the sim backend
(the video link's latency, ``--scenario bebop`` or ``--video-latency-ms``, and the
render time are in it) and with the bebop backend once the drone's clock is synced over
the stream's RTCP (the drone's encode and Wi-Fi latency in it), ``arrival`` (of its
first packet) with the mavlink backend or a Bebop that sends no RTCP, ``mixed`` when
the commands were computed on frames of both kinds; ``dropped`` counts frames the tracker
never processed (gaps in the seqs of its ``track`` messages); ``pos_err_m`` and
``yaw_err_deg`` come from ``sim/truth`` at touchdown (null with the bebop backend).
A tracker, ibvs or detector that crashes mid-flight is restarted at once (the drone
holds meanwhile); three crashes of one within 30 s land the drone in place (the summary's
``crash_loop`` says why, ``restarts`` lists each). Exit code 0 only when the drone landed
on the pad (an emergency stop or a crash-loop landing is not a landing). Ctrl-C or
SIGTERM lands the drone (sim) or hovers it (bebop), then stops everything.

The router listens on loopback, ``--port`` or a free port, printed on stderr, so an
operator can step in from another terminal: ``helipad cmd hover --connect
tcp/127.0.0.1:PORT`` (then ``resume``, ``land``, ``emergency``, ``status``). With
``--backend bebop``, ``--ip`` and ``--discovery-port`` say where the drone is (a real
Bebop 2 on its own Wi-Fi by default, or ``helipad fake-bebop``). With ``--record``,
the run waits for the recorder's liveliness too; ``--record-video h264`` keeps the
simulator's frames as H.264 instead of raw (docs/recording.md; the bebop backend's
own H.264 is always kept as it arrived). With ``--viz`` the live view serves
the recorder's Foxglove channels over WebSocket (``ws://localhost:8765``, or
``--viz-port``) for the length of the run.

With ``--split`` the link between the air and the ground router is mutual TLS with
default-deny access control by certificate role (config/*-router.json5): the run makes
a throw-away CA and a certificate per role (air, ground, operator, viewer) in its
temporary directory, printed on stderr, unless ``--certs DIR`` names ``helipad certs``
ones. ``--insecure`` makes the link plain TCP (a warning says so).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path
from typing import Any


def register(sub: argparse._SubParsersAction) -> None:
    from helipad.pad import DEFAULT_PAD
    from helipad.sim.scenarios import SCENARIOS
    from schemas.keys import DEFAULT_VEHICLE
    from services.bebop_bridge.mavlink_defaults import MODES
    from services.bebop_bridge.service import BACKEND_NAMES, BridgeSettings

    bridge = BridgeSettings()  # its defaults are the run's
    p = sub.add_parser("up", help="run a landing end to end (router + every service)")
    p.add_argument("--backend", choices=BACKEND_NAMES, default=bridge.backend)
    p.add_argument(
        "--connect",
        default=bridge.mavlink_connect,
        help="mavlink backend: the autopilot link (udp:/udpin:/tcp:HOST:PORT or a "
        f"serial device; default {bridge.mavlink_connect})",
    )
    p.add_argument(
        "--mavlink-mode",
        choices=MODES,
        default=bridge.mavlink_mode,
        help="mavlink backend: our IBVS flies velocity setpoints, or LANDING_TARGET "
        f"feeds the autopilot's precision landing (default {bridge.mavlink_mode})",
    )
    p.add_argument(
        "--camera",
        default=bridge.camera,
        help="mavlink backend: camera source, rtp://HOST:PORT or /dev/videoN "
        f"(default {bridge.camera})",
    )
    p.add_argument(
        "--system-id",
        type=int,
        default=bridge.system_id,
        help="mavlink backend: the vehicle's system id "
        f"(default {bridge.system_id}: the first heard)",
    )
    p.add_argument(
        "--ip", default=bridge.ip, help=f"bebop backend: the drone's address (default {bridge.ip})"
    )
    p.add_argument(
        "--discovery-port",
        type=int,
        default=bridge.discovery_port,
        help=f"bebop backend: ARSDK3 discovery TCP port (default {bridge.discovery_port})",
    )
    p.add_argument(
        "--port",
        type=int,
        default=None,
        help="loopback port of the router (default: a free one, printed on stderr)",
    )
    p.add_argument(
        "--scenario",
        default=bridge.scenario,
        choices=sorted(SCENARIOS),
        help=f"sim scenario (default {bridge.scenario}; bebop: the Bebop's video and "
        "command Wi-Fi)",
    )
    p.add_argument(
        "--video-latency-ms",
        type=float,
        default=None,
        metavar="N",
        help="sim backend: frames reach the bridge N ms after capture, 0-2000, the "
        "scenario's jitter and losses kept (default: the scenario's)",
    )
    p.add_argument(
        "--seed", type=int, default=bridge.seed, help=f"sim trial seed (default {bridge.seed})"
    )
    p.add_argument("--pad", default=DEFAULT_PAD, help="pad profile name or YAML file")
    p.add_argument("--vehicle", default=DEFAULT_VEHICLE, help="vehicle name: helipad/<vehicle>/...")
    p.add_argument("--record", default=None, metavar="PATH", help="record the run to MCAP")
    p.add_argument(
        "--record-video",
        choices=("raw", "h264"),
        default="raw",
        help="--record: the simulator's frames raw (default: an exact replay) or H.264 "
        "encoded by the recorder at the Bebop's bit rate; the bebop backend's own H.264 "
        "is always kept as it arrived",
    )
    p.add_argument("--timeout", type=float, default=90.0, help="give up after S seconds")
    p.add_argument(
        "--split",
        action="store_true",
        help="air and ground routers joined over loopback in mutual TLS (config/*-router.json5)",
    )
    p.add_argument(
        "--insecure",
        action="store_true",
        help="--split only: the link in plain TCP, no authentication (warned)",
    )
    p.add_argument(
        "--certs",
        default=None,
        metavar="DIR",
        help="--split: certificates from DIR (helipad certs; ca, air, ground), "
        "default a throw-away CA for the run",
    )
    p.add_argument("--log-dir", default=None, help="keep every process's log here")
    p.add_argument("--json", action="store_true", help="last stdout line is the JSON summary")
    p.add_argument(
        "--viz",
        action="store_true",
        help="serve the viewing channels live to Foxglove (extra 'viz')",
    )
    p.add_argument(
        "--camera-info",
        default=None,
        metavar="FILE",
        help="camera-info YAML (helipad calibrate) the bridge publishes and, with "
        "the sim backend, renders through",
    )
    p.add_argument(
        "--viz-port",
        type=int,
        default=None,
        help="WebSocket port of --viz (default: the live view's own; Foxglove: "
        "ws://localhost:PORT)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from services.common.procs import LOOPBACK, free_tcp_port
    from services.launch import RunOptions, fly

    if args.timeout <= 0:
        print("helipad up: error: --timeout must be positive", file=sys.stderr)
        return 2
    ports = (
        ("--discovery-port", args.discovery_port),
        ("--port", args.port),
        ("--viz-port", args.viz_port),
    )
    for flag, port in ports:
        if port is not None and not 1 <= port <= 65535:
            print(f"helipad up: error: {flag} must be in [1, 65535], got {port}", file=sys.stderr)
            return 2
    if args.video_latency_ms is not None and not 0 <= args.video_latency_ms <= 2000:
        print("helipad up: error: --video-latency-ms must be in [0, 2000]", file=sys.stderr)
        return 2
    if args.video_latency_ms is not None and args.backend != "sim":
        print("helipad up: error: --video-latency-ms goes with --backend sim", file=sys.stderr)
        return 2
    if (args.insecure or args.certs) and not args.split:
        print("helipad up: error: --insecure and --certs go with --split", file=sys.stderr)
        return 2
    if args.insecure and args.certs:
        print("helipad up: error: --insecure or --certs, not both", file=sys.stderr)
        return 2
    if args.certs and not Path(args.certs).is_dir():
        print(f"helipad up: error: --certs: no directory {args.certs}", file=sys.stderr)
        return 2
    if args.certs:
        missing = [
            n
            for n in ("ca.pem", "air.pem", "air.key", "ground.pem", "ground.key")
            if not (Path(args.certs) / n).is_file()
        ]
        if missing:
            print(
                f"helipad up: error: --certs: {args.certs} lacks {', '.join(missing)} "
                "(helipad certs issue DIR air --role air; ... ground --role ground)",
                file=sys.stderr,
            )
            return 2
    if args.insecure:
        print(
            "helipad up: WARNING: --insecure: the air/ground link is plain TCP, "
            "unauthenticated and unencrypted; anyone on the network can command the drone",
            file=sys.stderr,
            flush=True,
        )
    router_port = args.port if args.port is not None else free_tcp_port()
    viz_port = None
    if args.viz:
        from services.viz.service import VizSettings

        viz_port = VizSettings().port if args.viz_port is None else args.viz_port
    record = None
    if args.record:
        record = str(Path(args.record).resolve())
        if not Path(record).parent.is_dir():
            print(
                f"helipad up: error: --record: no directory {Path(record).parent}", file=sys.stderr
            )
            return 2
    camera_info = None
    if args.camera_info:
        from services.camerainfo import CameraInfoError, load_camera_info

        try:
            load_camera_info(args.camera_info)
        except CameraInfoError as exc:
            print(f"helipad up: error: --camera-info: {exc}", file=sys.stderr)
            return 2
        camera_info = str(Path(args.camera_info).resolve())
    with tempfile.TemporaryDirectory(prefix="helipad-up-") as tmp:
        log_dir = Path(args.log_dir) if args.log_dir else Path(tmp)
        certs = args.certs
        if args.split and not args.insecure and certs is None:
            from services.common.certs import make_run_certs

            certs = str(make_run_certs(Path(tmp) / "certs"))  # thrown away with tmp
        link_port = free_tcp_port()
        opts = RunOptions(
            vehicle=args.vehicle,
            backend=args.backend,
            scenario=args.scenario,
            seed=args.seed,
            video_latency_ms=args.video_latency_ms,
            pad=args.pad,
            record=record,
            record_video=args.record_video,
            stats_file=str(Path(tmp) / "bridge-stats.json"),
            ip=args.ip,
            discovery_port=args.discovery_port,
            router_port=router_port,
            mavlink_connect=args.connect,
            mavlink_mode=args.mavlink_mode,
            camera=args.camera,
            system_id=args.system_id,
            viz_port=viz_port,
            insecure=args.insecure,
            certs_dir=certs,
            link_port=link_port,
            camera_info=camera_info,
        )
        endpoint = f"tcp/{LOOPBACK}:{router_port}"
        print(
            f"helipad up: router at {endpoint}; operator commands: helipad cmd "
            f"{{hover,resume,land,emergency,status}} --connect {endpoint} "
            f"--vehicle {args.vehicle}",
            file=sys.stderr,
            flush=True,
        )
        if args.split and certs is not None:
            print(
                f"helipad up: link tls/{LOOPBACK}:{link_port} (mutual TLS, certificates in "
                f"{certs}); from the ground: helipad cmd ACTION --connect "
                f"tls/{LOOPBACK}:{link_port} --cert {certs}/operator.pem --key "
                f"{certs}/operator.key --ca {certs}/ca.pem",
                file=sys.stderr,
                flush=True,
            )
        try:
            summary = fly(opts, log_dir, timeout_s=args.timeout, split_run=args.split)
        except (RuntimeError, ValueError) as exc:
            print(f"helipad up: {exc}", file=sys.stderr)
            return 1
    from services.bebop_bridge.service import FRAME_STAMPS

    bridge_stats = summary.get("bridge") or {}
    summary["latency_from"] = bridge_stats.get("latency_from") or FRAME_STAMPS[args.backend]
    _print(summary, args.json)
    if summary.get("interrupted"):
        return 130
    return 0 if summary["landed"] else 1


def _print(summary: dict[str, Any], as_json: bool) -> None:
    lat = summary["latency_ms"]
    print(
        f"landed: {summary['landed']}  time {summary['time_s']} s  "
        f"position error {summary['pos_err_m']} m  yaw error {summary['yaw_err_deg']} deg"
    )
    print(
        f"frames {summary['frames']}  dropped by the tracker {summary['dropped']}  "
        f"latency frame {summary['latency_from']}->command p50 {lat['p50']} "
        f"p95 {lat['p95']} p99 {lat['p99']} ms"
    )
    stamps = (summary.get("bridge") or {}).get("frame_stamps") or {}
    sync = (summary.get("bridge") or {}).get("clock_sync") or {}
    if stamps:
        line = (
            f"frame stamps: capture {stamps.get('capture', 0)}, arrival {stamps.get('arrival', 0)}"
        )
        if sync.get("rtcp"):
            line += (
                f" (RTCP clock sync: {'synced' if sync.get('synced') else 'not synced'}, "
                f"drone clock {sync.get('clock_delta_ms')} ms from ours, "
                f"round trip {sync.get('rtt_ms')} ms)"
            )
        print(line)
    avail = (summary.get("bridge") or {}).get("latency_available_ms") or {}
    if avail.get("n"):
        print(
            f"latency frame available->command p50 {avail['p50']} p95 {avail['p95']} "
            f"p99 {avail['p99']} ms (from the bridge's publishing of the frame)"
        )
    if summary.get("record"):
        print(f"recorded to {summary['record']}")
    if as_json:
        print(json.dumps(summary, sort_keys=True))
    sys.stdout.flush()
