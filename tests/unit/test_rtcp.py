"""ARStream2's RTCP: SR/RR/clock-delta wire format, the min-round-trip clock filter,
and RTP timestamps mapped to the receiver's clock (all times injected)."""

from __future__ import annotations

import struct

import pytest

from services.bebop_bridge.rtcp import (
    ClockDelta,
    ClockDeltaEstimator,
    ClockSample,
    ClockSync,
    ReceiverReport,
    ReportBlock,
    RtcpError,
    SenderReport,
    build_clock_delta,
    build_rr,
    build_sr,
    exchange_sample,
    ntp_middle,
    parse_rtcp,
    rtp_diff,
)

BLOCK = ReportBlock(0xABCDEF01, 12, 345, 70000, 9, 0x12345678, 65536)


def test_sender_report_round_trips_with_its_blocks():
    sr = SenderReport(0x11223344, 1_234_567_890_123, 0xFFFFFFF0, 77, 99999, (BLOCK,))
    data = build_sr(sr)
    assert len(data) == 28 + 24 and data[1] == 200 and data[0] >> 6 == 2
    (back,) = parse_rtcp(data)
    assert isinstance(back, SenderReport)
    assert abs(back.ntp_us - sr.ntp_us) <= 1  # the 32-bit fraction is finer than 1 µs
    assert (back.ssrc, back.rtp_timestamp, back.packets, back.octets, back.blocks) == (
        sr.ssrc,
        sr.rtp_timestamp,
        77,
        99999,
        (BLOCK,),
    )


def test_receiver_report_and_clock_delta_round_trip_in_one_compound_datagram():
    rr = ReceiverReport(5, (BLOCK,))
    cd = ClockDelta(5, 10, 2**40 + 3, 2**63 + 7)
    data = build_rr(rr) + build_clock_delta(cd)
    assert len(build_clock_delta(cd)) == 36
    assert parse_rtcp(data) == [rr, cd]


def test_sdes_and_other_app_packets_are_skipped_not_refused():
    sdes = bytes([0x81, 202, 0, 2]) + struct.pack("!I", 5) + b"\x01\x01a\x00"
    other_app = bytes([0x82, 204, 0, 2]) + struct.pack("!I4s", 5, b"ABCD")
    cd = ClockDelta(5, 1, 2, 3)
    assert parse_rtcp(sdes + other_app + build_clock_delta(cd)) == [cd]


@pytest.mark.parametrize(
    ("data", "match"),
    [
        (b"", "shorter than an RTCP header"),
        (b"\x80\xc8", "shorter than an RTCP header"),
        (bytes([0x40, 200, 0, 6]) + bytes(24), "version 1"),
        (bytes([0x80, 200, 0, 6]) + bytes(20), "claims 28 bytes"),
        (bytes([0x80, 200, 0, 1]) + bytes(4), "sender report: 4 bytes"),
        (bytes([0x81, 201, 0, 1]) + bytes(4), "1 report blocks do not fit"),
        (bytes([0x80, 201, 0, 0]), "receiver report: 0 bytes"),
        (bytes([0x81, 204, 0, 5]) + struct.pack("!I4s", 1, b"ARST") + bytes(12), "must be 32"),
        (bytes([0x80, 99, 0, 0]), "type 99 is not RTCP"),
        (build_rr(ReceiverReport(1)) + b"\x80\xc9", "2 trailing bytes"),
        (bytes([0xA0, 201, 0, 1]) + bytes(4), "bad padding count"),
    ],
)
def test_broken_datagrams_are_refused_with_what_is_wrong(data: bytes, match: str):
    with pytest.raises(RtcpError, match=match):
        parse_rtcp(data)


def test_every_truncation_of_a_valid_compound_is_refused():
    data = build_sr(SenderReport(1, 5_000_000, 9, 1, 2, (BLOCK,))) + build_clock_delta(
        ClockDelta(1, 2, 3, 4)
    )
    for n in range(len(data)):
        if n in (0, 52):
            continue  # 0: nothing; 52: exactly the SR alone, which is valid
        with pytest.raises(RtcpError):
            parse_rtcp(data[:n])


def test_an_rtp_packet_on_the_control_port_is_refused():
    rtp = bytes([0x80, 96, 0, 1]) + bytes(8) + b"\x65\x88"
    with pytest.raises(RtcpError):
        parse_rtcp(rtp)


