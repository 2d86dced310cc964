"""``helipad bench NAME``: benchmarks that print their figures.

Each module in ``services/bench/`` exposing ``register(subparsers)`` adds one
benchmark. ``helipad bench all`` runs every one in turn. Benchmarks never
assert on speed.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import platform

from services import bench as bench_pkg


def machine_line() -> str:
    """One line naming the machine the figures were taken on."""
    import os

    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return (
        f"{model}, {platform.machine()}, {os.cpu_count()} cores, "
        f"{platform.python_implementation()} {platform.python_version()}"
    )


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="run a benchmark and print median/p95 figures")
    bsub = p.add_subparsers(dest="bench", metavar="BENCH", required=True)
    modules = []
    for info in sorted(pkgutil.iter_modules(bench_pkg.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"{bench_pkg.__name__}.{info.name}")
        if not hasattr(module, "register"):
            continue  # a helper of the benchmarks (the link relay), not one itself
        module.register(bsub)
        modules.append(module)
    pa = bsub.add_parser("all", help="run every benchmark with its defaults")
    pa.set_defaults(func=lambda args: _run_all(bsub, modules))


def _run_all(bsub: argparse._SubParsersAction, modules: list) -> int:
    status = 0
    for name, parser in bsub.choices.items():
        if name == "all":
            continue
        print(f"== bench {name}", flush=True)
        args = parser.parse_args([])
        status |= int(args.func(args) or 0)
    return status
