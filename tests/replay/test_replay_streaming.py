"""Replay streams a recording: its memory is a window of the file, not the file.

Long synthetic recordings written by ``RunWriter`` in ``tmp_path`` are replayed
in-process under ``tracemalloc``; the peak of what Python allocates (payloads, frames,
decoded images, the index) must stay a small part of the camera's bytes, which the
replay used to hold whole. Payloads read back on demand are the recorded bytes, in any
order and with any compression, and a file that changes under a replay is refused.
"""

from __future__ import annotations

import hashlib
import tracemalloc
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import cv2
import numpy as np
import pytest

import schemas
from helipad.h264 import H264Encoder
from schemas import keys
from schemas.messages import CameraImage, CameraVideo
from services.mcaptools.writer import RunWriter, WriterParams
from services.replay.mcapstream import walk
from services.replay.recording import (
    HELD_MAX_BYTES,
    PayloadReader,
    ReplayError,
    load_recording,
)
from services.replay.run import ReplayRequest, replay
from services.replay.video import has_idr

T0 = 1_700_000_000_000_000_000
PERIOD_NS = 33_333_333
IMAGE_KEY = keys.key_expr("camera/image")
VIDEO_KEY = keys.key_expr("camera/video")
T = TypeVar("T")


def texture(width: int, height: int) -> np.ndarray:
    rng = np.random.default_rng(3)
    return cv2.resize(rng.integers(0, 255, (height // 8, width // 8), np.uint8), (width, height))


def frame(base: np.ndarray, k: int) -> bytes:
    """Frame ``k``: the texture moved 3 px a frame, a ``camera/image`` payload."""
    return schemas.encode(
        CameraImage.from_array(np.roll(base, 3 * k, axis=1), T0 + k * PERIOD_NS, k)
    )


def write_frames(path: Path, n: int, width: int, height: int, **params: object) -> str:
    """``n`` raw frames and an altitude a second; the frames' digest."""
    base = texture(width, height)
    digest = hashlib.sha256()
    with RunWriter(path, WriterParams(view=False, **params)) as writer:  # type: ignore[arg-type]
        for k in range(n):
            payload = frame(base, k)
            digest.update(payload)
            writer.write(IMAGE_KEY, payload, T0 + k * PERIOD_NS + 1_000_000)
            if k % 30 == 0:
                altitude = schemas.Altitude(T0 + k * PERIOD_NS, k // 30, 4.0, "sim")
                writer.write(
                    keys.key_expr("altitude"), schemas.encode(altitude), T0 + k * PERIOD_NS
                )
    return digest.hexdigest()


def peak_of(run: Callable[[], T]) -> tuple[T, int]:
    """``run()``'s result and the peak of what Python allocated meanwhile (bytes)."""
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        result = run()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return result, peak


def test_a_long_raw_recording_replays_in_a_window_not_the_whole_camera(tmp_path: Path) -> None:
    # 1200 frames of 428x240 (123 MB of payload): the same ratio as 300 MB of 856x480
    # frames, whose replay must stay under 100 MB; the bound here is a fifth.
    n, width, height = 1200, 428, 240
    path = tmp_path / "long.mcap"
    digest = write_frames(path, n, width, height)
    camera_bytes = n * width * height
    summary, peak = peak_of(lambda: replay(ReplayRequest(str(path))))
    assert summary["sent"]["tracker camera/image"] == n  # every frame delivered, none lost
    assert summary["frames"] == n
    assert peak < camera_bytes / 5, f"peak {peak / 1e6:.1f} MB for {camera_bytes / 1e6:.0f} MB"
    # What a reader hands out is the recorded bytes, in log-time order.
    recording = load_recording(path)
    got = hashlib.sha256()
    with PayloadReader() as reader:
        for m in recording.by_name("camera/image"):
            got.update(reader.payload(m))
    assert got.hexdigest() == digest


def test_decoded_video_frames_are_made_on_demand_not_kept(tmp_path: Path) -> None:
    # The bridge's units (exact replay): 240 decoded 856x480 frames are 99 MB.
    n = 240
    base = texture(856, 480)
    encoder = H264Encoder(keyint=30)
    path = tmp_path / "video.mcap"
    with RunWriter(path, WriterParams(view=False)) as writer:
        for k in range(n):
            unit = encoder.encode(np.roll(base, 3 * k, axis=1))
            stamp = T0 + k * PERIOD_NS
            video = CameraVideo(stamp, k, "h264", has_idr(unit), "mono8", unit)
            writer.write(VIDEO_KEY, schemas.encode(video), stamp + 1_000_000)
    summary, peak = peak_of(lambda: replay(ReplayRequest(str(path))))
    assert summary["video"]["exact"] and summary["video"]["frames"] == n
    assert summary["sent"]["tracker camera/image"] == n
    decoded_bytes = n * 856 * 480
    # The tracker keeps its last 30 frames (12 MB) for catch-up, as it does live.
    assert peak < decoded_bytes / 3, f"peak {peak / 1e6:.1f} MB for {decoded_bytes / 1e6:.0f} MB"

    def index_and_read() -> int:
        with PayloadReader() as reader:
            return sum(len(reader.payload(m)) for m in load_recording(path).messages)

    total, peak = peak_of(index_and_read)
    assert total > decoded_bytes  # every frame decoded (with its header)
    assert peak < decoded_bytes / 20, f"reading took {peak / 1e6:.1f} MB"


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_payloads_read_on_demand_are_the_recorded_bytes_in_any_order(
    tmp_path: Path, compression: str
) -> None:
    path = tmp_path / "run.mcap"
    n = 90
    write_frames(path, n, 160, 120, compression=compression, chunk_duration_s=0.5)
    base = texture(160, 120)
    frames = load_recording(path).by_name("camera/image")
    assert len(frames) == n and all(m.data is None for m in frames)  # left in the file
    assert len({m.ref.at.chunk for m in frames if m.ref is not None}) > 3  # type: ignore[union-attr]
    order = [*range(n - 1, -1, -7), *range(0, n, 2), 5, 5, 4]  # back, forth, repeated
    with PayloadReader() as reader:
        for k in order:
            assert reader.payload(frames[k]) == frame(base, k)
    assert frames[7].payload == frame(base, 7)  # the shared reader of ``payload``


def test_a_message_outside_any_chunk_is_read_back_too(tmp_path: Path) -> None:
    from mcap.writer import Writer

    base = texture(160, 120)
    path = tmp_path / "flat.mcap"
    with open(path, "wb") as f:
        writer = Writer(f, use_chunking=False)
        writer.start()
        channel = writer.register_channel(IMAGE_KEY, "msgpack", 0)
        for k in range(3):
            writer.add_message(channel, T0 + k, frame(base, k), T0 + k)
        writer.finish()
    frames = load_recording(path).by_name("camera/image")
    assert [m.ref.at.chunk for m in frames if m.ref is not None] == [-1, -1, -1]  # type: ignore[union-attr]
    with PayloadReader() as reader:
        assert [reader.payload(m) for m in reversed(frames)] == [frame(base, k) for k in (2, 1, 0)]


def test_small_payloads_are_kept_with_the_index(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    write_frames(path, 31, 160, 120)
    altitudes = load_recording(path).by_name("altitude")
    assert len(altitudes) == 2
    assert all(m.ref is None and m.data and len(m.data) <= HELD_MAX_BYTES for m in altitudes)


def _one_line_refusal(path: Path) -> str:
    with pytest.raises(ReplayError) as info:
        load_recording(path)
    text = str(info.value)
    assert "\n" not in text
    return text


def test_broken_files_are_refused_in_one_line_with_the_reason(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    write_frames(path, 60, 160, 120, chunk_duration_s=0.5)
    data = path.read_bytes()
    chunks: list = []
    list(walk(path, chunks))
    assert len(chunks) >= 3
    # Unfinished: a recorder killed after its second chunk (whole chunks, no footer).
    cut = chunks[1].data_offset + chunks[1].data_length
    (tmp_path / "killed.mcap").write_bytes(data[:cut])
    text = _one_line_refusal(tmp_path / "killed.mcap")
    assert "not a finished recording" in text and "without a footer" in text
    assert "helipad mcap recover" in text
    # Truncated inside a chunk.
    (tmp_path / "cut.mcap").write_bytes(data[: chunks[1].data_offset + 100])
    text = _one_line_refusal(tmp_path / "cut.mcap")
    assert "not a finished recording" in text and "cut off" in text
    # A chunk whose bytes changed: it fails to decompress or its CRC.
    bad = bytearray(data)
    bad[chunks[1].data_offset + chunks[1].data_length // 2] ^= 0xFF
    (tmp_path / "corrupt.mcap").write_bytes(bytes(bad))
    text = _one_line_refusal(tmp_path / "corrupt.mcap")
    assert "not a finished recording (1 corrupt chunks)" in text
    # Not MCAP at all, and empty.
    (tmp_path / "frame.png").write_bytes(cv2.imencode(".png", texture(64, 48))[1].tobytes())
    assert "not an MCAP file" in _one_line_refusal(tmp_path / "frame.png")
    (tmp_path / "empty.mcap").write_bytes(b"")
    assert "empty file" in _one_line_refusal(tmp_path / "empty.mcap")


def test_a_file_changed_under_a_replay_is_refused_not_misread(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    write_frames(path, 30, 160, 120)
    recording = load_recording(path)
    write_frames(path, 30, 200, 100)  # another camera size: other offsets
    with PayloadReader() as reader, pytest.raises(ReplayError, match="changed since"):
        for m in recording.by_name("camera/image"):
            reader.payload(m)


def test_a_bus_replay_of_a_file_changed_under_it_stops_with_the_reason(tmp_path: Path) -> None:
    import zenoh

    from services.common.zenoh_config import build_config
    from services.replay import engine, plan

    path = tmp_path / "run.mcap"
    write_frames(path, 30, 160, 120)
    recording = load_recording(path)
    the_plan = plan.build_plan(recording, ("camera/image",), compare=False)
    write_frames(path, 30, 200, 100)
    config = build_config(mode="peer", listen=["tcp/127.0.0.1:0"], multicast_scouting=False, env={})
    options = engine.ReplayOptions(fast=True, match_timeout_s=0.1, frame_timeout_s=0.1)
    with zenoh.open(config) as session, pytest.raises(ReplayError, match="changed since"):
        engine.run_replay(session, the_plan, options, collect_vehicles=[recording.vehicle])


def _search_frame(seq: int, shift: int) -> bytes:
    rng = np.random.default_rng(seq)
    image = np.roll(rng.integers(0, 255, (240, 320), np.uint8), shift, axis=1)
    jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes()
    frame = schemas.SearchFrame(T0 + seq, seq, 320, 240, 640, 480, "jpeg", jpeg)
    return schemas.encode(frame)


def test_large_outputs_are_compared_condensed_with_the_same_verdicts() -> None:
    from services.replay.compare import Condensed, compare_outputs, condense

    recorded = [_search_frame(k, 0) for k in range(4)]
    assert all(len(p) > HELD_MAX_BYTES for p in recorded)
    kept = condense("camera/search", recorded[0])
    assert isinstance(kept, Condensed) and len(kept.msg.data) == 32  # a digest, not the JPEG
    assert condense("track", b"\x80") == b"\x80"  # small messages stay whole
    changed = [*recorded[:2], _search_frame(2, 5), recorded[3]]  # frame 2's pixels differ
    for fresh in (recorded, changed):
        whole = compare_outputs({"camera/search": recorded}, {"camera/search": fresh})
        both = compare_outputs(
            {"camera/search": [condense("camera/search", p) for p in recorded]},
            {"camera/search": [condense("camera/search", p) for p in fresh]},
        )
        mixed = compare_outputs(
            {"camera/search": recorded},
            {"camera/search": [condense("camera/search", p) for p in fresh]},
        )
        assert whole.to_dict() == both.to_dict() == mixed.to_dict()
    assert whole.per_key["camera/search"].different == 1
    assert whole.first_differences() == ["camera/search seq 2: data bytes differ"]
