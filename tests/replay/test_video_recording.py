"""The camera kept as H.264 in a run file, and decoded back by replay.

Real MCAP files written by ``RunWriter`` and read back by ``load_recording``; the
access units are real libx264 output and are decoded with the bridge's own decoder,
so "the replayed frames are the live ones" is checked byte for byte.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader

import schemas
from helipad.h264 import H264Decoder, H264Encoder
from schemas import keys
from schemas.fields import InvalidMessage
from schemas.messages import CameraImage, CameraVideo
from services.mcaptools.video import decode_video, encode_video, video_schema
from services.mcaptools.writer import RunWriter, WriterParams
from services.replay.recording import load_recording
from services.replay.video import has_idr

VIDEO_KEY = keys.key_expr("camera/video")
IMAGE_KEY = keys.key_expr("camera/image")
T0 = 1_700_000_000_000_000_000
PERIOD_NS = 33_333_333


def scene(k: int) -> np.ndarray:
    """A textured frame that moves by 3 px a frame (P-frames carry real motion)."""
    rng = np.random.default_rng(1)
    base = cv2.resize(rng.integers(0, 255, (60, 107), np.uint8), (856, 480))
    return np.roll(base, 3 * k, axis=1)


def live_stream(n: int, keyint: int = 10) -> list[tuple[CameraVideo, bytes]]:
    """What the bridge publishes: each unit, and the ``camera/image`` payload decoded from it."""
    encoder = H264Encoder(keyint=keyint)
    decoder = H264Decoder()
    out = []
    for k in range(n):
        unit = encoder.encode(scene(k))
        image = decoder.decode(unit)[-1]
        stamp = T0 + k * PERIOD_NS
        video = CameraVideo(stamp, k, "h264", has_idr(unit), "mono8", unit)
        out.append((video, schemas.encode(CameraImage.from_array(image, stamp, k))))
    return out


def write(path: Path, items: list[tuple[str, bytes]], **params: object) -> None:
    with RunWriter(path, WriterParams(**params)) as writer:  # type: ignore[arg-type]
        for i, (key, payload) in enumerate(items):
            writer.write(key, payload, T0 + i * 1_000_000)


def interleaved(stream: list[tuple[CameraVideo, bytes]]) -> list[tuple[str, bytes]]:
    items = []
    for video, image in stream:
        items += [(VIDEO_KEY, schemas.encode(video)), (IMAGE_KEY, image)]
    return items


def channels(path: Path) -> dict[str, tuple[str, str, int, dict[str, str]]]:
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    counts = summary.statistics.channel_message_counts
    return {
        c.topic: (
            c.message_encoding,
            summary.schemas[c.schema_id].name if c.schema_id else "",
            counts.get(cid, 0),
            dict(c.metadata),
        )
        for cid, c in summary.channels.items()
    }


def replayed_frames(path: Path) -> list[bytes]:
    return [m.payload for m in load_recording(path).by_name("camera/image")]


def test_compressed_video_messages_round_trip_through_foxglove_protobuf() -> None:
    data = b"\x00\x00\x00\x01\x65" + bytes(range(256)) * 3
    stamp = 1_700_000_000_987_654_321
    msg = decode_video(encode_video(stamp, data))
    assert (msg.stamp_ns, msg.data, msg.format, msg.frame_id) == (stamp, data, "h264", "camera")
    name, encoding, schema = video_schema()
    assert (name, encoding) == ("foxglove.CompressedVideo", "protobuf") and schema


@pytest.mark.parametrize("cut", [1, 3, 10, -1])
def test_a_truncated_compressed_video_message_is_a_value_error(cut: int) -> None:
    buf = encode_video(T0, b"\x00\x00\x00\x01\x65" + b"x" * 300)
    with pytest.raises(ValueError):
        decode_video(buf[:cut])


def test_bridge_units_replace_the_raw_frames_and_replay_decodes_the_same_bytes(
    tmp_path: Path,
) -> None:
    stream = live_stream(25)
    path = tmp_path / "run.mcap"
    write(path, interleaved(stream))
    found = channels(path)
    assert IMAGE_KEY not in found  # no raw frame written: the video carries them all
    encoding, schema, count, meta = found[VIDEO_KEY]
    assert (encoding, schema, count) == ("protobuf", "foxglove.CompressedVideo", 25)
    assert meta["source"] == "bridge" and meta["image_encoding"] == "mono8"
    recording = load_recording(path)
    assert replayed_frames(path) == [image for _, image in stream]
    assert recording.video is not None and recording.video.exact
    assert recording.video.frames == 25


def test_a_frame_heard_before_its_unit_is_kept_raw_and_replayed_once(tmp_path: Path) -> None:
    stream = live_stream(6)
    items = interleaved(stream)
    items[2], items[3] = items[3], items[2]  # frame 1 before unit 1
    path = tmp_path / "run.mcap"
    write(path, items)
    assert channels(path)[IMAGE_KEY][2] == 1
    recording = load_recording(path)
    assert replayed_frames(path) == [image for _, image in stream]
    assert recording.video is not None and recording.video.frames_already_raw == 1


def test_units_lost_from_the_file_skip_frames_to_the_next_idr_and_are_counted(
    tmp_path: Path,
) -> None:
    stream = live_stream(25, keyint=10)
    kept = [s for k, s in enumerate(stream) if k != 4]  # unit 4 never reached the recorder
    path = tmp_path / "run.mcap"
    write(path, [(VIDEO_KEY, schemas.encode(v)) for v, _ in kept])
    recording = load_recording(path)
    stats = recording.video
    assert stats is not None and not stats.exact
    assert stats.units_lost == 1 and stats.skipped_to_idr == 5  # units 5..9, IDR at 10
    frames = {schemas.decode(m.payload, CameraImage).seq: m.payload for m in recording.messages}
    assert sorted(frames) == [0, 1, 2, 3, *range(10, 25)]
    assert all(frames[k] == stream[k][1] for k in frames)  # what is decoded is exact


def test_a_corrupt_video_message_is_counted_and_the_stream_resumes_at_an_idr(
    tmp_path: Path,
) -> None:
    stream = live_stream(15, keyint=5)
    path = tmp_path / "run.mcap"
    with RunWriter(path, WriterParams()) as writer:
        for i, (video, _) in enumerate(stream):
            writer.write(VIDEO_KEY, schemas.encode(video), T0 + i * 1_000_000)
    # The file's own bytes are guarded by chunk CRCs; corrupt what a buggy writer would:
    # rewrite message 2 as truncated protobuf through the writer's own video path.
    corrupt = tmp_path / "corrupt.mcap"
    with RunWriter(corrupt, WriterParams()) as writer:
        for i, (video, _) in enumerate(stream):
            data = encode_video(video.stamp_ns, video.data)
            if i == 2:
                data = data[: len(data) // 2]
            meta = {
                "kind": "video",
                "key": "camera/video",
                "source": "bridge",
                "image_encoding": "mono8",
                "exact": "true",
            }
            writer._add_video(VIDEO_KEY, meta, T0 + i * 1_000_000, data, video.stamp_ns, i)
    recording = load_recording(corrupt)
    stats = recording.video
    assert stats is not None and stats.bad_messages == 1 and stats.skipped_to_idr == 2
    seqs = [schemas.decode(m.payload, CameraImage).seq for m in recording.messages]
    assert seqs == [0, 1, *range(5, 15)]
    assert [m.payload for m in recording.messages] == [stream[k][1] for k in (0, 1, *range(5, 15))]


def test_a_truncated_access_unit_is_a_counted_decode_error_as_live_never_a_crash(
    tmp_path: Path,
) -> None:
    stream = live_stream(12, keyint=6)
    broken = stream[3][0]
    cut = CameraVideo(broken.stamp_ns, 3, "h264", False, "mono8", broken.data[:40])
    live = H264Decoder()  # the live decoder fed the same units: what the bridge published
    published = []
    for k, (video, _) in enumerate(stream):
        unit = cut if k == 3 else video
        images = live.decode(unit.data)
        if images:
            published.append(
                schemas.encode(CameraImage.from_array(images[-1], unit.stamp_ns, unit.seq))
            )
    path = tmp_path / "run.mcap"
    items = [(VIDEO_KEY, schemas.encode(cut if k == 3 else v)) for k, (v, _) in enumerate(stream)]
    write(path, items)
    recording = load_recording(path)
    assert [m.payload for m in recording.messages] == published
    stats = recording.video
    assert stats is not None and stats.exact  # the live decoder saw the same units
    assert stats.decode_errors + stats.no_frame + stats.frames == stats.units == 12


def test_a_video_unit_without_a_start_code_is_refused_by_its_message() -> None:
    with pytest.raises(InvalidMessage, match="data"):
        CameraVideo(T0, 0, "h264", True, "mono8", b"\x65\x88\x84")


def test_h264_mode_encodes_raw_frames_in_the_recorder_lossy_with_their_seq_and_stamp(
    tmp_path: Path,
) -> None:
    frames = [
        schemas.encode(CameraImage.from_array(scene(k), T0 + k * PERIOD_NS, 100 + k))
        for k in range(20)
    ]
    path = tmp_path / "run.mcap"
    write(path, [(IMAGE_KEY, f) for f in frames], record_video="h264")
    encoding, schema, count, meta = channels(path)[IMAGE_KEY]
    assert (encoding, schema, count) == ("protobuf", "foxglove.CompressedVideo", 20)
    assert meta["source"] == "recorder" and meta["exact"] == "false"
    recording = load_recording(path)
    assert recording.video is not None and not recording.video.exact
    out = [schemas.decode(m.payload, CameraImage) for m in recording.by_name("camera/image")]
    assert [(m.seq, m.stamp_ns) for m in out] == [(100 + k, T0 + k * PERIOD_NS) for k in range(20)]
    for k, m in enumerate(out):
        err = np.abs(m.to_array().astype(int) - scene(k).astype(int)).mean()
        assert err < 4, (k, err)  # lossy, but the same picture


def test_raw_mode_keeps_raw_frames_without_bridge_video(tmp_path: Path) -> None:
    frames = [
        schemas.encode(CameraImage.from_array(scene(k), T0 + k * PERIOD_NS, k)) for k in range(3)
    ]
    path = tmp_path / "run.mcap"
    write(path, [(IMAGE_KEY, f) for f in frames])
    assert channels(path)[IMAGE_KEY][:3] == ("msgpack", "helipad.CameraImage", 3)
    recording = load_recording(path)
    assert recording.video is None and replayed_frames(path) == frames


def test_a_frame_the_encoder_cannot_take_is_written_raw(tmp_path: Path) -> None:
    odd = schemas.encode(CameraImage.from_array(np.zeros((31, 33), np.uint8), T0, 0))
    path = tmp_path / "run.mcap"
    with RunWriter(path, WriterParams(record_video="h264")) as writer:
        writer.write(IMAGE_KEY, odd, T0)
    assert writer.stats.video_fallbacks == 1
    assert replayed_frames(path) == [odd]
