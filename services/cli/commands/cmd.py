"""``helipad cmd ACTION``: operator commands to a running bridge, over Zenoh.

``takeoff``, ``land``, ``hover``, ``resume`` and ``emergency`` publish one command on
its key of the table (``cmd/takeoff`` ...) for ``--vehicle``; ``status`` prints the
bridge's next ``bridge/status`` as JSON. What the bridge does with each (see
``services.bebop_bridge.safety``):

* ``hover``: HOLD position. The controller's velocity commands are ignored until
  ``resume``; land and emergency still win.
* ``resume``: end a hold (or an emergency latch); the controller flies again.
* ``land``: land now, whatever the hold.
* ``emergency``: CUT THE MOTORS. A real Bebop falls where it is and breaks on what is
  below: only when flying on is worse. ``hover`` or ``land`` is almost always right.

The command waits (at most ``--timeout``) for the bridge's liveliness token, sends,
and waits for a ``bridge/status`` naming the command by its stamp (the bridge
publishes one right after every command), resending every half second meanwhile. It
prints one JSON line: ``{"ok", "command", "vehicle", "acknowledged", "accepted",
"safety_state", "flying_state", "hover_reason"}``. Exit codes: 0 acknowledged and
carried out, 1 no bridge, no acknowledgement or refused (a take-off during an
emergency latch), 2 usage. Zenoh flags as every service (``--connect
tcp/127.0.0.1:7447``; ``helipad up`` prints its router's endpoint).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

ACTIONS = ("takeoff", "land", "hover", "resume", "emergency")
#: How often an unacknowledged command is sent again, seconds.
RESEND_S = 0.5
BRIDGE = "bebop_bridge"


def register(sub: argparse._SubParsersAction) -> None:
    from schemas.keys import DEFAULT_VEHICLE
    from services.common.zenoh_config import add_zenoh_args

    p = sub.add_parser(
        "cmd",
        help="operator commands to the bridge (hover hold, land, ...)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "action",
        choices=[*ACTIONS, "status"],
        help="hover holds until resume; emergency CUTS THE MOTORS",
    )
    p.add_argument("--vehicle", default=DEFAULT_VEHICLE, help="vehicle name: helipad/<vehicle>/...")
    p.add_argument("--reason", default=None, help="why (logged by the bridge, recorded)")
    p.add_argument(
        "--timeout",
        type=float,
        default=5.0,
        help="seconds to wait for the bridge, then for its acknowledgement",
    )
    add_zenoh_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import zenoh

    from schemas.keys import check_name
    from services.common.runner import ZenohNode
    from services.common.zenoh_config import config_from_args

    try:
        check_name(args.vehicle)
        if not args.timeout > 0:
            raise ValueError(f"--timeout must be positive, got {args.timeout}")
        config = config_from_args(args)
        msg = None if args.action == "status" else _command(args.action, args.reason)
    except ValueError as exc:
        print(f"helipad cmd: error: {exc}", file=sys.stderr)
        return 2
    try:
        with ZenohNode.open("operator", args.vehicle, config) as node:
            return _talk(node, args, msg)
    except zenoh.ZError as exc:
        return _fail(args, f"cannot open a Zenoh session: {exc}")


def _command(action: str, reason: str | None) -> Any:
    """The message for ``action``, stamped now (the sender's wall clock)."""
    from schemas import (
        EmergencyCommand,
        HoverCommand,
        LandCommand,
        ResumeCommand,
        TakeoffCommand,
    )

    types = {
        "takeoff": TakeoffCommand,
        "land": LandCommand,
        "hover": HoverCommand,
        "resume": ResumeCommand,
        "emergency": EmergencyCommand,
    }
    return types[action](time.time_ns(), reason or f"operator: helipad cmd {action}")


def _talk(node: Any, args: argparse.Namespace, msg: Any) -> int:
    from schemas import BridgeStatus, to_json_dict

    bridge = node.watch_alive(BRIDGE)
    statuses = node.subscribe("bridge/status", BridgeStatus, depth=32)
    deadline = time.monotonic() + args.timeout
    while not bridge.alive and time.monotonic() < deadline:
        node.wait(0.05)
    if not bridge.alive:
        return _fail(
            args,
            f"no bridge on vehicle {args.vehicle!r} (no liveliness token within {args.timeout} s)",
        )
    deadline = time.monotonic() + args.timeout
    if msg is None:
        status = statuses.recv(timeout_s=args.timeout)
        if status is None:
            return _fail(args, f"no bridge/status within {args.timeout} s")
        print(json.dumps(to_json_dict(status), sort_keys=True))
        return 0
    pub = node.publisher(f"cmd/{args.action}", type(msg))
    next_send = 0.0
    while time.monotonic() < deadline:
        if time.monotonic() >= next_send:
            pub.put(msg)
            next_send = time.monotonic() + RESEND_S
        status = statuses.recv(timeout_s=0.05)
        if (
            status is not None
            and status.last_command_stamp_ns == msg.stamp_ns
            and status.last_command == args.action
        ):
            return _report(args, status)
    return _fail(
        args, f"{args.action} sent, not acknowledged by the bridge within {args.timeout} s"
    )


def _report(args: argparse.Namespace, status: Any) -> int:
    ok = bool(status.last_command_accepted)
    print(
        json.dumps(
            {
                "ok": ok,
                "command": args.action,
                "vehicle": args.vehicle,
                "acknowledged": True,
                "accepted": ok,
                "safety_state": status.safety_state,
                "flying_state": status.flying_state,
                "hover_reason": status.hover_reason,
            },
            sort_keys=True,
        )
    )
    if not ok:
        print(
            f"helipad cmd: the bridge refused {args.action} (safety state "
            f"{status.safety_state}: {status.hover_reason})",
            file=sys.stderr,
        )
    return 0 if ok else 1


def _fail(args: argparse.Namespace, message: str) -> int:
    print(
        json.dumps(
            {
                "ok": False,
                "command": args.action,
                "vehicle": args.vehicle,
                "acknowledged": False,
                "error": message,
            },
            sort_keys=True,
        )
    )
    print(f"helipad cmd: {message}", file=sys.stderr)
    return 1