def test_exchange_sample_gives_the_offset_of_a_symmetric_path_and_refuses_the_impossible():
    # Peer clock = ours + 5 s; 3 ms each way; the peer held it 1 ms.
    s = exchange_sample(1_000_000, 6_003_000, 6_004_000, 1_007_000)
    assert s == ClockSample(5_000_000.0, 6_000, 1_007_000)
    assert exchange_sample(1_000_000, 6_004_000, 6_003_000, 1_007_000) is None  # held < 0
    assert exchange_sample(1_000_000, 6_003_000, 6_004_000, 1_000_500) is None  # rtt < 0


def test_the_estimator_keeps_the_shortest_round_trip_of_its_window():
    est = ClockDeltaEstimator(window=4, min_samples=3, max_rtt_us=100_000)
    est.add(ClockSample(5_000_900.0, 9_000, 1))
    est.add(ClockSample(5_000_100.0, 2_000, 2))
    assert est.delta_us() is None  # two samples: not synced yet
    est.add(ClockSample(4_999_000.0, 20_000, 3))  # queued one way: skewed
    assert est.synced and est.delta_us() == 5_000_100.0
    assert not est.add(ClockSample(0.0, 200_000, 4)) and est.refused == 1
    for k in range(4):  # the good sample leaves the window
        est.add(ClockSample(5_000_500.0 + k, 5_000, 5 + k))
    assert est.delta_us() == 5_000_503.0  # the newest of equal round trips


class _Peer:
    """A drone side of the exchange, on a clock ``offset_us`` ahead of ours."""

    def __init__(self, offset_us: int) -> None:
        self.offset_us = offset_us

    def answer(self, request: bytes, arrives_us: int, held_us: int) -> bytes:
        (cd,) = parse_rtcp(request)
        assert isinstance(cd, ClockDelta)
        rx = arrives_us + self.offset_us
        return build_clock_delta(ClockDelta(99, cd.transmit_us, rx, rx + held_us))


def test_clock_sync_maps_rtp_timestamps_to_our_clock_across_a_large_offset():
    offset_us = 7_250_000_000  # the drone's clock is about two hours ahead
    peer, sync = _Peer(offset_us), ClockSync(ssrc=1)
    now = 10_000_000
    sr_at_peer_us = now + offset_us
    sr = SenderReport(99, sr_at_peer_us, 0xFFFF0000, 10, 1000)  # RTP clock about to wrap
    sync.on_datagram(build_sr(sr), now + 2_000)
    assert not sync.synced and sync.capture_us(0xFFFF0000, 99) is None
    delays = [(4_000, 3_000), (1_000, 1_000), (9_000, 1_500)]  # (out, back) µs
    for out_us, back_us in delays:
        req = sync.request(now)
        reply = peer.answer(req, now + out_us, 200)
        sync.on_datagram(reply, now + out_us + 200 + back_us)
        now += 100_000
    assert sync.synced
    # Symmetric 1 ms paths won: the offset is exact.
    assert sync.estimator.delta_us() == pytest.approx(offset_us, abs=1)
    # A frame captured 1 s after the SR instant, its RTP timestamp wrapped past 2^32.
    rtp = (0xFFFF0000 + 90_000) & 0xFFFFFFFF
    capture = sync.capture_us(rtp, 99)
    assert capture == pytest.approx(sr_at_peer_us + 1_000_000 - offset_us, abs=1)
    assert sync.capture_us(rtp, 1234) is None  # another stream's timestamps: unknown


def test_an_answer_to_no_request_of_ours_gives_no_sample_but_is_echoed_next():
    sync = ClockSync(ssrc=1)
    stray = build_clock_delta(ClockDelta(99, 42, 1_000, 2_000))
    sync.on_datagram(stray, 500)
    assert sync.estimator.best() is None
    (echo,) = parse_rtcp(sync.request(900))
    assert echo == ClockDelta(1, 2_000, 500, 900)


def test_a_broken_datagram_is_counted_and_leaves_the_sync_alone():
    sync = ClockSync(ssrc=1)
    assert sync.on_datagram(b"\x80\xc8\x00\x06garbage", 1) == []
    assert sync.packets_bad == 1 and "claims 28 bytes" in sync.last_error
    assert sync.sender_report is None


def test_a_new_sender_resets_the_clock_estimate():
    sync = ClockSync(ssrc=1)
    sync.on_datagram(build_sr(SenderReport(7, 1_000, 0, 0, 0)), 1)
    sync.estimator.add(ClockSample(1.0, 1, 1))
    sync.on_datagram(build_sr(SenderReport(8, 1_000, 0, 0, 0)), 2)
    assert sync.estimator.best() is None


def test_rtp_diff_and_ntp_middle():
    assert rtp_diff(5, 0xFFFFFFFB) == 10 and rtp_diff(0xFFFFFFFB, 5) == -10
    assert ntp_middle(1_500_000) == (1 << 16) | 0x8000
