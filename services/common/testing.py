"""An in-memory :class:`~services.common.node.Node` for testing service logic without a bus.

Script what arrives, run the logic, read what it published::

    node = FakeNode("tracker")
    node.feed("camera/image", frame0).advance(1 / 30).feed("camera/image", frame1)
    node.set_alive("ibvs", True)
    run(node, TrackerSettings())          # returns when the script is used up
    tracks = node.published("track")      # decoded messages, in order

The script is played lazily, one item each time the logic waits for input
(``recv``, ``wait``, ``sleep``), so feeding then running behaves like messages
arriving while the service listens. Time only passes through :meth:`advance`
(``node.now_s()`` is the scripted clock, and a ``recv(timeout_s)`` that runs
into an ``advance`` times out); when the script is exhausted the node stops and
the logic's loop ends. Messages go through the real codec both ways, so bytes
that do not decode are counted and logged exactly as on the bus.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

from schemas import Message, decode, encode
from schemas.keys import key_expr, spec_for
from services.common.channels import Channel, Inbox
from services.common.node import AliveWatch, Node, RawSample

M = TypeVar("M", bound=Message)


@dataclass(frozen=True)
class _Feed:
    key: str
    payload: bytes


@dataclass(frozen=True)
class _Advance:
    dt_s: float


@dataclass(frozen=True)
class _Alive:
    service: str
    alive: bool


_Item = _Feed | _Advance | _Alive


class _ScriptedInbox(Inbox):
    """An inbox whose waits play the script instead of sleeping."""

    def __init__(self, node: FakeNode) -> None:
        super().__init__()
        self._node = node

    def wait_for(self, predicate: Callable[[], bool], timeout_s: float | None) -> bool:
        node = self._node
        deadline = None if timeout_s is None else node.now_s() + max(0.0, timeout_s)
        while True:
            if predicate():
                return True
            if self.stopping:
                return False
            if deadline is not None and node.now_s() >= deadline:
                return False
            if not node._play_one(deadline):
                node.stop("script finished")
                return predicate()


class FakeNode(Node):
    """A scripted, in-memory node: same API as the Zenoh one, no Zenoh.

    Parameters
    ----------
    service : str
        Service name (its liveliness key is computed, nothing is declared).
    vehicle : str
        Vehicle chunk of the keys.
    start_s : float
        Initial value of the scripted clock.
    """

    def __init__(self, service: str = "test", vehicle: str = "bebop1", *, start_s: float = 0.0):
        self._now_s = float(start_s)
        super().__init__(service, vehicle, inbox=None)
        self.inbox = _ScriptedInbox(self)
        self._script: deque[_Item] = deque()
        self._subscribers: list[tuple[str, Channel[RawSample]]] = []
        self._alive_watches: list[AliveWatch] = []
        self._alive_state: dict[str, bool] = {}
        self._sent: dict[str, list[bytes]] = {}

    # -- scripting --------------------------------------------------------------

    def feed(self, name: str, msg: Message | bytes) -> FakeNode:
        """Queue a message (encoded with the codec) or raw bytes on key ``name`` of the table."""
        return self.feed_key(key_expr(name, self.vehicle), msg)

    def feed_key(self, key: str, msg: Message | bytes) -> FakeNode:
        """Queue a message or raw bytes on a full key (``helipad/<vehicle>/...``)."""
        if isinstance(msg, Message):
            payload = encode(msg)
        elif isinstance(msg, bytes | bytearray | memoryview):
            payload = bytes(msg)
        else:
            raise TypeError(f"msg: expected a schemas message or bytes, got {type(msg).__name__}")
        self._script.append(_Feed(key, payload))
        return self

    def advance(self, dt_s: float) -> FakeNode:
        """Queue the passing of ``dt_s`` seconds of (scripted) time."""
        if not dt_s >= 0:
            raise ValueError(f"dt_s: must be >= 0, got {dt_s!r}")
        self._script.append(_Advance(float(dt_s)))
        return self

    def set_alive(self, service: str, alive: bool) -> FakeNode:
        """Queue a liveliness change of ``service`` (its token appearing or vanishing)."""
        self._script.append(_Alive(service, bool(alive)))
        return self

    @property
    def script_left(self) -> int:
        """Scripted items not yet played."""
        return len(self._script)

    # -- inspection ---------------------------------------------------------------

    def published_raw(self, name: str) -> list[bytes]:
        """Payloads published on key ``name`` of the table, in order."""
        return list(self._sent.get(key_expr(name, self.vehicle), []))

    def published(self, name: str) -> list[Any]:
        """Messages published on key ``name``, decoded back with the codec, in order."""
        msg_type = spec_for(name).msg_type
        return [decode(p, msg_type) for p in self.published_raw(name)]

    def now_s(self) -> float:
        return self._now_s

    def time_ns(self) -> int:
        """The scripted clock in nanoseconds (receive time of raw samples)."""
        return round(self._now_s * 1e9)

    # -- transport ------------------------------------------------------------------

    def _declare_publisher(self, key: str) -> Callable[[bytes], None]:
        sent = self._sent.setdefault(key, [])

        def send(payload: bytes) -> None:
            sent.append(payload)
            self._deliver(key, payload)  # Zenoh delivers to local subscribers too

        return send

    def _declare_subscriber(self, key: str, channel: Channel[RawSample]) -> None:
        self._subscribers.append((key, channel))

    def _declare_alive_token(self) -> None:
        pass  # nothing to declare in memory; ``announced`` records that it happened

    def _declare_alive_watch(self, watch: AliveWatch) -> None:
        self._alive_watches.append(watch)
        if self._alive_state.get(watch.service):
            watch._set(True)  # like history=True: an existing token is reported at once

    def _deliver(self, key: str, payload: bytes) -> None:
        for pattern, channel in self._subscribers:
            if key_matches(pattern, key):
                channel.push(RawSample(key, payload, self.time_ns()))

    def _play_one(self, deadline_s: float | None) -> bool:
        """Play the next script item; False when the script is exhausted."""
        if not self._script:
            return False
        item = self._script.popleft()
        if isinstance(item, _Feed):
            self._deliver(item.key, item.payload)
        elif isinstance(item, _Alive):
            self._alive_state[item.service] = item.alive
            for watch in self._alive_watches:
                if watch.service == item.service:
                    watch._set(item.alive)
        else:
            target = self._now_s + item.dt_s
            if deadline_s is not None and target > deadline_s:
                # The waiter times out first: the rest of this interval stays queued.
                self._script.appendleft(_Advance(target - deadline_s))
                target = deadline_s
            self._now_s = target
            self.inbox.notify()
        return True


def key_matches(pattern: str, key: str) -> bool:
    """Whether Zenoh key expression ``pattern`` (``*`` one chunk, ``**`` any) matches ``key``."""
    return _match(pattern.split("/"), key.split("/"))


def _match(pattern: list[str], key: list[str]) -> bool:
    if not pattern:
        return not key
    head, rest = pattern[0], pattern[1:]
    if head == "**":
        return any(_match(rest, key[i:]) for i in range(len(key) + 1))
    if not key:
        return False
    if head != "*" and head != key[0]:
        return False
    return _match(rest, key[1:])
