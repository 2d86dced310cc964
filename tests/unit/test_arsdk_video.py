"""RTP H.264 (RFC 6184) depacketisation, the libx264 -> h264 round trip, the stream's pacing."""

import numpy as np
import pytest

from helipad.h264 import H264Decoder, H264Encoder
from services.bebop_bridge.video import (
    H264Depacketizer,
    H264Packetizer,
    build_rtp,
    parse_rtp,
    split_annexb,
    stream_video,
)
from tests.timing import SteppedClock, SteppedStop

SPS = bytes([0x67, 0x42, 0x00, 0x1F, 0xAA])
PPS = bytes([0x68, 0xCE, 0x3C, 0x80])
IDR = bytes([0x65]) + bytes(range(200))
P_SLICE = bytes([0x41]) + bytes(range(100))


def rtp(payload: bytes, seq: int, ts: int = 3000, marker: bool = False) -> bytes:
    return build_rtp(payload, seq=seq, timestamp=ts, ssrc=0xBEB0, marker=marker)


def test_rtp_header_is_parsed_as_written():
    wire = bytes.fromhex("80e0 0102 00000bb8 0000beb0") + b"\x65\x01"
    pkt = parse_rtp(wire)
    assert pkt is not None
    assert (pkt.seq, pkt.timestamp, pkt.ssrc, pkt.marker, pkt.payload_type) == (
        0x0102,
        3000,
        0xBEB0,
        True,
        96,
    )
    assert pkt.payload == b"\x65\x01"
    assert rtp(b"\x65\x01", 0x0102, marker=True) == wire


@pytest.mark.parametrize(
    "wire",
    [
        b"",
        b"\x80\x60\x00",
        bytes.fromhex("40e0 0102 00000bb8 0000beb0 65"),  # version 1
        bytes.fromhex("a0e0 0102 00000bb8 0000beb0 65 00"),
    ],  # padding byte 0
)
def test_malformed_rtp_is_rejected(wire):
    assert parse_rtp(wire) is None


def test_stap_a_and_fu_a_rebuild_the_annexb_access_unit():
    dep = H264Depacketizer()
    stap = bytes([0x78]) + len(SPS).to_bytes(2, "big") + SPS + len(PPS).to_bytes(2, "big") + PPS
    fu_indicator = (IDR[0] & 0xE0) | 28
    parts = [IDR[1:80], IDR[80:160], IDR[160:]]
    packets = [rtp(stap, 10)]
    for k, part in enumerate(parts):
        header = (0x80 if k == 0 else 0) | (0x40 if k == 2 else 0) | (IDR[0] & 0x1F)
        packets.append(rtp(bytes([fu_indicator, header]) + part, 11 + k, marker=k == 2))
    units = []
    for i, p in enumerate(packets):
        units += dep.push(p, arrival_ns=1000 + i)
    assert len(units) == 1
    unit = units[0]
    start = b"\x00\x00\x00\x01"
    assert unit.annexb == start + SPS + start + PPS + start + IDR
    assert unit.has_idr and unit.first_arrival_ns == 1000 and unit.arrival_ns == 1003


def test_a_lost_packet_drops_frames_until_the_next_idr():
    dep = H264Depacketizer()
    assert len(dep.push(rtp(IDR, 0, ts=0, marker=True), 0)) == 1
    # P frame split in two FU-A packets, the first one lost (seq 1 missing).
    fu = bytes([(P_SLICE[0] & 0xE0) | 28])
    assert dep.push(rtp(fu + bytes([0x40 | 1]) + P_SLICE[50:], 2, ts=3000, marker=True), 1) == []
    assert dep.push(rtp(P_SLICE, 3, ts=6000, marker=True), 2) == []  # refs broken
    assert len(dep.push(rtp(IDR, 4, ts=9000, marker=True), 3)) == 1  # recovered
    assert dep.stats.lost_packets == 1 and dep.stats.units_dropped == 2


def test_nothing_is_delivered_before_the_first_idr():
    dep = H264Depacketizer()
    assert dep.push(rtp(P_SLICE, 0, marker=True), 0) == []
    assert len(dep.push(rtp(IDR, 1, ts=6000, marker=True), 1)) == 1


def test_duplicates_and_garbage_do_not_break_the_stream():
    dep = H264Depacketizer()
    dep.push(rtp(IDR, 5, ts=0, marker=True), 0)
    assert dep.push(rtp(IDR, 5, ts=0, marker=True), 1) == []  # duplicate
    assert dep.push(b"\x00garbage", 2) == []
    assert len(dep.push(rtp(P_SLICE, 6, ts=3000, marker=True), 3)) == 1
    assert dep.stats.bad_packets == 1


def test_split_annexb_handles_3_and_4_byte_start_codes():
    stream = b"\x00\x00\x00\x01" + SPS + b"\x00\x00\x01" + PPS + b"\x00\x00\x00\x01" + IDR
    assert split_annexb(stream) == [SPS, PPS, IDR]


