"""The PCMD stream on stepped time: exact instants, the freshness rule, no burst after a stall.

``PcmdSender`` is what the client's link thread runs; here the test is that thread,
stepping the time it passes in, so every count and interval is exact.
"""

from __future__ import annotations

import pytest

from services.bebop_bridge.arsdk import commands as cmds
from services.bebop_bridge.arsdk.client import ClientConfig, PcmdSender
from services.bebop_bridge.pacing import FixedRate

PERIOD_S = ClientConfig().pcmd_period_s
MAX_AGE_S = ClientConfig().pcmd_max_age_s
VALUES = (1, -7, 23, 11, -5)
ZEROS = (0, 0, 0, 0, 0)


class Wire:
    """Records each PCMD payload with the stepped time it was sent at."""

    def __init__(self) -> None:
        self.now_s = 0.0
        self.sent: list[tuple[float, dict]] = []

    def __call__(self, payload: bytes) -> None:
        decoded = cmds.decode(payload)
        assert decoded.cmd is cmds.PCMD
        self.sent.append((self.now_s, decoded.args))

    @property
    def instants_s(self) -> list[float]:
        return [t for t, _ in self.sent]

    @property
    def values(self) -> list[tuple[int, ...]]:
        keys = ("flag", "roll", "pitch", "yaw", "gaz")
        return [tuple(a[k] for k in keys) for _, a in self.sent]


def run_until_wake(sender: PcmdSender, wire: Wire, end_s: float) -> None:
    """Sleep until each wake the sender asks for, as the link thread does."""
    while wire.now_s < end_s:
        wire.now_s = sender.poll(wire.now_s)


def make(start_s: float = 0.0) -> tuple[PcmdSender, Wire]:
    wire = Wire()
    wire.now_s = start_s
    return PcmdSender(wire, PERIOD_S, MAX_AGE_S, start_s), wire


def test_pcmd_leaves_at_every_instant_of_the_20_hz_schedule():
    sender, wire = make()
    for _ in range(60):  # refreshed before each PCMD, so the value never goes stale
        sender.set(VALUES, wire.now_s)
        wire.now_s = sender.poll(wire.now_s)
    assert len(wire.sent) == 60 and wire.now_s == pytest.approx(3.0)
    assert wire.instants_s == pytest.approx([k * PERIOD_S for k in range(60)], abs=1e-9)
    assert set(wire.values) == {VALUES}  # passed through unchanged


def test_polling_more_often_than_the_period_sends_no_more_pcmds():
    sender, wire = make()
    for ms in range(3000):  # a link thread woken every 1 ms (acks, retransmissions)
        wire.now_s = ms / 1000
        sender.poll(wire.now_s)
    assert len(wire.sent) == 60
    for k, t in enumerate(wire.instants_s):
        assert k * PERIOD_S - 1e-9 <= t <= k * PERIOD_S + 0.001  # at most one 1 ms step late


def test_the_payload_carries_the_time_in_ms_and_a_wrapping_sequence_byte():
    sender, wire = make(start_s=12.0)
    run_until_wake(sender, wire, 12.0 + 300 * PERIOD_S)
    stamps = [a["timestampAndSeqNum"] for _, a in wire.sent]
    assert [s >> 24 for s in stamps] == [(k + 1) & 0xFF for k in range(len(stamps))]
    assert [s & 0xFFFFFF for s in stamps] == [int(t * 1000) for t in wire.instants_s]


def test_a_value_older_than_the_max_age_becomes_hover():
    sender, wire = make()
    wire.now_s = sender.poll(0.0)
    sender.set(VALUES, 0.02)  # between two instants: no boundary case
    run_until_wake(sender, wire, 1.0)
    fresh = [v for t, v in zip(wire.instants_s, wire.values, strict=True) if t - 0.02 <= MAX_AGE_S]
    stale = wire.values[len(fresh) :]
    assert wire.values[0] == ZEROS  # at t=0 nothing was set yet
    assert fresh[1:] == [VALUES] * 10  # 0.05 .. 0.50 s
    assert stale and set(stale) == {ZEROS}


def test_hover_takes_effect_at_the_next_pcmd():
    sender, wire = make()
    sender.set(VALUES, 0.0)
    run_until_wake(sender, wire, 0.1)
    sender.hover()
    run_until_wake(sender, wire, 0.2)
    assert wire.values == [VALUES, VALUES, ZEROS, ZEROS]


def test_after_a_stall_one_pcmd_leaves_then_the_schedule_restarts_without_a_burst():
    sender, wire = make()
    assert sender.poll(0.0) == pytest.approx(PERIOD_S)
    wire.now_s = 0.3  # the thread was not scheduled for 300 ms: 5 instants missed
    assert sender.poll(wire.now_s) == pytest.approx(0.3 + PERIOD_S)
    assert sender.poll(wire.now_s) == pytest.approx(0.3 + PERIOD_S)  # nothing more now
    run_until_wake(sender, wire, 0.47)
    assert wire.instants_s == pytest.approx([0.0, 0.3, 0.35, 0.4, 0.45], abs=1e-9)


def test_restart_makes_a_pcmd_due_at_once():
    sender, wire = make()
    run_until_wake(sender, wire, 0.01)
    wire.now_s = 0.02
    sender.restart(wire.now_s)  # a new link
    run_until_wake(sender, wire, 0.1)
    assert wire.instants_s == pytest.approx([0.0, 0.02, 0.07], abs=1e-9)


def test_fixed_rate_is_due_once_per_instant():
    rate = FixedRate(0.25, 1.0)
    assert not rate.due(0.99) and rate.due(1.0)
    rate.advance(1.0)
    assert rate.next_s == 1.25 and not rate.due(1.1)
    rate.advance(2.0)  # done late, at 2.0: next from there, not at 1.5
    assert rate.next_s == 2.25


@pytest.mark.parametrize("period_s", [0.0, -0.05, float("nan"), float("inf")])
def test_fixed_rate_rejects_a_period_that_is_not_positive_and_finite(period_s):
    with pytest.raises(ValueError, match="period_s"):
        FixedRate(period_s, 0.0)
