"""Bounded receive channels that never block the transport.

A transport callback (a Zenoh subscriber callback, or the test double) only ever
``push``es into a :class:`Channel`; the service thread pops. A channel of depth 1
keeps the newest sample only (the semantics of ``zenoh.handlers.RingChannel(1)``:
a slow consumer sees the latest frame, never a growing queue); a deeper one is a
bounded FIFO that drops its oldest entry when full. Unlike Zenoh's own
``FifoChannel`` it never blocks Zenoh, and unlike Zenoh's ring it counts what it
drops, so the status line can say how many frames a service missed.

All channels of one node share an :class:`Inbox` (one condition variable), so
the service can wait for "anything new" across all its inputs.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

T = TypeVar("T")

#: Longest single wait, in seconds: a stop request set from a signal handler (which
#: must not take locks) is noticed within this time even if nothing wakes the waiter.
WAIT_SLICE_S = 0.05


@dataclass
class KeyCounters:
    """What happened on one key: samples received, dropped unread, undecodable, published."""

    received: int = 0
    dropped: int = 0
    undecodable: int = 0
    published: int = 0


class Inbox:
    """The condition variable and stop flag shared by all channels of one node."""

    def __init__(self) -> None:
        self.cond = threading.Condition(threading.RLock())
        self.version = 0  # bumped on every push and state change: "something new"
        # A plain attribute, so a signal handler can set it without taking a lock.
        self.stopping = False

    def notify(self) -> None:
        """Wake every waiter (after a push, a liveliness change or a stop)."""
        with self.cond:
            self.version += 1
            self.cond.notify_all()

    def wait_for(self, predicate: Callable[[], bool], timeout_s: float | None) -> bool:
        """Wait until ``predicate()`` holds, the node stops, or ``timeout_s`` passes.

        Returns the final value of ``predicate()``. ``timeout_s`` None waits until
        the predicate holds or the node stops.
        """
        deadline = None if timeout_s is None else time.monotonic() + max(0.0, timeout_s)
        with self.cond:
            while True:
                if predicate():
                    return True
                if self.stopping:
                    return False
                slice_s = WAIT_SLICE_S
                if deadline is not None:
                    remaining = deadline - time.monotonic()
                    if remaining <= 0:
                        return False
                    slice_s = min(slice_s, remaining)
                self.cond.wait(slice_s)


class Channel(Generic[T]):
    """A bounded queue, depth 1 = latest value only; full = drop the oldest (counted).

    Parameters
    ----------
    inbox : Inbox
        The node's shared inbox (lock, wake-ups, stop flag).
    depth : int
        Capacity, >= 1; 0 for unbounded (never drops: the recorder's input).
    counters : KeyCounters
        Where ``received`` and ``dropped`` are counted.
    """

    def __init__(self, inbox: Inbox, depth: int, counters: KeyCounters) -> None:
        if not isinstance(depth, int) or isinstance(depth, bool) or depth < 0:
            raise ValueError(f"depth: must be an int >= 0 (0: unbounded), got {depth!r}")
        self.depth = depth
        self.counters = counters
        self._inbox = inbox
        self._items: deque[T] = deque()
        self.closed = False

    def push(self, item: T) -> None:
        """Add ``item``; never blocks beyond the inbox lock. Called from transport threads."""
        with self._inbox.cond:
            if self.closed:
                return
            self.counters.received += 1
            if self.depth and len(self._items) >= self.depth:
                self._items.popleft()
                self.counters.dropped += 1
            self._items.append(item)
            self._inbox.version += 1
            self._inbox.cond.notify_all()

    def pop(self) -> T | None:
        """The oldest pending item, or None when empty (never blocks)."""
        with self._inbox.cond:
            return self._items.popleft() if self._items else None

    def __len__(self) -> int:
        with self._inbox.cond:
            return len(self._items)

    def close(self) -> None:
        """Stop accepting items (late transport callbacks after undeclare are ignored)."""
        with self._inbox.cond:
            self.closed = True
