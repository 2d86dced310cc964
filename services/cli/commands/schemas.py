"""``helipad schemas``: the JSON Schemas of the wire messages, and the key table."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any


def register(sub: argparse._SubParsersAction) -> None:
    from schemas.keys import DEFAULT_VEHICLE

    p = sub.add_parser(
        "schemas",
        help="print the JSON Schemas of the wire messages (or the key table with --keys)",
        description="Print the JSON Schema (draft 2020-12) of every wire message as one JSON "
        "object keyed by schema name, or of one message when NAME is given.",
    )
    p.add_argument(
        "name",
        nargs="?",
        metavar="NAME",
        help="one message: schema name (helipad.Track), class name (Track) or key (track)",
    )
    p.add_argument("--json", action="store_true", help="compact JSON on one line")
    p.add_argument("--keys", action="store_true", help="print the key-expression table instead")
    p.add_argument(
        "--vehicle", default=DEFAULT_VEHICLE, help=f"vehicle for --keys (default {DEFAULT_VEHICLE})"
    )
    p.set_defaults(func=run)


def _resolve(name: str) -> type | None:
    from schemas import BY_SCHEMA, MESSAGE_TYPES
    from schemas.keys import KEYS

    if name in BY_SCHEMA:
        return BY_SCHEMA[name]
    for t in MESSAGE_TYPES:
        if t.__name__ == name:
            return t
    for spec in KEYS:
        if spec.name == name:
            return spec.msg_type
    return None


def _key_rows(vehicle: str) -> list[dict[str, Any]]:
    from schemas.keys import KEYS, key_expr

    return [
        {
            "key": key_expr(spec.name, vehicle),
            "schema": spec.msg_type.SCHEMA,
            "version": spec.msg_type.VERSION,
            "rate_hz": spec.rate_hz,
            "recorded": spec.recorded,
            "crosses_link": spec.crosses_link,
            "description": spec.description,
        }
        for spec in KEYS
    ]


def run(args: argparse.Namespace) -> int:
    from schemas import MESSAGE_TYPES, jsonschema_for
    from schemas.keys import check_name

    indent = None if args.json else 2
    if args.keys:
        try:
            rows = _key_rows(check_name(args.vehicle))
        except ValueError as exc:
            print(f"helipad schemas: {exc}", file=sys.stderr)
            return 2
        if args.json:
            print(json.dumps(rows))
        else:
            for r in rows:
                flags = ("rec " if r["recorded"] else "    ") + (
                    "link" if r["crosses_link"] else ""
                )
                print(f"{r['key']:<36} {r['schema']:<24} {r['rate_hz']:>5.1f} Hz  {flags}")
        return 0
    if args.name is not None:
        msg_type = _resolve(args.name)
        if msg_type is None:
            known = ", ".join(t.SCHEMA for t in MESSAGE_TYPES)
            print(
                f"helipad schemas: unknown message {args.name!r}; known: {known}", file=sys.stderr
            )
            return 2
        print(json.dumps(jsonschema_for(msg_type), indent=indent))
        return 0
    print(json.dumps({t.SCHEMA: jsonschema_for(t) for t in MESSAGE_TYPES}, indent=indent))
    return 0