def test_encoded_frames_survive_packetisation_and_decode_at_856x480():
    rng = np.random.default_rng(7)
    enc, pk = H264Encoder(), H264Packetizer(1, mtu=1200)
    dep, dec = H264Depacketizer(), H264Decoder()
    errors, decoded, max_packet = [], 0, 0
    for i in range(12):
        image = np.full((480, 856), 90, np.uint8)
        image[100:300, 50 + 20 * i : 250 + 20 * i] = 220
        image[350:420, :] = rng.integers(0, 255, (70, 856), dtype=np.uint8)
        packets = pk.packetize(enc.encode(image), 3000 * i)
        max_packet = max(max_packet, *(len(p) for p in packets))
        for p in packets:
            for unit in dep.push(p, i):
                for out in dec.decode(unit.annexb):
                    decoded += 1
                    assert out.shape == (480, 856) and out.dtype == np.uint8
                    errors.append(np.abs(out[100:300].astype(int) - image[100:300]).mean())
    assert decoded == 12  # zerolatency + no frame threads: one frame out per frame in
    assert max(errors) < 3.0
    assert max_packet <= 1200


def test_decoder_counts_garbage_instead_of_raising():
    dec = H264Decoder()
    assert dec.decode(b"\x00\x00\x00\x01\x65" + b"\xff" * 50) == []


def test_encoder_rejects_the_wrong_image_size():
    with pytest.raises(ValueError, match="856"):
        H264Encoder().encode(np.zeros((10, 10), np.uint8))


def test_a_sender_restarted_with_a_lower_sequence_number_is_resynced_at_its_idr():
    dep = H264Depacketizer()
    for seq in range(200, 210):
        dep.push(rtp(IDR if seq == 200 else P_SLICE, seq, ts=3000 * seq, marker=True), seq)
    # The fake (same SSRC) restarts at seq 0: a few strays are ignored as late, a run resyncs.
    delivered = []
    for seq in range(0, 12):
        payload = IDR if seq == 9 else P_SLICE
        delivered += dep.push(rtp(payload, seq, ts=90_000 + 3000 * seq, marker=True), 1000 + seq)
    assert len(delivered) == 3  # the IDR at seq 9 and the two P frames after it
    assert delivered[0].has_idr


def test_a_new_ssrc_starts_a_new_stream():
    dep = H264Depacketizer()
    dep.push(rtp(IDR, 500, ts=0, marker=True), 0)
    other = build_rtp(IDR, seq=3, timestamp=10, ssrc=0x1234, marker=True)
    assert len(dep.push(other, 1)) == 1


def test_one_late_stray_packet_is_still_ignored():
    dep = H264Depacketizer()
    dep.push(rtp(IDR, 50, ts=0, marker=True), 0)
    assert dep.push(rtp(P_SLICE, 49, ts=3000, marker=True), 1) == []
    assert len(dep.push(rtp(P_SLICE, 51, ts=6000, marker=True), 2)) == 1


def _stream(
    seconds: float,
    fps: int = 30,
    render_s: dict[int, float] | None = None,
    off: frozenset[float] = frozenset(),
) -> tuple[list[float], list[bytes], dict]:
    """Run ``stream_video`` on stepped time; return the instants frames were grabbed at.

    ``render_s[index]`` makes grabbing that frame take that long; while the stepped time
    is in ``off`` (rounded to ms) the stream is off. The stop falls a microsecond before
    ``seconds``, so float sums never decide whether the last instant counts.
    """
    clock = SteppedClock()
    grabbed: list[float] = []
    packets: list[bytes] = []
    counters = {"video_frames": 0, "video_packets": 0}
    image = np.full((48, 64), 90, np.uint8)

    def grab(index: int) -> tuple[np.ndarray, float] | None:
        if round(clock.t_s, 3) in off:
            return None
        grabbed.append(clock.t_s)
        clock.advance((render_s or {}).get(index, 0.0))
        return image, clock.t_s

    stop = SteppedStop(clock, seconds - 1e-6)
    stream_video(
        grab,
        packets.append,
        size_px=(64, 48),
        fps=fps,
        ssrc=1,
        stop=stop,
        clock=clock,
        counters=counters,
    )
    return grabbed, packets, counters


def test_the_stream_grabs_a_frame_at_every_instant_of_its_frame_rate():
    grabbed, packets, counters = _stream(1.0)
    assert grabbed == pytest.approx([k / 30 for k in range(30)], abs=1e-9)
    assert counters["video_frames"] == 30  # one access unit per frame (zerolatency)
    assert counters["video_packets"] == len(packets) >= 30


def test_a_slow_frame_delays_the_next_one_without_a_burst_to_catch_up():
    grabbed, _, _ = _stream(0.5, render_s={3: 0.2})  # frame 3 took 200 ms: 6 instants missed
    late_s = 3 / 30 + 0.2
    assert grabbed[:4] == pytest.approx([0, 1 / 30, 2 / 30, 3 / 30], abs=1e-9)
    after = [late_s + k / 30 for k in range(1, len(grabbed) - 3)]
    assert grabbed[4:] == pytest.approx(after, abs=1e-9)


def test_while_the_stream_is_off_no_frame_is_sent_and_the_schedule_goes_on():
    off = frozenset(round(k / 30, 3) for k in range(5, 10))
    grabbed, _, counters = _stream(0.5, off=off)
    assert grabbed == pytest.approx([k / 30 for k in range(15) if not 5 <= k < 10], abs=1e-9)
    assert counters["video_frames"] == 10
