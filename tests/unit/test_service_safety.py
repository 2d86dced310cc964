"""The bridge's safety gate: hold, emergency, watchdog, liveliness, clamping, malformed commands."""

from __future__ import annotations

import numpy as np
import pytest

from schemas import VelocityCommand
from schemas.messages import SAFETY_STATES
from services.bebop_bridge.safety import (
    HOVER_EMERGENCY,
    HOVER_IBVS_GONE,
    HOVER_NO_COMMAND,
    HOVER_REQUESTED,
    HOVER_WATCHDOG,
    STATE_OF_REASON,
    SafetyGate,
    SafetyLimits,
)


def _cmd(
    stamp_ns: int = 1_000, vx: float = 0.2, vy: float = 0.0, vz: float = 0.0, wz: float = 0.0
) -> VelocityCommand:
    return VelocityCommand(stamp_ns, stamp_ns // 1000, vx, vy, vz, wz)


def _gate(**kw: object) -> SafetyGate:
    gate = SafetyGate(SafetyLimits(**kw))  # type: ignore[arg-type]
    gate.on_ibvs_alive(True)
    return gate


def test_no_command_yet_means_hover() -> None:
    gate = _gate()
    assert gate.command(0.0) is None and gate.hover_reason == HOVER_NO_COMMAND


def test_a_fresh_command_is_flown_and_goes_stale_after_300_ms_of_wall_time() -> None:
    gate = _gate()
    gate.on_velocity(_cmd(), now_s=10.0)
    assert np.allclose(np.asarray(gate.command(10.29)), [0.2, 0, 0, 0])
    assert gate.command(10.31) is None and gate.hover_reason == HOVER_WATCHDOG
    assert gate.counters.watchdog_trips == 1
    gate.command(10.5)
    assert gate.counters.watchdog_trips == 1  # one trip per silence, not one per call


def test_ibvs_token_gone_hovers_at_once_and_the_old_command_is_never_resumed() -> None:
    gate = _gate()
    gate.on_velocity(_cmd(), now_s=0.0)
    gate.on_ibvs_alive(False)
    assert gate.command(0.01) is None and gate.hover_reason == HOVER_IBVS_GONE
    gate.on_ibvs_alive(True)
    assert gate.command(0.02) is None and gate.hover_reason == HOVER_NO_COMMAND


def test_without_require_ibvs_the_token_does_not_matter() -> None:
    gate = SafetyGate(SafetyLimits(require_ibvs=False))
    gate.on_velocity(_cmd(), now_s=0.0)
    assert gate.command(0.1) is not None


def test_commands_are_clamped_keeping_the_horizontal_direction() -> None:
    gate = _gate(max_speed_xy_mps=1.0, max_vz_mps=0.5, max_yaw_rate_radps=0.8)
    out = gate.on_velocity(_cmd(vx=3.0, vy=4.0, vz=-2.0, wz=5.0), now_s=0.0)
    assert out is not None
    assert np.allclose(out, [0.6, 0.8, -0.5, 0.8])
    assert gate.counters.clamped == 1


def test_absurd_values_are_rejected_not_clamped() -> None:
    gate = _gate(max_speed_xy_mps=1.0)
    assert gate.on_velocity(_cmd(vx=50.0), now_s=0.0) is None
    assert gate.counters.rejected == 1 and gate.command(0.0) is None


def test_a_command_older_than_the_last_obeyed_one_is_dropped() -> None:
    gate = _gate()
    gate.on_velocity(_cmd(stamp_ns=2_000, vx=0.3), now_s=0.0)
    assert gate.on_velocity(_cmd(stamp_ns=1_000, vx=-0.3), now_s=0.01) is None
    assert np.allclose(np.asarray(gate.command(0.02)), [0.3, 0, 0, 0])


def test_operator_hover_holds_through_fresh_velocity_commands_until_resume() -> None:
    gate = _gate()
    gate.on_velocity(_cmd(stamp_ns=1_000), now_s=0.0)
    gate.on_hover()
    assert gate.command(0.01) is None and gate.hover_reason == HOVER_REQUESTED
    assert gate.state == "hover_operator"
    # The controller keeps sending, from newer frames, 30 a second: none is obeyed.
    for i in range(30):
        assert gate.on_velocity(_cmd(stamp_ns=2_000 + i, vx=0.5), now_s=0.02 + i / 30) is None
        assert gate.command(0.03 + i / 30) is None
    assert gate.counters.held == 30
    assert gate.counters.rejected == 0 and gate.counters.accepted == 1
    gate.on_resume()
    # The command flown before the hold is never resumed: wait for the next one.
    assert gate.command(1.1) is None and gate.state == "hover_no_command"
    gate.on_velocity(_cmd(stamp_ns=9_000, vx=0.4), now_s=1.2)
    assert np.allclose(np.asarray(gate.command(1.21)), [0.4, 0, 0, 0])
    assert gate.state == "obeying" and gate.hover_reason == ""


def test_a_hold_survives_take_off_and_landing_resets() -> None:
    gate = _gate()
    gate.on_hover()
    gate.reset()  # what the bridge does on cmd/takeoff and cmd/land
    gate.on_velocity(_cmd(stamp_ns=5_000), now_s=0.0)
    assert gate.command(0.01) is None and gate.state == "hover_operator"


def test_emergency_latches_refuses_take_off_and_flies_nothing_until_resume() -> None:
    gate = _gate()
    gate.on_velocity(_cmd(stamp_ns=1_000), now_s=0.0)
    gate.on_emergency()
    assert gate.command(0.01) is None and gate.hover_reason == HOVER_EMERGENCY
    assert gate.state == "emergency"
    assert not gate.may_take_off() and gate.counters.takeoffs_refused == 1
    assert gate.on_velocity(_cmd(stamp_ns=2_000), now_s=0.02) is None
    gate.on_hover()
    gate.on_resume()  # ends the latch and the hold together
    assert gate.may_take_off()
    gate.on_velocity(_cmd(stamp_ns=3_000), now_s=0.05)
    assert gate.command(0.06) is not None and gate.state == "obeying"


def test_emergency_outranks_an_operator_hold_and_a_hold_outranks_a_lost_ibvs() -> None:
    gate = _gate()
    gate.on_ibvs_alive(False)
    assert gate.command(0.0) is None and gate.state == "hover_ibvs_lost"
    gate.on_hover()
    assert gate.command(0.0) is None and gate.state == "hover_operator"
    gate.on_emergency()
    assert gate.command(0.0) is None and gate.state == "emergency"


def test_peek_reports_the_state_without_counting_a_watchdog_trip() -> None:
    gate = _gate()
    gate.on_velocity(_cmd(), now_s=0.0)
    assert gate.peek(0.1) == ("obeying", "")
    assert gate.peek(1.0) == ("hover_watchdog", HOVER_WATCHDOG)
    assert gate.counters.watchdog_trips == 0
    gate.command(1.0)
    assert gate.counters.watchdog_trips == 1


def test_every_hover_reason_maps_to_a_wire_safety_state() -> None:
    assert set(STATE_OF_REASON.values()) == set(SAFETY_STATES)
    assert STATE_OF_REASON[""] == "obeying"


@pytest.mark.parametrize(
    "kw",
    [
        {"watchdog_s": 0.0},
        {"max_vz_mps": -1.0},
        {"max_speed_xy_mps": float("nan")},
        {"reject_factor": 0.5},
    ],
)
def test_bad_limits_are_a_clear_error(kw: dict[str, float]) -> None:
    with pytest.raises(ValueError):
        SafetyLimits(**kw)  # type: ignore[arg-type]


def test_ibvs_loss_is_counted_once_per_disappearance_not_per_loop_turn():
    gate = SafetyGate(SafetyLimits())
    for alive in (False, True, True, False, False, False, True, False):
        gate.on_ibvs_alive(alive)
    assert gate.counters.ibvs_lost == 2


def test_without_require_ibvs_an_absent_token_neither_counts_nor_drops_commands():
    gate = SafetyGate(SafetyLimits(require_ibvs=False))
    gate.on_velocity(_cmd(), now_s=0.0)
    for _ in range(50):
        gate.on_ibvs_alive(False)
    assert gate.counters.ibvs_lost == 0
    assert gate.peek(0.1) == ("obeying", "")
