"""The node API a service's logic is written against, independent of the transport.

A service is a class built as ``Cls(node, settings)``: its constructor declares its
publishers, its ``on_<input>`` methods take decoded messages, and the shared runner
(:func:`services.common.runner.serve`) subscribes it per its row of :mod:`schemas.io`
and hands it what arrives::

    class TrackerService:
        IO = service_io("tracker")

        def __init__(self, node: Node, settings: TrackerSettings) -> None:
            self._pub_track = node.publisher("track", Track)

        def on_camera_image(self, frame: CameraImage) -> None:
            ...
            self._pub_track.put(track)

Tools (the command line, benchmarks) use the same node directly: ``subscribe``,
``recv``/``drain``, ``publisher``. Liveliness is declared only by :meth:`Node.announce`,
when the service is ready.

Two transports implement it: :class:`services.common.runner.ZenohNode` (real
Zenoh) and :class:`services.common.testing.FakeNode` (in memory, scripted). Keys
come from the table in :mod:`schemas.keys`, never from string literals; messages
go through :func:`schemas.encode` / :func:`schemas.decode` on both transports. A
payload that does not decode is dropped, counted per key and logged
(rate-limited); the service keeps serving.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Generic, TypeVar, overload

from schemas import DecodeError, Message, decode, encode
from schemas.keys import alive_key, key_expr, spec_for
from services.common.channels import Channel, Inbox, KeyCounters

M = TypeVar("M", bound=Message)
T = TypeVar("T")

#: Depth of a latest-value subscription (``RingChannel(1)`` semantics).
LATEST = 1


@dataclass(frozen=True)
class RawSample:
    """One received payload, undecoded: the full key it arrived on, its bytes, and when it
    arrived (``Node.time_ns`` at receipt: the recorder's log time)."""

    key_expr: str
    payload: bytes
    received_ns: int = 0


class RateLimitedLog:
    """Log a recurring problem at most once per ``period_s`` per topic.

    The first occurrence is logged at once; later ones within the period are
    counted and reported with the next line that gets through, so a flood of
    garbage costs one log line every few seconds, not one per sample.
    """

    def __init__(
        self,
        logger: logging.Logger,
        period_s: float = 5.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._logger = logger
        self._period_s = period_s
        self._clock = clock
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}
        self._lock = threading.Lock()

    def warning(self, topic: str, message: str) -> bool:
        """Log ``message`` under ``topic`` unless one was logged less than a period ago.

        Returns True when the line was emitted.
        """
        now = self._clock()
        with self._lock:
            last = self._last.get(topic)
            if last is not None and now - last < self._period_s:
                self._suppressed[topic] = self._suppressed.get(topic, 0) + 1
                return False
            suppressed = self._suppressed.pop(topic, 0)
            self._last[topic] = now
        extra = f" ({suppressed} similar suppressed)" if suppressed else ""
        self._logger.warning("%s%s", message, extra)
        return True


class _Receiver(Generic[T]):
    """What typed and raw subscriptions share: a channel and the wait on it."""

    def __init__(self, node: Node, name: str, key: str, channel: Channel[RawSample]) -> None:
        self.name = name
        self.key_expr = key
        self._node = node
        self._channel = channel

    @property
    def pending(self) -> int:
        """Samples waiting to be received."""
        return len(self._channel)

    @property
    def counters(self) -> KeyCounters:
        """This key's counters (received, dropped, undecodable)."""
        return self._channel.counters

    def _convert(self, sample: RawSample) -> T | None:
        raise NotImplementedError

    def try_recv(self) -> T | None:
        """The next message if one is pending, else None; never blocks.

        Undecodable payloads met on the way are counted, logged and skipped.
        """
        while True:
            sample = self._channel.pop()
            if sample is None:
                return None
            msg = self._convert(sample)
            if msg is not None:
                return msg

    def recv(self, timeout_s: float | None = None) -> T | None:
        """Wait for the next message, at most ``timeout_s`` seconds (None: until stop).

        Returns None on timeout or when the node is stopping. Undecodable payloads
        are counted, logged and skipped: the wait goes on for a valid one.
        """
        deadline = None if timeout_s is None else self._node.now_s() + timeout_s
        while True:
            msg = self.try_recv()
            if msg is not None:
                return msg
            remaining = None if deadline is None else deadline - self._node.now_s()
            if remaining is not None and remaining <= 0:
                return None
            if not self._node.inbox.wait_for(lambda: len(self._channel) > 0, remaining):
                return None

    def drain(self) -> list[T]:
        """Every pending valid message, oldest first (never blocks)."""
        out: list[T] = []
        while (msg := self.try_recv()) is not None:
            out.append(msg)
        return out

    def close(self) -> None:
        """Accept nothing more; what is pending can still be received."""
        self._channel.close()


class Subscription(_Receiver[M]):
    """Typed receive on one key of the table: decoded messages of one type."""

    def __init__(
        self, node: Node, name: str, key: str, msg_type: type[M], channel: Channel[RawSample]
    ) -> None:
        super().__init__(node, name, key, channel)
        self.msg_type = msg_type

    def _convert(self, sample: RawSample) -> M | None:
        try:
            return decode(sample.payload, self.msg_type)
        except DecodeError as exc:
            self._node._count_undecodable(self.name, sample, exc)
            return None


class RawSubscription(_Receiver[RawSample]):
    """Undecoded receive on any key expression (for tools: recorder, echo, bridges)."""

    def _convert(self, sample: RawSample) -> RawSample | None:
        return sample


class Publisher(Generic[M]):
    """Typed publish on one key of the table: ``put(msg)`` encodes with the codec."""

    def __init__(
        self,
        name: str,
        key: str,
        msg_type: type[M],
        send: Callable[[bytes], None],
        counters: KeyCounters,
    ) -> None:
        self.name = name
        self.key_expr = key
        self.msg_type = msg_type
        self._send = send
        self._counters = counters

    def put(self, msg: M) -> None:
        """Encode ``msg`` and publish it.

        Raises
        ------
        TypeError
            If ``msg`` is not of the key's message type (a programming error).
        """
        if type(msg) is not self.msg_type:
            raise TypeError(
                f"msg: key {self.name!r} carries {self.msg_type.__name__}, got {type(msg).__name__}"
            )
        self.put_raw(encode(msg))

    def put_raw(self, payload: bytes) -> None:
        """Publish bytes as they are (forwarding, or tests injecting garbage)."""
        if not isinstance(payload, bytes | bytearray | memoryview):
            raise TypeError(f"payload: expected bytes, got {type(payload).__name__}")
        self._send(bytes(payload))
        self._counters.published += 1


class AliveWatch:
    """The liveliness of another service, as last heard.

    ``alive`` is False until the service's token is seen. ``on_change`` runs on a
    transport thread: it must be quick and must not call Zenoh (put into a queue,
    set a flag); the node's waiters are woken on every change anyway.
    """

    def __init__(
        self,
        service: str,
        key: str,
        inbox: Inbox,
        on_change: Callable[[bool], None] | None,
        clock: Callable[[], float],
    ) -> None:
        self.service = service
        self.key_expr = key
        self.alive = False
        self.changes = 0
        self.changed_at_s: float | None = None
        self._inbox = inbox
        self._on_change = on_change
        self._clock = clock

    def _set(self, alive: bool) -> None:
        if alive == self.alive:
            return
        self.alive = alive
        self.changes += 1
        self.changed_at_s = self._clock()
        if self._on_change is not None:
            self._on_change(alive)
        self._inbox.notify()

    def __bool__(self) -> bool:
        return self.alive


class Node:
    """Pub/sub for one service on one vehicle; subclasses supply the transport.

    Parameters
    ----------
    service : str
        Service name (``"tracker"``): the liveliness token is
        ``helipad/<vehicle>/alive/<service>``.
    vehicle : str
        The ``<vehicle>`` chunk of every key.
    """

    def __init__(self, service: str, vehicle: str, inbox: Inbox | None = None) -> None:
        self.service = service
        self.vehicle = vehicle
        self.alive_key = alive_key(vehicle, service)  # validates both names
        self.inbox = inbox if inbox is not None else Inbox()
        self.log = logging.getLogger(f"helipad.{service}")
        self._rate_log = RateLimitedLog(self.log, clock=self.now_s)
        self.library_errors = 0
        self._counters: dict[str, KeyCounters] = {}
        self._counters_lock = threading.Lock()
        self._publishers: dict[str, Publisher[Any]] = {}
        self._receivers: list[_Receiver[Any]] = []
        self._watches: list[AliveWatch] = []
        self.stop_reason: str | None = None
        self.announced = False

    # -- the API services use ---------------------------------------------------

    @overload
    def publisher(
        self, name: str, msg_type: type[M], *, vehicle: str | None = None
    ) -> Publisher[M]: ...
    @overload
    def publisher(
        self, name: str, msg_type: None = None, *, vehicle: str | None = None
    ) -> Publisher[Any]: ...
    def publisher(
        self, name: str, msg_type: type[M] | None = None, *, vehicle: str | None = None
    ) -> Publisher[Any]:
        """The publisher for key ``name`` of the table (declared once, then reused).

        ``msg_type``, when given, must be the key's type (checked, and it types the
        returned publisher for mypy). ``vehicle`` publishes under another vehicle
        than the node's (a ground station serving several drones).
        """
        spec = spec_for(name)
        self._check_type(name, spec.msg_type, msg_type)
        key = key_expr(name, vehicle or self.vehicle)
        label = self._label(name, vehicle)
        pub = self._publishers.get(key)
        if pub is None:
            pub = Publisher(
                name, key, spec.msg_type, self._declare_publisher(key), self._key(label)
            )
            self._publishers[key] = pub
        return pub

    @overload
    def subscribe(
        self, name: str, msg_type: type[M], *, depth: int = LATEST, vehicle: str | None = None
    ) -> Subscription[M]: ...
    @overload
    def subscribe(
        self, name: str, msg_type: None = None, *, depth: int = LATEST, vehicle: str | None = None
    ) -> Subscription[Any]: ...
    def subscribe(
        self,
        name: str,
        msg_type: type[M] | None = None,
        *,
        depth: int = LATEST,
        vehicle: str | None = None,
    ) -> Subscription[Any]:
        """Typed subscription to key ``name`` of the table.

        Parameters
        ----------
        name : str
            Key name, e.g. ``"camera/image"``.
        msg_type : type or None
            Expected message type (checked against the table).
        depth : int
            1 (default): keep the newest message only, older unread ones are
            dropped and counted. N > 1: bounded FIFO, the oldest is dropped when full.
            0: unbounded, never drops (``schemas.io.UNBOUNDED``).
        vehicle : str or None
            Another vehicle than the node's.
        """
        spec = spec_for(name)
        self._check_type(name, spec.msg_type, msg_type)
        key = key_expr(name, vehicle or self.vehicle)
        channel: Channel[RawSample] = Channel(
            self.inbox, depth, self._key(self._label(name, vehicle))
        )
        sub: Subscription[Any] = Subscription(self, name, key, spec.msg_type, channel)
        self._declare_subscriber(key, channel)
        self._receivers.append(sub)
        return sub

    def subscribe_raw(
        self, key: str | Sequence[str], *, depth: int = LATEST, label: str | None = None
    ) -> RawSubscription:
        """Undecoded subscription to any key expression (wildcards allowed), or to several
        (disjoint ones: a sample two of them match arrives twice) in one queue, in the
        order they arrive.

        ``label`` names its counters in the status line (default: the key).
        """
        keys = (key,) if isinstance(key, str) else tuple(key)
        name = label or ",".join(keys)
        channel: Channel[RawSample] = Channel(self.inbox, depth, self._key(name))
        sub = RawSubscription(self, name, ",".join(keys), channel)
        for k in keys:
            self._declare_subscriber(k, channel)
        self._receivers.append(sub)
        return sub

    def watch_alive(
        self, service: str, on_change: Callable[[bool], None] | None = None
    ) -> AliveWatch:
        """Follow another service's liveliness token on this vehicle."""
        watch = AliveWatch(
            service, alive_key(self.vehicle, service), self.inbox, on_change, self.now_s
        )
        self._declare_alive_watch(watch)
        self._watches.append(watch)
        return watch

    def announce(self) -> None:
        """Declare this service's liveliness token, once (later calls do nothing).

        Call it when the service is ready: built and subscribed, so a peer that sees
        the token knows that messages it sends from now on are heard (the shared
        runner's ``serve`` does, after the constructor and the subscriptions).
        """
        if not self.announced:
            self.announced = True
            self._declare_alive_token()

    def ok(self) -> bool:
        """True until the node is asked to stop (signal, ``stop()``, end of script)."""
        return not self.inbox.stopping

    def stop(self, reason: str = "stop requested") -> None:
        """Ask the service loop to end; wakes every waiter. Safe from any thread."""
        self.request_stop(reason)
        self.inbox.notify()

    def request_stop(self, reason: str = "stop requested") -> None:
        """Ask the loop to end without taking any lock (safe in a signal handler).

        Waiters notice within :data:`services.common.channels.WAIT_SLICE_S`.
        """
        if self.stop_reason is None:
            self.stop_reason = reason
        self.inbox.stopping = True

    def wait(self, timeout_s: float | None) -> bool:
        """Wait until some subscription has a pending sample or a liveliness watch changed.

        Returns False on timeout or stop. Pending samples count even if they arrived
        before the call, so ``drain everything; wait`` never misses one.
        """
        start = self.inbox.version
        return self.inbox.wait_for(
            lambda: self.inbox.version != start or any(r.pending for r in self._receivers),
            timeout_s,
        )

    def pending(self) -> int:
        """Samples received and not yet taken, over every subscription (a backlog)."""
        return sum(r.pending for r in self._receivers)

    def sleep(self, duration_s: float) -> bool:
        """Sleep ``duration_s`` unless stopped first; returns ``ok()``."""
        self.inbox.wait_for(lambda: False, duration_s)
        return self.ok()

    def now_s(self) -> float:
        """Monotonic seconds, for rate limits and watchdogs (not for message stamps)."""
        return time.monotonic()

    def time_ns(self) -> int:
        """Wall-clock nanoseconds: the receive time stamped on raw samples."""
        return time.time_ns()

    # -- counters and status ------------------------------------------------------

    def counters(self) -> dict[str, KeyCounters]:
        """Per key name: a copy of its counters."""
        with self._counters_lock:
            return {name: KeyCounters(**vars(c)) for name, c in self._counters.items()}

    def totals(self) -> KeyCounters:
        """Counters summed over every key."""
        total = KeyCounters()
        for c in self.counters().values():
            total.received += c.received
            total.dropped += c.dropped
            total.undecodable += c.undecodable
            total.published += c.published
        return total

    def library_error(self, what: str) -> None:
        """Count and log (rate-limited, with the traceback) an unexpected library failure.

        Call it from an ``except Exception`` around the one library call of a loop step:
        a bug met on one odd frame must cost that frame, not the whole service.
        """
        import traceback

        self.library_errors += 1
        self._rate_log.warning(
            f"library:{what}",
            f"{what} failed unexpectedly [{self.library_errors} so far]:\n"
            + traceback.format_exc().rstrip(),
        )

    def status_line(self) -> str:
        """One line for the periodic status log: counters per key, totals, watches."""
        parts = []
        for name, c in sorted(self.counters().items()):
            if c.received or c.undecodable or c.dropped:
                parts.append(
                    f"rx {name}={c.received} dropped={c.dropped} undecodable={c.undecodable}"
                )
            if c.published:
                parts.append(f"tx {name}={c.published}")
        t = self.totals()
        parts.append(
            f"total received={t.received} published={t.published} "
            f"dropped={t.dropped} undecodable={t.undecodable}"
        )
        if self.library_errors:
            parts.append(f"library_errors={self.library_errors}")
        for w in self._watches:
            parts.append(f"alive {w.service}={'yes' if w.alive else 'no'}")
        return f"status {self.service}@{self.vehicle}: " + "; ".join(parts)

    # -- for transports -------------------------------------------------------------

    def _label(self, name: str, vehicle: str | None) -> str:
        return name if vehicle is None or vehicle == self.vehicle else f"{vehicle}:{name}"

    def _key(self, name: str) -> KeyCounters:
        with self._counters_lock:
            return self._counters.setdefault(name, KeyCounters())

    def _count_undecodable(self, name: str, sample: RawSample, exc: DecodeError) -> None:
        counters = self._key(name)
        counters.undecodable += 1
        self._rate_log.warning(
            f"undecodable:{name}",
            f"dropped undecodable message on {sample.key_expr} ({len(sample.payload)} bytes): "
            f"{exc} [undecodable on {name}: {counters.undecodable}]",
        )

    @staticmethod
    def _check_type(name: str, expected: type, given: type | None) -> None:
        if given is not None and given is not expected:
            raise ValueError(
                f"msg_type: key {name!r} carries {expected.__name__}, not {given.__name__}"
            )

    def _declare_publisher(self, key: str) -> Callable[[bytes], None]:
        raise NotImplementedError

    def _declare_subscriber(self, key: str, channel: Channel[RawSample]) -> None:
        raise NotImplementedError

    def _declare_alive_watch(self, watch: AliveWatch) -> None:
        raise NotImplementedError

    def _declare_alive_token(self) -> None:
        raise NotImplementedError
