"""The Bebop 2's H.264 video over RTP (ARStream2): receive, depacketise, decode.

The Bebop 2 streams 856x480 H.264 at 30 fps as RTP (payload type 96, 90 kHz
clock) to the port the controller named in the discovery handshake
(``arstream2_client_stream_port``). We depacketise RFC 6184 ourselves
(single NAL unit packets, STAP-A, FU-A), rebuild Annex-B access units and
feed PyAV's h264 decoder with no frame threading, so each access unit comes
out as a frame as soon as it is complete (frame threading would add one
frame of delay per thread).

Each frame is stamped at arrival (the receive times of its first and last packets,
from the clock passed in) and at decode, so the arrival-to-decoded latency is
measured, not assumed. With a control port, the receiver also speaks the stream's
RTCP (``services.bebop_bridge.rtcp``: the drone's sender reports, the clock-delta
exchange) and stamps each frame with its capture time on the receiver's clock once
the two clocks are related; until then (or with a drone that sends no RTCP) the
capture stamp is None and only the arrival stamps are known.

The same module holds the sending half (``H264Packetizer``, ``stream_video``) used by
the fake Bebop and the benchmark: the two halves of one RFC. The codec itself
(``H264Encoder``, ``H264Decoder``) is the library's, ``helipad.h264``, which the
simulator runs too.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import random
import socket
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from helipad.h264 import H264Decoder, H264Encoder
from services.bebop_bridge.pacing import FixedRate
from services.bebop_bridge.rtcp import ClockSync, ReportBlock

log = logging.getLogger(__name__)

RTP_VERSION = 2
RTP_HEADER = struct.Struct("!BBHII")
H264_PAYLOAD_TYPE = 96  # dynamic payload type, as ARStream2 uses
RTP_CLOCK_HZ = 90_000
NAL_STAP_A = 24
NAL_FU_A = 28
NAL_IDR = 5
NAL_SPS = 7
START_CODE = b"\x00\x00\x00\x01"


@dataclass(frozen=True)
class RtpPacket:
    """The fields of an RTP packet (RFC 3550) that H.264 needs."""

    seq: int
    timestamp: int
    ssrc: int
    marker: bool
    payload_type: int
    payload: bytes


def parse_rtp(data: bytes) -> RtpPacket | None:
    """Parse one RTP datagram; None if it is not a well-formed RTP v2 packet."""
    if len(data) < RTP_HEADER.size:
        return None
    b0, b1, seq, timestamp, ssrc = RTP_HEADER.unpack_from(data, 0)
    if b0 >> 6 != RTP_VERSION:
        return None
    offset = RTP_HEADER.size + 4 * (b0 & 0x0F)  # CSRC list
    if b0 & 0x10:  # header extension: 16-bit profile, 16-bit length in words
        if len(data) < offset + 4:
            return None
        (ext_words,) = struct.unpack_from("!H", data, offset + 2)
        offset += 4 + 4 * ext_words
    end = len(data)
    if b0 & 0x20:  # padding: the last byte says how many bytes to drop
        if end == 0 or data[-1] == 0:
            return None
        end -= data[-1]
    if offset >= end:
        return None
    return RtpPacket(seq, timestamp, ssrc, bool(b1 & 0x80), b1 & 0x7F, bytes(data[offset:end]))


def build_rtp(
    payload: bytes, *, seq: int, timestamp: int, ssrc: int, marker: bool, payload_type: int = 96
) -> bytes:
    """One RTP v2 packet with no CSRC, extension or padding."""
    b1 = (0x80 if marker else 0) | (payload_type & 0x7F)
    header = RTP_HEADER.pack(RTP_VERSION << 6, b1, seq & 0xFFFF, timestamp & 0xFFFFFFFF, ssrc)
    return header + payload


def split_annexb(data: bytes) -> list[bytes]:
    """Split an Annex-B byte stream into NAL units (start codes removed)."""
    nals: list[bytes] = []
    i, n = 0, len(data)
    starts: list[tuple[int, int]] = []  # (start code position, NAL start)
    while i + 3 <= n:
        j = data.find(b"\x00\x00\x01", i)
        if j < 0:
            break
        code_at = j - 1 if j > 0 and data[j - 1] == 0 else j
        starts.append((code_at, j + 3))
        i = j + 3
    for k, (_, nal_start) in enumerate(starts):
        nal_end = starts[k + 1][0] if k + 1 < len(starts) else n
        if nal_end > nal_start:
            nals.append(data[nal_start:nal_end])
    return nals


@dataclass(frozen=True)
class AccessUnit:
    """One coded picture rebuilt from RTP, in Annex-B.

    ``first_arrival_ns``/``arrival_ns``: receive times of its first and last packet;
    ``ssrc``: the stream it came in (its RTP timestamps are that sender's clock).
    """

    annexb: bytes
    rtp_timestamp: int
    first_arrival_ns: int
    arrival_ns: int
    has_idr: bool
    ssrc: int = 0


@dataclass(frozen=True)
class DepacketizerStats:
    packets: int = 0
    bad_packets: int = 0
    lost_packets: int = 0
    units: int = 0
    units_dropped: int = 0


class H264Depacketizer:
    """RFC 6184 receiver: RTP packets in, complete access units out.

    An access unit ends at the marker bit (or when the timestamp changes). A
    gap in sequence numbers corrupts the unit in progress, and every unit after
    it until the next IDR is dropped too: a decoder fed a picture whose
    references are missing paints garbage, and a servo loop must not see that.
    """

    def __init__(self, max_unit_bytes: int = 4_000_000) -> None:
        self._max_unit_bytes = max_unit_bytes
        self._nals: list[bytes] = []
        self._fu: bytearray | None = None
        self._ts: int | None = None
        self._first_ns = 0
        self._last_seq: int | None = None
        self._ssrc: int | None = None
        self._late_run = 0
        self._corrupt = False
        self._need_idr = True  # nothing decodes before the first IDR
        self.stats = DepacketizerStats()

    #: Consecutive "late" packets after which the sender is taken to have restarted
    #: with a lower sequence number (a reordered stray is one or two packets, not 8).
    RESYNC_AFTER_LATE = 8

    def _resync(self) -> None:
        """Forget the old stream: a restarted sender starts again at its next IDR."""
        self._nals = []
        self._fu = None
        self._ts = None
        self._last_seq = None
        self._late_run = 0
        self._need_idr = True

    def _bump(self, **d: int) -> None:
        self.stats = replace(self.stats, **{k: getattr(self.stats, k) + v for k, v in d.items()})

    def push(self, data: bytes, arrival_ns: int) -> list[AccessUnit]:
        """Feed one datagram; returns the access units it completed (0, 1 or 2)."""
        pkt = parse_rtp(data)
        if pkt is None:
            self._bump(bad_packets=1)
            return []
        self._bump(packets=1)
        out: list[AccessUnit] = []
        lost = 0
        if self._ssrc is not None and pkt.ssrc != self._ssrc:
            self._resync()  # a new stream (the drone or the fake restarted)
        self._ssrc = pkt.ssrc
        if self._last_seq is not None:
            lost = (pkt.seq - self._last_seq - 1) & 0xFFFF
            if lost >= 0x8000:  # late or duplicate: ignore it, unless the sender restarted
                self._late_run += 1
                if self._late_run < self.RESYNC_AFTER_LATE:
                    return out
                self._resync()
                lost = 0
        self._late_run = 0
        self._last_seq = pkt.seq
        if self._ts is not None and pkt.timestamp != self._ts and (self._nals or self._fu):
            # The previous unit never saw its marker packet: close it as corrupt.
            self._corrupt = True
            self._finish(arrival_ns)
        if lost:
            self._bump(lost_packets=lost)
            self._corrupt = True
            self._fu = None
        if not self._nals and self._fu is None:
            self._first_ns = arrival_ns
        self._ts = pkt.timestamp
        self._take_payload(pkt.payload)
        if pkt.marker:
            unit = self._finish(arrival_ns)
            if unit is not None:
                out.append(unit)
        return out

    def _take_payload(self, payload: bytes) -> None:
        nal_type = payload[0] & 0x1F
        if payload[0] & 0x80:  # forbidden_zero_bit set: not H.264
            self._corrupt = True
        elif 1 <= nal_type <= 23:
            self._nals.append(payload)
        elif nal_type == NAL_STAP_A:
            i = 1
            while i + 2 <= len(payload):
                (size,) = struct.unpack_from("!H", payload, i)
                i += 2
                if size == 0 or i + size > len(payload):
                    self._corrupt = True
                    break
                self._nals.append(payload[i : i + size])
                i += size
        elif nal_type == NAL_FU_A and len(payload) >= 2:
            indicator, header = payload[0], payload[1]
            start, end = bool(header & 0x80), bool(header & 0x40)
            if start:
                self._fu = bytearray([(indicator & 0xE0) | (header & 0x1F)])
            if self._fu is None:
                self._corrupt = True  # continuation without its start
                return
            self._fu += payload[2:]
            if end:
                self._nals.append(bytes(self._fu))
                self._fu = None
        else:
            self._corrupt = True  # STAP-B, MTAP, FU-B or a truncated FU-A
        if sum(len(n) for n in self._nals) > self._max_unit_bytes:
            self._corrupt = True
            self._nals.clear()

    def _finish(self, arrival_ns: int) -> AccessUnit | None:
        nals, corrupt, ts = self._nals, self._corrupt or self._fu is not None, self._ts
        self._nals, self._fu, self._corrupt = [], None, False
        if corrupt:
            self._need_idr = True
            self._bump(units_dropped=1)
            return None
        if not nals or ts is None:
            return None
        has_idr = any(n[0] & 0x1F == NAL_IDR for n in nals)
        if self._need_idr and not has_idr:
            self._bump(units_dropped=1)
            return None
        self._need_idr = False
        self._bump(units=1)
        annexb = b"".join(START_CODE + n for n in nals)
        return AccessUnit(annexb, ts, self._first_ns, arrival_ns, has_idr, self._ssrc or 0)


class H264Packetizer:
    """RFC 6184 sender: Annex-B access units in, RTP packets out (single NAL or FU-A)."""

    def __init__(self, ssrc: int, *, mtu: int = 1400, payload_type: int = H264_PAYLOAD_TYPE):
        if mtu < 100:
            raise ValueError(f"mtu must be at least 100 bytes, got {mtu}")
        self.ssrc = ssrc & 0xFFFFFFFF
        self.mtu = mtu
        self.payload_type = payload_type
        self._seq = 0

    def packetize(self, annexb: bytes, rtp_timestamp: int) -> list[bytes]:
        """The RTP packets of one access unit; the last one carries the marker bit."""
        payloads: list[bytes] = []
        max_payload = self.mtu - RTP_HEADER.size
        for nal in split_annexb(annexb):
            if len(nal) <= max_payload:
                payloads.append(nal)
                continue
            indicator = (nal[0] & 0xE0) | NAL_FU_A
            body = nal[1:]
            step = max_payload - 2
            for off in range(0, len(body), step):
                start = 0x80 if off == 0 else 0
                end = 0x40 if off + step >= len(body) else 0
                fu_header = start | end | (nal[0] & 0x1F)
                payloads.append(bytes([indicator, fu_header]) + body[off : off + step])
        packets = []
        for k, p in enumerate(payloads):
            packets.append(
                build_rtp(
                    p,
                    seq=self._seq,
                    timestamp=rtp_timestamp,
                    ssrc=self.ssrc,
                    marker=k == len(payloads) - 1,
                    payload_type=self.payload_type,
                )
            )
            self._seq = (self._seq + 1) & 0xFFFF
        return packets


def stream_video(
    grab: Callable[[int], tuple[NDArray[np.uint8], float] | None],
    send: Callable[[bytes], object],
    *,
    size_px: tuple[int, int],
    fps: int,
    ssrc: int,
    stop: threading.Event,
    clock: Callable[[], float],
    counters: dict[str, int],
) -> None:
    """Encode and send frames as RTP at ``fps`` until ``stop`` is set (a fake drone's camera).

    ``grab(index)`` gives frame ``index`` and its capture time in seconds, or None while
    the stream is off (the index then stays). Packets go through ``send``; a send that
    fails is dropped, as UDP would. ``counters["video_frames"]`` (and
    ``counters["video_packets"]`` and ``counters["video_octets"]``, when present: RTP
    payload bytes, what a sender report counts) count what went out. A late schedule is
    restarted from now rather than caught up, so a stall never turns into a burst.
    """
    encoder = H264Encoder(size_px[0], size_px[1], fps)
    packetizer = H264Packetizer(ssrc)
    schedule, index = FixedRate(1.0 / fps, clock()), 0
    while not stop.is_set():
        grabbed = grab(index)
        if grabbed is not None:
            image, t_s = grabbed
            unit = encoder.encode(image)
            if unit:
                for packet in packetizer.packetize(unit, int(t_s * RTP_CLOCK_HZ)):
                    with contextlib.suppress(OSError):
                        send(packet)
                    if "video_packets" in counters:
                        counters["video_packets"] += 1
                    if "video_octets" in counters:
                        counters["video_octets"] += len(packet) - RTP_HEADER.size
                counters["video_frames"] += 1
            index += 1
        now = clock()
        schedule.advance(now)
        stop.wait(max(0.0, schedule.next_s - now))


@dataclass(frozen=True)
class VideoFrame:
    """A decoded frame and its stamps (ns, from the receiver's clock).

    ``capture_ns``: its capture on the receiver's clock (RTCP), None while unknown.
    """

    image: NDArray[np.uint8]
    index: int
    rtp_timestamp: int
    first_arrival_ns: int
    arrival_ns: int
    decoded_ns: int
    capture_ns: int | None = None

    @property
    def latency_ns(self) -> int:
        """Arrival of the last packet -> decoded."""
        return self.decoded_ns - self.arrival_ns


def recv_datagram(sock: socket.socket, bufsize: int) -> bytes | None:
    """One datagram from a socket with a timeout, or None on the timeout or a socket
    error (a closed socket at stop, an ICMP refusal): the receiver loops go round and
    test their stop event again."""
    try:
        return sock.recv(bufsize)
    except OSError:  # TimeoutError included
        return None


class VideoReceiver:
    """Receive the RTP stream on ``port`` and decode it in a thread.

    Parameters
    ----------
    port : int or None
        Local UDP port (0 picks one; read ``.port``). None: no socket and no thread; the
        owner of the transport (the RTSP client) hands each packet to ``feed``.
    host : str
        Local address to bind.
    clock_ns : callable
        Nanosecond clock for the arrival and decode stamps.
    on_frame : callable, optional
        Called in the receiver thread with each ``VideoFrame``; must not block.
        Frames also go to a one-slot queue (newest wins) read by ``get_frame``.
    color : bool
        Decode to BGR instead of mono8 (ignored when ``decoder`` is given).
    on_unit : callable, optional
        Called in the receiver thread with every access unit handed to the decoder, in
        decoding order, and the newest frame decoded from it (None: none); must not
        block. What the frames are made of, for a consumer that keeps the stream.
    decoder : H264Decoder, optional
        The decoder to feed (one outlives a receiver when a stream restarts).
    control_port : int or None
        Local UDP port of the stream's RTCP (0 picks one; read ``.control_port``); None:
        no RTCP, no capture stamps. The exchange starts once ``set_control_peer`` names
        the drone's control port.
    """

    def __init__(
        self,
        port: int | None = 0,
        *,
        host: str = "127.0.0.1",
        clock_ns: Callable[[], int] = time.monotonic_ns,
        on_frame: Callable[[VideoFrame], None] | None = None,
        color: bool = False,
        on_unit: Callable[[AccessUnit, VideoFrame | None], None] | None = None,
        decoder: H264Decoder | None = None,
        control_port: int | None = None,
    ) -> None:
        self._clock_ns = clock_ns
        self._on_frame = on_frame
        self._on_unit = on_unit
        self._sock: socket.socket | None = None
        self.port = 0
        if port is not None:
            self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
            self._sock.bind((host, port))
            self._sock.settimeout(0.1)
            self.port = self._sock.getsockname()[1]
        self.depacketizer = H264Depacketizer()
        self.decoder = H264Decoder(color=color) if decoder is None else decoder
        self.frames_decoded = 0
        self._latest: queue.Queue[VideoFrame] = queue.Queue(1)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._rtcp: _RtcpLink | None = None
        self.captures_refused = 0
        if control_port is not None:
            self._rtcp = _RtcpLink(host, control_port, clock_ns, self._stop, self._report_block)
            self.control_port = self._rtcp.port
        else:
            self.control_port = 0
        if self._sock is not None:
            self._thread = threading.Thread(target=self._run, name="video-rx", daemon=True)
            self._thread.start()

    def set_control_peer(self, host: str, port: int) -> None:
        """Where the drone's RTCP is (its handshake's ``arstream2_server_control_port``)."""
        if self._rtcp is not None:
            self._rtcp.set_peer((host, port))

    @property
    def clock_synced(self) -> bool:
        """True once RTP timestamps map to capture times on our clock."""
        return self._rtcp is not None and self._rtcp.synced

    def clock_stats(self) -> dict[str, object]:
        """The RTCP side: synced or not, the clock offset and round trip, what came in."""
        stats: dict[str, object] = {"rtcp": self._rtcp is not None}
        if self._rtcp is not None:
            stats.update(self._rtcp.stats())
        stats["captures_refused"] = self.captures_refused
        return stats

    def _report_block(self) -> ReportBlock | None:
        """The reception report the RR carries (None before the first packet)."""
        dp = self.depacketizer
        ssrc, seq = dp._ssrc, dp._last_seq
        if ssrc is None or seq is None:
            return None
        lost = dp.stats.lost_packets
        return ReportBlock(ssrc, 0, min(lost, 0xFFFFFF), seq, 0, 0, 0)

    def _capture_ns(self, unit: AccessUnit) -> int | None:
        """The unit's capture on our clock, or None (unknown, or not plausible)."""
        if self._rtcp is None:
            return None
        capture_us = self._rtcp.capture_us(unit.rtp_timestamp, unit.ssrc)
        if capture_us is None:
            return None
        capture_ns = round(capture_us * 1e3)
        age_ns = unit.first_arrival_ns - capture_ns
        if not -CAPTURE_AFTER_ARRIVAL_NS <= age_ns <= MAX_CAPTURE_AGE_NS:
            # Captured after it arrived, or ages ago: the clock relation is off (a stale
            # sender report, a restarted drone), so this frame keeps its arrival stamp.
            self.captures_refused += 1
            return None
        return capture_ns

    def _run(self) -> None:
        assert self._sock is not None
        while not self._stop.is_set():
            data = recv_datagram(self._sock, 65535)
            if data is not None:
                self.feed(data)

    def feed(self, data: bytes) -> None:
        """One RTP packet, stamped now: depacketise, decode, deliver (one thread only)."""
        for unit in self.depacketizer.push(data, self._clock_ns()):
            frame = None
            capture_ns = self._capture_ns(unit)
            for image in self.decoder.decode(unit.annexb):
                frame = VideoFrame(
                    image,
                    self.frames_decoded,
                    unit.rtp_timestamp,
                    unit.first_arrival_ns,
                    unit.arrival_ns,
                    self._clock_ns(),
                    capture_ns,
                )
                self.frames_decoded += 1
                self._deliver(frame)
            if self._on_unit is not None:
                try:
                    self._on_unit(unit, frame)
                except Exception:
                    log.exception("on_unit callback failed")

    def _deliver(self, frame: VideoFrame) -> None:
        with contextlib.suppress(queue.Empty):
            self._latest.get_nowait()
        with contextlib.suppress(queue.Full):
            self._latest.put_nowait(frame)
        if self._on_frame is not None:
            try:
                self._on_frame(frame)
            except Exception:
                log.exception("on_frame callback failed")

    def get_frame(self, timeout_s: float | None = None) -> VideoFrame | None:
        """The newest frame not yet taken, or None after ``timeout_s``."""
        try:
            return self._latest.get(timeout=timeout_s)
        except queue.Empty:
            return None

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self._sock is not None:
            self._sock.close()
        if self._rtcp is not None:
            self._rtcp.close()

    def __enter__(self) -> VideoReceiver:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


#: A capture stamp may exceed its arrival by this much (clock-offset error) and no more.
CAPTURE_AFTER_ARRIVAL_NS = 5_000_000
#: A capture older than this at arrival is taken as a broken clock relation.
MAX_CAPTURE_AGE_NS = 5_000_000_000
#: Clock-delta requests: this often until the clock is synced, then the slower period.
SYNC_FAST_PERIOD_S = 0.02
SYNC_PERIOD_S = 0.5
#: Receiver reports, seconds apart.
RR_PERIOD_S = 1.0


class _RtcpLink:
    """The receiver's RTCP socket and thread: clock-delta requests, RRs, what comes back."""

    def __init__(
        self,
        host: str,
        port: int,
        clock_ns: Callable[[], int],
        stop: threading.Event,
        report_block: Callable[[], ReportBlock | None],
    ) -> None:
        self._clock_ns = clock_ns
        self._stop = stop
        self._report_block = report_block
        self._lock = threading.Lock()
        self._sync = ClockSync(random.getrandbits(32))
        self._peer: tuple[str, int] | None = None
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind((host, port))
        self.port: int = self._sock.getsockname()[1]
        self._logged_bad = False
        self._thread = threading.Thread(target=self._run, name="video-rtcp", daemon=True)
        self._thread.start()

    def set_peer(self, peer: tuple[str, int]) -> None:
        with self._lock:
            self._peer = peer

    @property
    def synced(self) -> bool:
        with self._lock:
            return self._sync.synced

    def capture_us(self, rtp_timestamp: int, ssrc: int) -> float | None:
        with self._lock:
            return self._sync.capture_us(rtp_timestamp, ssrc)

    def stats(self) -> dict[str, object]:
        with self._lock:
            sync = self._sync
            best = sync.estimator.best()
            return {
                "synced": sync.synced,
                "clock_delta_ms": None if best is None else round(best.delta_us * 1e-3, 3),
                "rtt_ms": None if best is None else round(best.rtt_us * 1e-3, 3),
                "sender_reports": sync.sender_report is not None,
                "rtcp_rx": sync.packets_rx,
                "rtcp_bad": sync.packets_bad,
                "rtt_refused": sync.estimator.refused,
            }

    def _send(self, data: bytes) -> None:
        peer = self._peer
        if peer is not None:
            with contextlib.suppress(OSError):  # as UDP would
                self._sock.sendto(data, peer)

    def _run(self) -> None:
        next_request_s = next_rr_s = 0.0
        while not self._stop.is_set():
            now_ns = self._clock_ns()
            now_s = now_ns * 1e-9
            with self._lock:
                ready = self._peer is not None
                synced = self._sync.synced
                request = (
                    self._sync.request(now_ns // 1000)
                    if ready and now_s >= next_request_s
                    else None
                )
            if request is not None:
                self._send(request)
                next_request_s = now_s + (SYNC_PERIOD_S if synced else SYNC_FAST_PERIOD_S)
            if ready and now_s >= next_rr_s:
                with self._lock:
                    rr = self._sync.receiver_report(self._report_block())
                self._send(rr)
                next_rr_s = now_s + RR_PERIOD_S
            wait_s = min(next_request_s, next_rr_s) - now_s if ready else 0.1
            self._sock.settimeout(min(0.1, max(0.001, wait_s)))
            data = recv_datagram(self._sock, 2048)
            if data is None:
                continue
            with self._lock:
                self._sync.on_datagram(data, self._clock_ns() // 1000)
                error = self._sync.last_error
            if error and not self._logged_bad:
                log.warning("bad RTCP datagram from the drone (logged once): %s", error)
                self._logged_bad = True

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._sock.close()
