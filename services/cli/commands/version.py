"""``helipad version``."""

from __future__ import annotations

import argparse
import json


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("version", help="print the versions of helipad and its key dependencies")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import importlib.metadata as md

    import helipad

    versions: dict[str, str | None] = {"helipad": helipad.__version__}
    for dist in ("eclipse-zenoh", "opencv-python-headless", "numpy", "msgpack", "mcap"):
        try:
            versions[dist] = md.version(dist)
        except md.PackageNotFoundError:
            versions[dist] = None
    if args.json:
        print(json.dumps(versions))
    else:
        for name, ver in versions.items():
            print(f"{name} {ver}")
    return 0
