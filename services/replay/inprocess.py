"""In-process replay: each service's class fed its recorded inputs, lock-step, no bus.

Every replayed service (a row of ``schemas.io`` that publishes and has no clock of its
own) is built as ``Cls(node, settings)`` on a :class:`ReplayNode`, its settings resolved
as the live process resolves them (defaults < file < ``HELIPAD_<SERVICE>_*`` < flags), and
subscribed by the shared runner's :class:`~services.common.runner.Inputs`. Its recorded
inputs are then delivered one at a time, in the order the live service consumed them
(:mod:`services.replay.consumed`), each handed to its ``on_<input>`` method by the same
code the live runner uses, before the next is delivered: nothing is dropped, nothing
waits. Each service's thread reads the payloads it delivers as it goes
(:class:`~services.replay.recording.PayloadReader`), so the camera is never in memory
as a whole. Each service is replayed on the recorded outputs of the others (as openpilot's
process replay does), so a change shows in the service it is in.
"""

from __future__ import annotations

import importlib
import time
from collections import Counter
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

from schemas.io import service_io
from schemas.keys import key_expr
from services.common.runner import Inputs
from services.common.settings import resolve_settings
from services.common.testing import FakeNode
from services.replay.compare import Condensed, condense
from services.replay.consumed import service_feed
from services.replay.recording import REPLAYED, PayloadReader, Recorded, Recording


class ReplayNode(FakeNode):
    """A :class:`FakeNode` the replay delivers recorded messages to, one at a time.

    Its clock is the log time of the message being delivered; what the service
    publishes is kept (``published_raw``).
    """

    def deliver(self, message: Recorded, payload: bytes | None = None) -> None:
        """Put one recorded message (``payload``: its bytes, read by the caller) in the
        subscription of its key, at its log time."""
        self._now_s = message.log_time_ns / 1e9
        self._deliver(message.key_expr, message.payload if payload is None else payload)

    def drain(self, name: str) -> list[bytes]:
        """What was published on key ``name`` since the last drain, no longer kept by the
        node (a long replay keeps only what its caller keeps)."""
        sent = self._sent.get(key_expr(name, self.vehicle))  # FakeNode's record of puts
        if not sent:
            return []
        out = list(sent)
        sent.clear()
        return out


@dataclass
class ServiceReplay:
    """What one service was fed and published.

    Attributes
    ----------
    fed, not_consumed : Counter of str
        Inputs delivered per key; recorded inputs the live service never saw.
    outputs : dict of str to list of bytes (or Condensed)
        Payloads it published, per key of its row (condensed where large, when asked).
    wall_s : float
        Time spent in its handlers and the delivery.
    library_errors : int
        Unexpected library failures its handlers met (logged by the node).
    """

    name: str
    fed: Counter[str] = field(default_factory=Counter)
    not_consumed: Counter[str] = field(default_factory=Counter)
    outputs: dict[str, list[bytes | Condensed]] = field(default_factory=dict)
    wall_s: float = 0.0
    library_errors: int = 0


def service_class(name: str) -> tuple[type, type]:
    """The service class and its settings class, from ``<row module>.service``.

    The module names them ``<Something>Service`` and ``<Something>Settings``.
    """
    module = importlib.import_module(service_io(name).module + ".service")
    found: dict[str, type] = {}
    for attr, value in vars(module).items():
        if isinstance(value, type) and value.__module__ == module.__name__:
            for suffix in ("Service", "Settings"):
                if attr.endswith(suffix):
                    found[suffix] = value
    if set(found) != {"Service", "Settings"}:
        raise ValueError(f"{module.__name__}: no *Service and *Settings classes to replay")
    return found["Service"], found["Settings"]


