"""Time for tests: a clock the test steps, and a bounded wait for threaded code.

Unit tests step time (``SteppedClock``, ``SteppedStop``) and assert exact counts and
instants. Where a test is about threads or sockets, ``wait_for`` polls a condition with
a generous deadline: it never asserts how fast something happened, only that it did.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


class SteppedClock:
    """Monotonic seconds that move only when the test says (``advance`` or ``t_s``).

    ``per_read_s`` moves it on at every read (``clock()`` or ``clock.ns()``): work
    between two reads, such as a render, then takes time as it does on the real clock.
    """

    def __init__(self, t_s: float = 0.0, per_read_s: float = 0.0) -> None:
        self.t_s = t_s
        self.per_read_s = per_read_s

    def __call__(self) -> float:
        self.t_s += self.per_read_s
        return self.t_s

    def ns(self) -> int:
        """The same clock in integer nanoseconds (for ``monotonic_ns=`` parameters)."""
        return round(self() * 1e9)

    def advance(self, dt_s: float) -> None:
        self.t_s += dt_s


class SteppedStop(threading.Event):
    """A stop event whose ``wait`` moves ``clock`` instead of sleeping.

    A loop that paces itself with ``stop.wait(timeout)`` then runs in stepped time,
    in the test's own thread; the event sets itself once the clock reaches ``until_s``.
    ``on_wait`` (optional) runs after each step, for what the test changes meanwhile.
    """

    def __init__(
        self, clock: SteppedClock, until_s: float, on_wait: Callable[[float], None] | None = None
    ) -> None:
        super().__init__()
        self.clock = clock
        self.until_s = until_s
        self.on_wait = on_wait
        self.waits_s: list[float] = []

    def wait(self, timeout: float | None = None) -> bool:
        if timeout is None:
            raise ValueError("a stepped wait needs a timeout")
        self.waits_s.append(timeout)
        self.clock.advance(timeout)
        if self.on_wait is not None:
            self.on_wait(self.clock.t_s)
        if self.clock.t_s >= self.until_s:
            self.set()
        return self.is_set()


def wait_for(condition: Callable[[], T | None], what: str, timeout_s: float = 10.0) -> T:
    """Poll ``condition`` until it is truthy and return its value; fail naming ``what``.

    The deadline is generous on purpose (a loaded machine is slow, not wrong).
    """
    deadline = time.monotonic() + timeout_s
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() >= deadline:
            raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")
        time.sleep(0.01)
