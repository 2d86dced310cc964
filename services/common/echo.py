"""``python -m services.common.echo``: a tiny service that echoes every key back.

It listens on every key of the table under ``--vehicle`` and republishes each
message on the same key under ``--reply-vehicle``. Typed mode (default) decodes
each payload with the codec and re-encodes it, so a round trip through it
exercises the whole typed path of the runner (decode errors are counted and
logged, the echo keeps serving); ``--raw`` forwards the bytes untouched, to
measure Zenoh alone. Used by the integration tests and ``helipad bench zenoh``;
it is a real service on the shared runner, not a stand-in for one.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from schemas import HoverCommand
from schemas.keys import KEYS, key_expr
from services.common.node import Node, Publisher
from services.common.runner import run_service
from services.common.settings import ServiceSettings

SERVICE = "echo"


@dataclass(frozen=True)
class EchoSettings(ServiceSettings):
    """Settings of the echo service.

    Attributes
    ----------
    reply_vehicle : str
        Vehicle chunk the echoes are published under; empty means ``<vehicle>-echo``.
    raw : bool
        Forward payloads without decoding them.
    depth : int
        FIFO depth per key (the echo must not drop a burst of test messages).
    """

    reply_vehicle: str = ""
    raw: bool = False
    depth: int = 64

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.depth < 1:
            raise ValueError(f"depth: must be >= 1, got {self.depth}")

    @property
    def reply_to(self) -> str:
        """The vehicle chunk echoes go to."""
        return self.reply_vehicle or f"{self.vehicle}-echo"


def run(node: Node, settings: EchoSettings) -> None:
    """Echo every key of the table from ``settings.vehicle`` to ``settings.reply_to``."""
    routes: list[tuple[Any, Publisher[Any]]] = []
    for spec in KEYS:
        pub: Publisher[Any] = node.publisher(spec.name, vehicle=settings.reply_to)
        if settings.raw:
            routes.append(
                (
                    node.subscribe_raw(
                        key_expr(spec.name, node.vehicle), depth=settings.depth, label=spec.name
                    ),
                    pub,
                )
            )
        else:
            routes.append((node.subscribe(spec.name, depth=settings.depth), pub))
    node.log.info("echoing %d keys from %s to %s", len(routes), node.vehicle, settings.reply_to)
    node.announce()  # subscribed: what is published from now on is echoed
    while node.ok():
        if not node.wait(timeout_s=0.5):
            continue
        for sub, pub in routes:
            while (item := sub.try_recv()) is not None:
                if settings.raw:
                    pub.put_raw(item.payload)
                else:
                    pub.put(item)


def wait_echo_ready(node: Node, vehicle: str, timeout_s: float = 10.0) -> None:
    """Probe the echo serving ``vehicle`` until it answers (its subscribers are declared).

    Its liveliness token appears before its subscribers do, so a probe is the only
    way to know a message sent now will be echoed.

    Raises
    ------
    RuntimeError
        If no echo comes back within ``timeout_s``.
    """
    probe = HoverCommand(stamp_ns=0, reason="probe")
    pub = node.publisher("cmd/hover", HoverCommand, vehicle=vehicle)
    sub = node.subscribe("cmd/hover", HoverCommand, vehicle=f"{vehicle}-echo", depth=64)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        pub.put(probe)
        if sub.recv(timeout_s=0.1) == probe:
            sub.drain()
            return
    raise RuntimeError(f"echo on {vehicle} did not answer within {timeout_s} s")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m services.common.echo``."""
    return run_service(
        SERVICE, run, EchoSettings, argv, description=__doc__, prog="python -m services.common.echo"
    )


if __name__ == "__main__":
    sys.exit(main())
