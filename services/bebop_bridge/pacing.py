"""A fixed-rate schedule on the caller's clock, for the loops that pace the link.

The PCMD sender, the MAVLink setpoint stream, the fake drone's flight loop and its
video stream each do one piece of work every period. ``FixedRate`` keeps the instants:
it reads no clock, so the loop passes its own time in and a test steps that time exactly.
"""

from __future__ import annotations

import math


class FixedRate:
    """Instants ``start_s + k * period_s``; after a stall, restart from the late instant.

    A loop that missed several instants does the work once and is next due one period
    later, rather than catching up in a burst (a burst of PCMDs or frames is worse for
    the drone and the decoder than a gap).
    """

    def __init__(self, period_s: float, start_s: float) -> None:
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError(f"period_s must be positive, got {period_s!r}")
        self.period_s = period_s
        self.next_s = start_s

    def due(self, now_s: float) -> bool:
        """True when the work of the current instant has not been done yet."""
        return now_s >= self.next_s

    def advance(self, now_s: float) -> None:
        """The work of the current instant was done at ``now_s``: move to the next one."""
        self.next_s += self.period_s
        if self.next_s < now_s:
            self.next_s = now_s + self.period_s

    def restart(self, now_s: float) -> None:
        """Due at once, then every period from ``now_s``."""
        self.next_s = now_s
