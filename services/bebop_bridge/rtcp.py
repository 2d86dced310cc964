"""RTCP beside the Bebop 2's RTP video (ARStream2): reports, clock deltas, capture times.

An RTP timestamp is a frame's capture instant on the drone's own clock, at an unknown
offset. Two RTCP packets on the control port pair of the handshake
(``arstream2_server_control_port`` / ``arstream2_client_control_port``) make it a
capture time on the receiver's clock:

* the sender report (RFC 3550 section 6.4.1) pairs an RTP timestamp with the sender's clock
  (its "NTP" field: ARStream2 puts its monotonic microseconds there, seconds and a
  32-bit fraction), so any RTP timestamp of the stream maps to the sender's clock;
* the application-defined "clock delta" packet of libARStream2 (APP, name ``ARST``,
  subtype 1: originate, receive and transmit timestamps, microseconds, 64 bits each)
  is an NTP-like exchange: each side echoes the other's last transmit time with its
  own receive and transmit times, so the side that sent at ``t0`` and gets the echo
  at ``t3`` knows the round trip and the offset between the two clocks (RFC 5905 section 8).

``ClockDeltaEstimator`` keeps the offset of the exchange with the shortest round trip
among the recent ones (the one least skewed by queueing); ``ClockSync`` runs the
exchange and maps RTP timestamps to the receiver's clock. Every parser raises
``RtcpError`` (one line naming what is wrong) on a broken packet.
"""

from __future__ import annotations

import struct
from collections import deque
from dataclasses import dataclass

RTCP_VERSION = 2
PT_SR = 200
PT_RR = 201
PT_SDES = 202
PT_BYE = 203
PT_APP = 204
#: Name of ARStream2's application-defined packets ("ARST").
APP_NAME_ARST = 0x41525354
APP_SUBTYPE_CLOCK_DELTA = 1
RTP_CLOCK_HZ = 90_000

_HEADER = struct.Struct("!BBH")
_SR_INFO = struct.Struct("!IIIIII")  # ssrc, ntp sec, ntp frac, rtp ts, packets, octets
_BLOCK = struct.Struct("!IIIIII")  # ssrc, lost (fraction<<24 | cumulative), seq, jitter, lsr, dlsr
_CLOCK_DELTA = struct.Struct("!IIQQQ")  # ssrc, name, originate, receive, transmit (µs)
_U64 = 1 << 64


class RtcpError(ValueError):
    """A datagram that is not well-formed RTCP (the message says what is wrong)."""


@dataclass(frozen=True)
class ReportBlock:
    """A reception report about one source (RFC 3550 section 6.4.1)."""

    ssrc: int
    fraction_lost: int
    cumulative_lost: int
    highest_seq: int
    jitter: int
    lsr: int
    dlsr: int


@dataclass(frozen=True)
class SenderReport:
    """An SR: at ``ntp_us`` of the sender's clock its RTP clock read ``rtp_timestamp``."""

    ssrc: int
    ntp_us: int
    rtp_timestamp: int
    packets: int
    octets: int
    blocks: tuple[ReportBlock, ...] = ()


@dataclass(frozen=True)
class ReceiverReport:
    """An RR from ``ssrc``."""

    ssrc: int
    blocks: tuple[ReportBlock, ...] = ()


@dataclass(frozen=True)
class ClockDelta:
    """ARStream2's clock-delta packet: timestamps in microseconds (0: none yet).

    ``originate_us``: the peer's last transmit time echoed; ``receive_us``: when that
    packet arrived here; ``transmit_us``: when this one left. Sender's clock for the
    last two, the peer's for the first.
    """

    ssrc: int
    originate_us: int
    receive_us: int
    transmit_us: int


RtcpPacket = SenderReport | ReceiverReport | ClockDelta


# --- building --------------------------------------------------------------------------


def _ntp_words(us: int) -> tuple[int, int]:
    if not 0 <= us < (1 << 32) * 1_000_000:
        raise ValueError(f"ntp time must be in [0, 2^32) s, got {us} us")
    sec, rest = divmod(us, 1_000_000)
    return sec, (rest << 32) // 1_000_000


