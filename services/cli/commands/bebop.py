"""``helipad bebop emergency|status``: talk to a Bebop 2 (or the fake) directly.

Each command makes its own ARSDK3 connection (handshake on the discovery
port). A Bebop 2 serves one controller at a time: a new handshake takes the
link over, which is what an emergency stop needs when the bridge is stuck.
"""

from __future__ import annotations

import argparse
import json
import sys

from services.bebop_bridge.arsdk.discovery import BEBOP_DEFAULT_IP, DEFAULT_DISCOVERY_PORT


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bebop", help="talk to a Parrot Bebop 2 directly (emergency stop, status)")
    bsub = p.add_subparsers(dest="bebop_command", metavar="ACTION", required=True)

    def common(q: argparse.ArgumentParser) -> None:
        q.add_argument("--ip", default=BEBOP_DEFAULT_IP, help=f"drone (default {BEBOP_DEFAULT_IP})")
        q.add_argument(
            "--discovery-port",
            type=int,
            default=DEFAULT_DISCOVERY_PORT,
            help=f"handshake TCP port (default {DEFAULT_DISCOVERY_PORT})",
        )
        q.add_argument("--timeout", type=float, default=3.0, help="seconds to wait (default 3)")

    e = bsub.add_parser(
        "emergency", help="CUT THE MOTORS now (the drone falls); waits for the drone's ack"
    )
    common(e)
    e.set_defaults(func=_emergency)
    s = bsub.add_parser("status", help="handshake, AllStates, print battery and flying state")
    common(s)
    s.set_defaults(func=_status)


def _client(args: argparse.Namespace):  # -> BebopClient, imported lazily for a fast --help
    from services.bebop_bridge.arsdk.client import BebopClient, ClientConfig

    if not 0 < args.discovery_port < 65536:
        raise ValueError(f"--discovery-port must be in [1, 65535], got {args.discovery_port}")
    if not args.timeout > 0:
        raise ValueError(f"--timeout must be positive, got {args.timeout}")
    return BebopClient(
        ClientConfig(
            host=args.ip,
            discovery_port=args.discovery_port,
            reconnect=False,
            handshake_timeout_s=args.timeout,
            loss_timeout_s=max(args.timeout, 1.0),
        )
    )


def _fail(message: str) -> int:
    print(json.dumps({"ok": False, "error": message}))
    print(f"helipad bebop: {message}", file=sys.stderr)
    return 1


def _emergency(args: argparse.Namespace) -> int:
    from services.bebop_bridge.arsdk.discovery import DiscoveryError

    try:
        client = _client(args)
        client.connect()
    except (ValueError, DiscoveryError) as exc:
        return _fail(str(exc))
    try:
        delivery = client.emergency()
        acked = delivery.wait(args.timeout)
        result = {
            "ok": acked,
            "command": "emergency",
            "acked": acked,
            "retries": delivery.retries,
            "ip": args.ip,
        }
        print(json.dumps(result))
        if not acked:
            print("helipad bebop: emergency NOT acknowledged by the drone", file=sys.stderr)
        return 0 if acked else 1
    finally:
        client.close()


def _status(args: argparse.Namespace) -> int:
    from services.bebop_bridge.arsdk.discovery import DiscoveryError

    try:
        client = _client(args)
        reply = client.connect()
    except (ValueError, DiscoveryError) as exc:
        return _fail(str(exc))
    try:
        client.request_all_states()
        complete = client.wait_all_states(args.timeout)
        st = client.state
        result = {
            "ok": complete,
            "ip": args.ip,
            "c2d_port": reply.c2d_port,
            "all_states": complete,
            "flying_state": st.flying_state.name.lower() if st.flying_state is not None else None,
            "battery_percent": st.battery_percent,
            "altitude_m": st.altitude_m,
        }
        print(json.dumps(result))
        return 0 if complete else 1
    finally:
        client.close()
