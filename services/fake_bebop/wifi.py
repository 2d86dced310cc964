"""The fake Bebop's Wi-Fi: what a link delivers late is carried out at its arrival.

``DelayLine`` runs actions (send a video packet, fly a PCMD) at the instants the links
of ``helipad.sim.video`` say they arrive, on one thread of its own, in order of arrival
(ties in order of submission). The links decide when or whether; this only waits.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import threading
from collections.abc import Callable

log = logging.getLogger(__name__)


class DelayLine:
    """Actions due at given instants of ``clock`` (seconds), run by a thread of its own.

    Parameters
    ----------
    clock : callable
        Seconds, the clock the due instants are on.
    name : str
        The thread's name.
    """

    def __init__(self, clock: Callable[[], float], name: str = "fake-wifi") -> None:
        self._clock = clock
        self._due: list[tuple[float, int, Callable[[], object]]] = []
        self._order = itertools.count()
        self._cv = threading.Condition()
        self._closed = False
        self.run_count = 0
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()

    def put(self, due_s: float, action: Callable[[], object]) -> None:
        """Run ``action`` at ``due_s`` (at once if that has passed)."""
        with self._cv:
            if self._closed:
                return
            heapq.heappush(self._due, (float(due_s), next(self._order), action))
            self._cv.notify()

    def pending(self) -> int:
        with self._cv:
            return len(self._due)

    def close(self) -> None:
        """Stop; what is still in flight is dropped."""
        with self._cv:
            self._closed = True
            self._due.clear()
            self._cv.notify()
        self._thread.join(timeout=2.0)

    def _loop(self) -> None:
        while True:
            with self._cv:
                while not self._closed and (not self._due or self._due[0][0] > self._clock()):
                    wait_s = self._due[0][0] - self._clock() if self._due else None
                    self._cv.wait(None if wait_s is None else max(wait_s, 0.0))
                if self._closed:
                    return
                _, _, action = heapq.heappop(self._due)
            try:
                action()
            except Exception:  # one bad action must not stop the link
                log.exception("fake Wi-Fi: an action failed")
            self.run_count += 1