def _blocks_bytes(blocks: tuple[ReportBlock, ...]) -> bytes:
    if len(blocks) > 31:
        raise ValueError(f"at most 31 report blocks, got {len(blocks)}")
    out = b""
    for b in blocks:
        lost = ((b.fraction_lost & 0xFF) << 24) | (b.cumulative_lost & 0xFFFFFF)
        out += _BLOCK.pack(b.ssrc, lost, b.highest_seq, b.jitter, b.lsr, b.dlsr)
    return out


def _packet(first5: int, pt: int, body: bytes) -> bytes:
    return _HEADER.pack((RTCP_VERSION << 6) | first5, pt, len(body) // 4) + body


def build_sr(sr: SenderReport) -> bytes:
    """One SR packet (RFC 3550 section 6.4.1)."""
    sec, frac = _ntp_words(sr.ntp_us)
    info = _SR_INFO.pack(
        sr.ssrc,
        sec,
        frac,
        sr.rtp_timestamp & 0xFFFFFFFF,
        sr.packets & 0xFFFFFFFF,
        sr.octets & 0xFFFFFFFF,
    )
    return _packet(len(sr.blocks), PT_SR, info + _blocks_bytes(sr.blocks))


def build_rr(rr: ReceiverReport) -> bytes:
    """One RR packet (RFC 3550 section 6.4.2)."""
    return _packet(len(rr.blocks), PT_RR, struct.pack("!I", rr.ssrc) + _blocks_bytes(rr.blocks))


def build_clock_delta(cd: ClockDelta) -> bytes:
    """One ARStream2 clock-delta APP packet (36 bytes)."""
    body = _CLOCK_DELTA.pack(
        cd.ssrc,
        APP_NAME_ARST,
        cd.originate_us % _U64,
        cd.receive_us % _U64,
        cd.transmit_us % _U64,
    )
    return _packet(APP_SUBTYPE_CLOCK_DELTA, PT_APP, body)


# --- parsing ---------------------------------------------------------------------------


def _parse_blocks(body: bytes, offset: int, count: int, what: str) -> tuple[ReportBlock, ...]:
    if len(body) < offset + count * _BLOCK.size:
        raise RtcpError(f"{what}: {count} report blocks do not fit in {len(body)} bytes")
    blocks = []
    for k in range(count):
        ssrc, lost, seq, jitter, lsr, dlsr = _BLOCK.unpack_from(body, offset + k * _BLOCK.size)
        blocks.append(ReportBlock(ssrc, lost >> 24, lost & 0xFFFFFF, seq, jitter, lsr, dlsr))
    return tuple(blocks)


def _parse_one(first5: int, pt: int, body: bytes) -> RtcpPacket | None:
    if pt == PT_SR:
        if len(body) < _SR_INFO.size:
            raise RtcpError(f"sender report: {len(body)} bytes of body, needs {_SR_INFO.size}")
        ssrc, sec, frac, rtp_ts, packets, octets = _SR_INFO.unpack_from(body, 0)
        ntp_us = sec * 1_000_000 + ((frac * 1_000_000) >> 32)
        blocks = _parse_blocks(body, _SR_INFO.size, first5, "sender report")
        return SenderReport(ssrc, ntp_us, rtp_ts, packets, octets, blocks)
    if pt == PT_RR:
        if len(body) < 4:
            raise RtcpError(f"receiver report: {len(body)} bytes of body, needs 4")
        (ssrc,) = struct.unpack_from("!I", body, 0)
        return ReceiverReport(ssrc, _parse_blocks(body, 4, first5, "receiver report"))
    if pt == PT_APP:
        if len(body) < 8:
            raise RtcpError(f"APP packet: {len(body)} bytes of body, needs 8")
        (name,) = struct.unpack_from("!I", body, 4)
        if name != APP_NAME_ARST or first5 != APP_SUBTYPE_CLOCK_DELTA:
            return None  # another application's packet (or ARStream2's video stats)
        if len(body) != _CLOCK_DELTA.size:
            raise RtcpError(
                f"clock-delta packet: {len(body)} bytes of body, must be {_CLOCK_DELTA.size}"
            )
        ssrc, _, orig, recv, xmit = _CLOCK_DELTA.unpack(body)
        return ClockDelta(ssrc, orig, recv, xmit)
    if 200 <= pt <= 213:
        return None  # SDES, BYE, XR, feedback: valid RTCP this receiver has no use for
    raise RtcpError(f"packet type {pt} is not RTCP (200..213)")


def parse_rtcp(data: bytes) -> list[RtcpPacket]:
    """The SR, RR and clock-delta packets of one (compound) RTCP datagram, in order.

    Packets of other known RTCP types are skipped. Raises ``RtcpError`` when any part
    of the datagram is broken (bad version, a length that runs past the end, a body
    too short for its type, trailing bytes): nothing of a broken datagram is used.
    """
    if len(data) < _HEADER.size:
        raise RtcpError(f"{len(data)} bytes: shorter than an RTCP header (4)")
    out: list[RtcpPacket] = []
    offset = 0
    while offset < len(data):
        if len(data) - offset < _HEADER.size:
            raise RtcpError(f"{len(data) - offset} trailing bytes after packet at {offset}")
        b0, pt, words = _HEADER.unpack_from(data, offset)
        if b0 >> 6 != RTCP_VERSION:
            raise RtcpError(f"version {b0 >> 6} at byte {offset}, RTCP is version 2")
        end = offset + 4 + 4 * words
        if end > len(data):
            raise RtcpError(
                f"packet at byte {offset} claims {4 + 4 * words} bytes, {len(data) - offset} left"
            )
        body = data[offset + 4 : end]
        if b0 & 0x20:  # padding: the last byte says how many bytes to drop
            if end != len(data):
                raise RtcpError(f"padding on packet at byte {offset}, not the last one")
            if not body or not 0 < body[-1] <= len(body):
                raise RtcpError(f"bad padding count on packet at byte {offset}")
            body = body[: -body[-1]]
        packet = _parse_one(b0 & 0x1F, pt, body)
        if packet is not None:
            out.append(packet)
        offset = end
    return out


# --- clock ----------------------------------------------------------------------------


def ntp_middle(ntp_us: int) -> int:
    """The middle 32 bits of an NTP time (an RR's ``lsr``)."""
    sec, frac = _ntp_words(ntp_us)
    return ((sec & 0xFFFF) << 16) | (frac >> 16)


@dataclass(frozen=True)
class ClockSample:
    """One completed exchange: the peer's clock minus ours, and the round trip (µs)."""

    delta_us: float
    rtt_us: int
    at_us: int


def exchange_sample(
    originate_us: int, peer_receive_us: int, peer_transmit_us: int, receive_us: int
) -> ClockSample | None:
    """Offset and round trip of one exchange (RFC 5905 section 8); None if its times are impossible.

    ``originate_us`` and ``receive_us`` are on our clock (we sent, the echo came back),
    the two others on the peer's.
    """
    held_us = peer_transmit_us - peer_receive_us
    rtt_us = (receive_us - originate_us) - held_us
    if held_us < 0 or rtt_us < 0:
        return None
    delta_us = ((peer_receive_us - originate_us) + (peer_transmit_us - receive_us)) / 2
    return ClockSample(delta_us, rtt_us, receive_us)


class ClockDeltaEstimator:
    """The peer's clock minus ours from the recent exchanges: the shortest round trip wins.

    Queueing only ever lengthens a path, and the offset error of one exchange is at
    most half its round-trip asymmetry, so of the last ``window`` samples the one with
    the least round trip has the least error (the NTP clock filter, RFC 5905 section 10).
    A sample whose round trip exceeds ``max_rtt_us`` is refused. ``synced`` once
    ``min_samples`` have been kept.
    """

    def __init__(self, window: int = 16, min_samples: int = 3, max_rtt_us: int = 500_000):
        if window < 1 or not 1 <= min_samples <= window:
            raise ValueError(f"need 1 <= min_samples <= window, got {min_samples}, {window}")
        if max_rtt_us <= 0:
            raise ValueError(f"max_rtt_us must be positive, got {max_rtt_us}")
        self._samples: deque[ClockSample] = deque(maxlen=window)
        self.min_samples = min_samples
        self.max_rtt_us = max_rtt_us
        self.refused = 0

    def add(self, sample: ClockSample) -> bool:
        """Keep one sample; False (and counted) if its round trip is too long."""
        if sample.rtt_us > self.max_rtt_us:
            self.refused += 1
            return False
        self._samples.append(sample)
        return True

    def reset(self) -> None:
        self._samples.clear()

    @property
    def synced(self) -> bool:
        return len(self._samples) >= self.min_samples

    def best(self) -> ClockSample | None:
        """The kept sample with the least round trip (the newest of equals), or None."""
        best: ClockSample | None = None
        for s in self._samples:
            if best is None or s.rtt_us <= best.rtt_us:
                best = s
        return best

    def delta_us(self) -> float | None:
        """The peer's clock minus ours, µs; None until synced."""
        best = self.best()
        return best.delta_us if best is not None and self.synced else None


def rtp_diff(a: int, b: int) -> int:
    """``a - b`` of two 32-bit RTP timestamps, as the nearest signed difference."""
    d = (a - b) & 0xFFFFFFFF
    return d - (1 << 32) if d >= 1 << 31 else d


class ClockSync:
    """The receiver's half of ARStream2's RTCP: clock-delta exchange and RTP -> our clock.

    Not thread-safe on its own (the video receiver serialises calls). Times are the
    receiver's clock in microseconds, passed in.
    """

    def __init__(self, ssrc: int, estimator: ClockDeltaEstimator | None = None) -> None:
        self.ssrc = ssrc & 0xFFFFFFFF
        self.estimator = estimator or ClockDeltaEstimator()
        self.sender_report: SenderReport | None = None
        self.sender_report_at_us = 0
        self.packets_rx = 0
        self.packets_bad = 0
        self.last_error = ""
        self._expected_originate_us = 0
        self._peer_transmit_us = 0
        self._peer_transmit_rx_us = 0

    def request(self, now_us: int) -> bytes:
        """The next clock-delta packet to send (also the echo of the peer's last one)."""
        self._expected_originate_us = now_us
        return build_clock_delta(
            ClockDelta(self.ssrc, self._peer_transmit_us, self._peer_transmit_rx_us, now_us)
        )

    def receiver_report(self, block: ReportBlock | None) -> bytes:
        return build_rr(ReceiverReport(self.ssrc, () if block is None else (block,)))

    def on_datagram(self, data: bytes, now_us: int) -> list[RtcpPacket]:
        """Take one RTCP datagram received at ``now_us``; a broken one is counted, not used."""
        try:
            packets = parse_rtcp(data)
        except RtcpError as exc:
            self.packets_bad += 1
            self.last_error = str(exc)
            return []
        self.packets_rx += 1
        for p in packets:
            if isinstance(p, SenderReport):
                if self.sender_report is not None and p.ssrc != self.sender_report.ssrc:
                    self.estimator.reset()  # a new sender: a new clock
                self.sender_report, self.sender_report_at_us = p, now_us
            elif isinstance(p, ClockDelta):
                self._on_clock_delta(p, now_us)
        return packets

    def _on_clock_delta(self, cd: ClockDelta, now_us: int) -> None:
        if cd.originate_us and cd.originate_us == self._expected_originate_us:
            sample = exchange_sample(cd.originate_us, cd.receive_us, cd.transmit_us, now_us)
            if sample is not None:
                self.estimator.add(sample)
            self._expected_originate_us = 0  # one answer per request
        self._peer_transmit_us, self._peer_transmit_rx_us = cd.transmit_us, now_us

    @property
    def synced(self) -> bool:
        return self.sender_report is not None and self.estimator.synced

    def capture_us(self, rtp_timestamp: int, ssrc: int) -> float | None:
        """The capture time of an RTP timestamp of ``ssrc`` on our clock (µs), or None."""
        sr, delta = self.sender_report, self.estimator.delta_us()
        if sr is None or delta is None or sr.ssrc != ssrc:
            return None
        sender_us = sr.ntp_us + rtp_diff(rtp_timestamp, sr.rtp_timestamp) * 1e6 / RTP_CLOCK_HZ
        return sender_us - delta