class Harness:
    """One service built as the live process builds it, on a :class:`ReplayNode`.

    ``env`` and ``flags`` resolve its settings (defaults < file < env < flags); flags
    its settings do not have are left out (``pad`` is given to every service).

    Raises
    ------
    ValueError
        Settings that do not resolve (naming the source and the field).
    """

    def __init__(
        self,
        name: str,
        vehicle: str,
        *,
        env: Mapping[str, str] | None = None,
        flags: Mapping[str, Any] | None = None,
    ) -> None:
        self.io = service_io(name)
        cls, settings_cls = service_class(name)
        fields = getattr(settings_cls, "__dataclass_fields__", {})
        mine = {k: v for k, v in (flags or {}).items() if k in fields}
        self.settings: Any = resolve_settings(settings_cls, service=name, env=env, flags=mine)
        self.node = ReplayNode(name, vehicle)
        self.service = cls(self.node, self.settings)
        self.inputs = Inputs(self.node, self.service, self.io)
        self._taken = {key: 0 for key in self.io.outputs}

    @property
    def wanted(self) -> tuple[str, ...]:
        """The inputs its settings subscribe to."""
        return tuple(row.name for row, _, _ in self.inputs.entries)

    def handle(self, message: Recorded, payload: bytes | None = None) -> None:
        """Deliver one message and let the runner's code hand it to its handler."""
        self.node.deliver(message, payload)
        self.inputs.handle_pending()

    def dropped(self, key: str) -> int:
        """Messages of ``key`` its subscription replaced unread (none in lock-step replay)."""
        counters = self.node.counters().get(key)
        return 0 if counters is None else counters.dropped

    def take(self) -> list[tuple[str, bytes]]:
        """What it published since the last call, as ``(key name, payload)``."""
        out = []
        for key in self.io.outputs:
            sent = self.node.published_raw(key)
            out += [(key, p) for p in sent[self._taken[key] :]]
            self._taken[key] = len(sent)
        return out


def replay_service(
    recording: Recording,
    name: str,
    *,
    env: Mapping[str, str] | None = None,
    flags: Mapping[str, Any] | None = None,
    condensed: bool = False,
) -> ServiceReplay:
    """Feed one service its recorded inputs (see the module docstring); ``condensed``:
    keep its large outputs (search JPEGs) condensed as they come (``compare.condense``)."""
    harness = Harness(name, recording.vehicle, env=env, flags=flags)
    feed = service_feed(recording, name, harness.wanted)
    out = ServiceReplay(name, not_consumed=feed.not_consumed)
    out.outputs = {key: [] for key in harness.io.outputs}

    def keep() -> None:
        for key, kept in out.outputs.items():
            kept += [condense(key, p) for p in harness.node.drain(key)]

    start = time.perf_counter()
    with PayloadReader() as reader:  # this thread's: frames read as they are delivered
        for message in feed.messages:
            harness.handle(message, reader.payload(message))
            out.fed[message.name] += 1
            if condensed:
                keep()
    close = getattr(harness.service, "close", None)
    if callable(close):  # as the runner does when the live service stops
        close()
    out.wall_s = time.perf_counter() - start
    if condensed:
        keep()
    else:
        out.outputs = {key: list(harness.node.published_raw(key)) for key in out.outputs}
    out.library_errors = harness.node.library_errors
    return out


def replay_in_process(
    recording: Recording,
    services: tuple[str, ...] = REPLAYED,
    *,
    env: Mapping[str, str] | None = None,
    flags: Mapping[str, Any] | None = None,
    condensed: bool = False,
) -> list[ServiceReplay]:
    """Replay every service of ``services`` that has an input in the recording.

    ``flags`` are given to every service whose settings have the field (``pad``). The
    services share nothing, so each runs on a thread of its own: their image work
    (OpenCV releases the GIL) overlaps, and each one's outputs stay what they are.
    ``condensed``: see :func:`replay_service`.
    """
    names = recording.names()
    chosen = [name for name in services if any(i.name in names for i in service_io(name).inputs)]

    def one(name: str) -> ServiceReplay:
        return replay_service(recording, name, env=env, flags=flags, condensed=condensed)

    with ThreadPoolExecutor(max_workers=max(1, len(chosen)), thread_name_prefix="replay") as pool:
        return list(pool.map(one, chosen))
