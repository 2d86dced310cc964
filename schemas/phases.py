"""The landing phases: the one list the landing logic, its status message and tools share.

A ``StrEnum``, so a phase is also its wire string (``Phase.LANDED == "landed"``).
What each phase does is described in ``helipad.landing``.
"""

from __future__ import annotations

from enum import StrEnum


class Phase(StrEnum):
    """Where the landing logic is, in the order a landing goes through them."""

    SEARCHING = "searching"
    SERVOING = "servoing"
    LANDING = "landing"
    LANDED = "landed"
    ABORTED = "aborted"


#: Every phase as its wire string, in ``Phase`` order (for message enums and plots).
PHASE_NAMES: tuple[str, ...] = tuple(p.value for p in Phase)
