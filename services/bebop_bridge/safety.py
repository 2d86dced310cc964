"""The bridge's safety gate: what velocity the vehicle may fly right now, whatever the backend.

Rules (docs/architecture.md §5.2), applied in this order every time the bridge is about to
send a PCMD:

* an EMERGENCY (``cmd/emergency``) is latched: the motors were cut, nothing is flown,
  and no take-off is obeyed, until an explicit ``cmd/resume``;
* an operator HOVER HOLD (``cmd/hover``, whoever sends it) -> hover (PCMD flag 0)
  until an explicit ``cmd/resume``. Velocity commands cannot end it: the controller
  sends 30 a second and would otherwise override the operator at once. They are
  counted (``held``) and dropped, never obeyed, and the command flown before the hold
  is never resumed: after ``cmd/resume`` the gate waits for the next velocity command;
* the IBVS liveliness token gone (when ``require_ibvs``) -> hover;
* no accepted velocity command for ``watchdog_s`` of WALL time -> hover;
* every accepted command is clamped to the configured limits (horizontal speed as a
  vector, so the direction is kept; vz and yaw rate on their own);
* a malformed command is dropped, never obeyed. The decoder already rejects NaN,
  wrong types and wrong versions; here a command from an older frame than the last
  obeyed one (out of order) or absurdly beyond the limits (a unit mistake, not a
  request to be clamped) is rejected and counted.

Land and emergency always win: ``cmd/land`` is carried out during a hold or a latch
(the bridge calls the backend whatever the gate says; the hold survives the landing
and still needs a resume), and ``cmd/emergency`` is carried out in any state.

``schemas.messages.SAFETY_STATES`` names the state :meth:`SafetyGate.command`
leaves in ``state``; ``hover_reason`` says it in words ("" while obeying). Both travel
on ``bridge/status``.

Wall time is the one clock the safety gate uses (docs/architecture.md §4.2); it is
passed in as ``now_s`` so tests drive it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from schemas import VelocityCommand

HOVER_NO_COMMAND = "no velocity command yet"
HOVER_WATCHDOG = "watchdog: no velocity command"
HOVER_IBVS_GONE = "ibvs liveliness token gone"
HOVER_REQUESTED = "operator hover hold (until cmd/resume)"
HOVER_EMERGENCY = "emergency: motors cut (until cmd/resume)"

#: ``state`` for each ``hover_reason`` ("" is obeying).
STATE_OF_REASON = {
    "": "obeying",
    HOVER_NO_COMMAND: "hover_no_command",
    HOVER_WATCHDOG: "hover_watchdog",
    HOVER_IBVS_GONE: "hover_ibvs_lost",
    HOVER_REQUESTED: "hover_operator",
    HOVER_EMERGENCY: "emergency",
}


@dataclass(frozen=True)
class SafetyLimits:
    """Limits of the safety gate.

    Attributes
    ----------
    max_speed_xy_mps : float
        Bound on the horizontal body speed (vector norm).
    max_vz_mps : float
        Bound on |vz|.
    max_yaw_rate_radps : float
        Bound on |yaw rate|.
    watchdog_s : float
        Longest wall-time gap between two velocity commands before hovering (300 ms).
    reject_factor : float
        A command beyond ``reject_factor`` times a limit is malformed (rejected, not
        clamped): 10 m/s asked of a 1 m/s limit is a unit error, not a request.
    require_ibvs : bool
        Hover while the ibvs service's liveliness token is absent.
    """

    max_speed_xy_mps: float = 1.0
    max_vz_mps: float = 0.5
    max_yaw_rate_radps: float = 0.8
    watchdog_s: float = 0.3
    reject_factor: float = 10.0
    require_ibvs: bool = True

    def __post_init__(self) -> None:
        values = (self.max_speed_xy_mps, self.max_vz_mps, self.max_yaw_rate_radps, self.watchdog_s)
        if not all(math.isfinite(v) and v > 0 for v in values):
            raise ValueError(f"limits: speeds, yaw rate and watchdog_s must be > 0, got {values}")
        if not self.reject_factor >= 1:
            raise ValueError(f"reject_factor: must be >= 1, got {self.reject_factor}")


@dataclass
class SafetyCounters:
    """What the gate did (reported on ``bridge/status`` and in the bridge's stats)."""

    accepted: int = 0
    clamped: int = 0
    rejected: int = 0
    held: int = 0
    watchdog_trips: int = 0
    ibvs_lost: int = 0
    hover_requests: int = 0
    resumes: int = 0
    emergencies: int = 0
    takeoffs_refused: int = 0
    reasons: dict[str, int] = field(default_factory=dict)


class SafetyGate:
    """Holds the last obeyed velocity command and decides hover vs. fly.

    Parameters
    ----------
    limits : SafetyLimits
    """

    def __init__(self, limits: SafetyLimits = SafetyLimits()) -> None:
        self.limits = limits
        self.counters = SafetyCounters()
        self._v: NDArray[np.float64] | None = None
        self._v_at_s: float | None = None
        self._last_seq: int | None = None
        self._last_stamp_ns: int | None = None
        self._ibvs_alive = not limits.require_ibvs
        self._ibvs_token = False  # the token as last seen, whatever require_ibvs says
        self._hold = False
        self._emergency = False
        self._tripped = False
        self.hover_reason: str = HOVER_NO_COMMAND

    @property
    def state(self) -> str:
        """One of ``SAFETY_STATES``, as of the last :meth:`command`."""
        return STATE_OF_REASON[self.hover_reason]

    @property
    def holding(self) -> bool:
        """True during an operator hover hold or an emergency latch."""
        return self._hold or self._emergency

    def on_velocity(self, cmd: VelocityCommand, now_s: float) -> NDArray[np.float64] | None:
        """Accept (and clamp) or drop one command; returns the clamped (4,) or None.

        During a hold or an emergency latch every command is dropped and counted as
        ``held`` (not ``rejected``: nothing is wrong with it).
        """
        if self.holding:
            self.counters.held += 1
            return None
        v = np.array([cmd.vx_mps, cmd.vy_mps, cmd.vz_mps, cmd.yaw_rate_radps])
        reason = self._malformed(cmd, v)
        if reason:
            self.counters.rejected += 1
            self.counters.reasons[reason] = self.counters.reasons.get(reason, 0) + 1
            return None
        clamped = self.clamp(v)
        if not np.array_equal(clamped, v):
            self.counters.clamped += 1
        self.counters.accepted += 1
        self._v, self._v_at_s = clamped, float(now_s)
        self._last_seq, self._last_stamp_ns = cmd.seq, cmd.stamp_ns
        self._tripped = False
        return clamped

    def on_ibvs_alive(self, alive: bool) -> None:
        """The ibvs liveliness token's current state (called every loop turn).

        Only a change counts: a token seen, then gone, is one ``ibvs_lost``. With
        ``require_ibvs`` off, the token's absence neither hovers nor drops commands.
        """
        alive = bool(alive)
        lost = self._ibvs_token and not alive
        self._ibvs_token = alive
        if not self.limits.require_ibvs:
            self._ibvs_alive = True
            return
        if lost:
            self.counters.ibvs_lost += 1
        if not alive:
            self._v = None  # a command from a dead controller is never resumed
        self._ibvs_alive = alive

    def on_hover(self) -> None:
        """An operator hover: HOLD (drop the current command) until :meth:`on_resume`."""
        self.counters.hover_requests += 1
        self._hold = True
        self._v = None

    def on_resume(self) -> None:
        """End a hold and an emergency latch; fly again from the next velocity command."""
        self.counters.resumes += 1
        self._hold = self._emergency = False
        self._v, self._v_at_s = None, None

    def on_emergency(self) -> None:
        """Motors cut: latch, fly nothing and refuse take-offs until :meth:`on_resume`."""
        self.counters.emergencies += 1
        self._emergency = True
        self._v, self._v_at_s = None, None

    def may_take_off(self) -> bool:
        """Whether a take-off may be carried out now (not during an emergency latch)."""
        if self._emergency:
            self.counters.takeoffs_refused += 1
            return False
        return True

    def reset(self) -> None:
        """Forget the current command (take-off, landing); a hold or latch stays."""
        self._v, self._v_at_s = None, None
        self._last_seq = self._last_stamp_ns = None

    def command(self, now_s: float) -> NDArray[np.float64] | None:
        """The velocity to fly now, or None to hover (``hover_reason`` and ``state`` say why)."""
        self.hover_reason = self._hover_reason(now_s)
        return None if self.hover_reason or self._v is None else self._v.copy()

    def peek(self, now_s: float) -> tuple[str, str]:
        """``(state, hover_reason)`` :meth:`command` would give now, counting nothing."""
        reason = self._hover_reason(now_s, count=False)
        return STATE_OF_REASON[reason], reason

    def _hover_reason(self, now_s: float, *, count: bool = True) -> str:
        if self._emergency:
            return HOVER_EMERGENCY
        if self._hold:
            return HOVER_REQUESTED
        if not self._ibvs_alive:
            return HOVER_IBVS_GONE
        if self._v is None or self._v_at_s is None:
            return HOVER_NO_COMMAND
        if now_s - self._v_at_s > self.limits.watchdog_s:
            if count and not self._tripped:
                self.counters.watchdog_trips += 1
                self._tripped = True
            return HOVER_WATCHDOG
        return ""

    def clamp(self, v: NDArray[np.float64]) -> NDArray[np.float64]:
        """``v`` (4,) within the limits: horizontal speed scaled as a vector, the rest clipped."""
        lim = self.limits
        out = np.asarray(v, dtype=np.float64).copy()
        speed = float(np.hypot(out[0], out[1]))
        if speed > lim.max_speed_xy_mps:
            out[:2] *= lim.max_speed_xy_mps / speed
        out[2] = float(np.clip(out[2], -lim.max_vz_mps, lim.max_vz_mps))
        out[3] = float(np.clip(out[3], -lim.max_yaw_rate_radps, lim.max_yaw_rate_radps))
        return out

    def _malformed(self, cmd: VelocityCommand, v: NDArray[np.float64]) -> str:
        lim = self.limits
        if not np.all(np.isfinite(v)):
            return "not finite"
        k = lim.reject_factor
        if (
            float(np.hypot(v[0], v[1])) > k * lim.max_speed_xy_mps
            or abs(v[2]) > k * lim.max_vz_mps
            or abs(v[3]) > k * lim.max_yaw_rate_radps
        ):
            return "far beyond the limits"
        if self._last_stamp_ns is not None and cmd.stamp_ns < self._last_stamp_ns:
            return "older than the last obeyed command"
        return ""
