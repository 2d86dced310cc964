"""``helipad config show``: each service's effective settings, and where each value came from.

The settings are resolved exactly as the service resolves them at start-up (defaults <
settings file < ``HELIPAD_*`` environment < flags, ``services.common.settings``), so what
this prints is what the service would run with: ``--settings FILE`` (else
``$HELIPAD_SETTINGS``), this process's environment and, with ``--service S``, that
service's own flags after ``--`` (``helipad config show --service ibvs --
--max-speed-xy-mps 0.5``).
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from dataclasses import asdict
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

#: Each service and its settings class, ``module:Class`` (imported only when shown).
SERVICE_SETTINGS = {
    "bebop_bridge": "services.bebop_bridge.service:BridgeSettings",
    "tracker": "services.tracker.service:TrackerSettings",
    "detector": "services.detector.service:DetectorSettings",
    "ibvs": "services.ibvs.service:IbvsSettings",
    "recorder": "services.recorder.__main__:RecorderSettings",
    "viz": "services.viz.service:VizSettings",
}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "config",
        help="show the services' effective settings",
        description="Settings as the services resolve them.",
    )
    actions = p.add_subparsers(dest="config_action", metavar="ACTION", required=True)
    show = actions.add_parser(
        "show",
        help="print each service's effective settings and where each came from",
        description=__doc__.split("\n\n", 1)[1] if __doc__ else None,
    )
    show.add_argument(
        "--service",
        choices=sorted(SERVICE_SETTINGS),
        default=None,
        help="only this service (and accept its flags after the options)",
    )
    show.add_argument(
        "--settings",
        metavar="FILE",
        default=None,
        help="settings file (yaml/json); replaces $HELIPAD_SETTINGS",
    )
    show.add_argument(
        "--json", action="store_true", help="one JSON object: service -> setting -> {value, source}"
    )
    show.add_argument(
        "service_flags", nargs=argparse.REMAINDER, help="the service's own flags (with --service)"
    )
    p.set_defaults(func=run)


def settings_class(service: str) -> type[DataclassInstance]:
    module, name = SERVICE_SETTINGS[service].split(":")
    cls: type[DataclassInstance] = getattr(importlib.import_module(module), name)
    return cls


def explain(service: str, file: str | None, argv: list[str]) -> dict[str, dict[str, Any]]:
    """``{field: {"value": v, "source": s}}`` of one service (``ValueError`` when invalid)."""
    from services.common.settings import add_settings_args, explain_settings

    cls = settings_class(service)
    parser = argparse.ArgumentParser(
        prog=f"helipad config show --service {service}", add_help=False, exit_on_error=False
    )
    add_settings_args(parser, cls)
    try:
        ns, unknown = parser.parse_known_args(argv)
    except argparse.ArgumentError as exc:
        raise ValueError(str(exc)) from None
    if unknown:
        raise ValueError(f"unknown flag(s) for {service}: {' '.join(unknown)}")
    flags = {k: v for k, v in vars(ns).items() if k != "settings"}
    settings, sources = explain_settings(
        cls, service=service, file=file if ns.settings is None else ns.settings, flags=flags
    )
    values = asdict(settings)
    return {k: {"value": values[k], "source": sources[k]} for k in sources}


def run(args: argparse.Namespace) -> int:
    rest = [a for a in args.service_flags if a != "--"]
    if rest and args.service is None:
        print("helipad config show: service flags need --service S", file=sys.stderr)
        return 2
    services = [args.service] if args.service else list(SERVICE_SETTINGS)
    out: dict[str, Any] = {}
    failed = False
    for service in services:
        try:
            out[service] = explain(service, args.settings, rest)
        except ValueError as exc:
            print(f"helipad config show: {service}: {exc}", file=sys.stderr)
            failed = True
    if args.json:
        print(json.dumps(out, default=list))
    else:
        for service, table in out.items():
            print(f"[{service}]")
            width = max(len(k) for k in table)
            for key, item in table.items():
                print(f"  {key:<{width}}  {item['value']!r:<24}  {item['source']}")
    return 1 if failed else 0
