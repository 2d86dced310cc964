"""RunWriter: a synthetic run written to MCAP and read back with the official reader."""

from __future__ import annotations

import io
import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.records import Message

import schemas
from schemas import keys
from services.mcaptools import foxglove
from services.mcaptools.recover import scan
from services.mcaptools.synthetic import SyntheticRun, synthetic_run
from services.mcaptools.viewread import ViewReader
from services.mcaptools.viewshot import LINE_LOOP, POINTS
from services.mcaptools.writer import RunWriter, WriterParams

pytest.importorskip("foxglove", reason="the viz extra (foxglove-sdk) is part of make test")

fgm_schema = foxglove.schema_of

#: Two seconds that include a touchdown (every key of the table but takeoff/hover).
RUN = SyntheticRun(duration_s=2.0, tau_s=0.5)


def _write(path: Path, items: list[tuple[str, bytes, int]], params: WriterParams | None = None):
    with RunWriter(path, params or WriterParams()) as writer:
        for key, payload, log_ns in items:
            writer.write(key, payload, log_ns)
    return writer.stats


def _read(path: Path) -> tuple[Any, dict[str, list[Any]]]:
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        by_topic: dict[str, list[Any]] = defaultdict(list)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            by_topic[channel.topic].append((schema, channel, message))
    return summary, by_topic


@pytest.fixture(scope="module")
def run_file(tmp_path_factory: pytest.TempPathFactory):
    items = list(synthetic_run(RUN, seed=3))
    path = tmp_path_factory.mktemp("run") / "run.mcap"
    stats = _write(path, items)
    return path, items, stats


def test_every_key_is_recorded_byte_identical_with_equal_counts(run_file):
    path, items, stats = run_file
    _, by_topic = _read(path)
    sent: dict[str, list[tuple[bytes, int]]] = defaultdict(list)
    for key, payload, log_ns in items:
        sent[key].append((payload, log_ns))
    operator_only = {"cmd/takeoff", "cmd/hover", "cmd/resume", "cmd/emergency"}
    bebop_only = {"camera/video"}  # tests/replay/test_video_recording.py
    assert {spec.name for spec in keys.KEYS} - operator_only - bebop_only <= {
        keys.spec_for_key_expr(k)[1].name for k in sent
    }, "the synthetic run must exercise (almost) every key"
    for key, expected in sent.items():
        got = [(m.data, m.log_time) for _, _, m in by_topic[key]]
        assert got == expected, f"{key}: recorded payloads differ from the received ones"
    assert stats.decode_errors == 0 and stats.unknown_key_messages == 0


def test_raw_channels_are_msgpack_with_the_table_jsonschema_and_decode(run_file):
    path, _, _ = run_file
    _, by_topic = _read(path)
    raw = {t: v for t, v in by_topic.items() if t.startswith(keys.ROOT + "/")}
    assert raw
    for topic, records in raw.items():
        msg_type = keys.spec_for_key_expr(topic)[1].msg_type
        schema, channel, _ = records[0]
        assert channel.message_encoding == "msgpack"
        assert schema.encoding == "jsonschema" and schema.name == msg_type.SCHEMA
        assert json.loads(schema.data) == schemas.jsonschema_for(msg_type)
        for _, _, message in records:
            msg: Any = schemas.decode(message.data, msg_type)
            assert message.publish_time == msg.stamp_ns


def _stamp(timestamp: dict[str, int]) -> int:
    """Nanoseconds of a decoded ``google.protobuf.Timestamp``."""
    return timestamp["seconds"] * 1_000_000_000 + timestamp["nanos"]


def _views(path: Path) -> dict[str, list[tuple[Any, Any, Any, dict[str, Any]]]]:
    """The viewing channels of a file, every message decoded from its protobuf schema."""
    reader = ViewReader()
    _, by_topic = _read(path)
    return {
        topic: [(sc, ch, m, reader.decode(ch, sc, m.data)) for sc, ch, m in records]
        for topic, records in by_topic.items()
        if topic.startswith("view/")
    }


def test_viewing_channels_are_protobuf_of_their_foxglove_schemas(run_file):
    path, _, stats = run_file
    view = _views(path)
    vehicle = keys.DEFAULT_VEHICLE
    expected = {
        f"view/{vehicle}/camera": "foxglove.CompressedImage",
        f"view/{vehicle}/search": "foxglove.CompressedImage",
        f"view/{vehicle}/detection": "foxglove.ImageAnnotations",
        f"view/{vehicle}/track": "foxglove.ImageAnnotations",
        f"view/{vehicle}/plot/ibvs_status": "foxglove.JointStates",
        f"view/{vehicle}/plot/cmd_velocity": "foxglove.JointStates",
        f"view/{vehicle}/plot/altitude": "foxglove.JointStates",
        f"view/{vehicle}/plot/state": "foxglove.JointStates",
        f"view/{vehicle}/phase": "foxglove.Log",
        f"view/{vehicle}/state": "foxglove.Log",
        f"view/{vehicle}/pose": "foxglove.FrameTransform",
    }
    assert {t: v[0][0].name for t, v in view.items()} == expected
    for topic, records in view.items():
        schema, channel, _, _ = records[0]
        assert channel.message_encoding == "protobuf" and schema.encoding == "protobuf"
        # the schema record is the SDK's own FileDescriptorSet, byte for byte
        assert schema.data == fgm_schema(expected[topic]).data
        for _, _, message, body in records:
            stamp = (
                body.get("timestamp")
                or next(iter(body.get("circles", []) + body.get("texts", [])))["timestamp"]
            )
            assert message.publish_time == _stamp(stamp), topic
    assert sum(map(len, view.values())) == stats.view_messages


def test_plot_channels_carry_every_numeric_field_by_name(run_file):
    path, items, _ = run_file
    status = [
        schemas.decode(p, schemas.IbvsStatus) for k, p, _ in items if k.endswith("/ibvs/status")
    ]
    (*_, body) = _views(path)[f"view/{keys.DEFAULT_VEHICLE}/plot/ibvs_status"][-1]
    last = status[-1]
    values = {j["name"]: j["position"] for j in body["joints"]}
    assert set(values) == {
        "error_norm",
        "vx_mps",
        "vy_mps",
        "vz_mps",
        "yaw_rate_radps",
        "gain",
        "z_m",
        "altitude_seq",
    }
    assert values["error_norm"] == pytest.approx(last.error_norm)
    assert values["z_m"] == pytest.approx(last.z_m)
    (*_, phase) = _views(path)[f"view/{keys.DEFAULT_VEHICLE}/phase"][-1]
    assert phase["message"] == last.phase and phase["name"] == "ibvs"


def test_the_simulated_pose_is_a_frame_transform_from_the_world(run_file):
    path, items, _ = run_file
    truth = {
        m.stamp_ns: m
        for m in (
            schemas.decode(p, schemas.SimTruth) for k, p, _ in items if k.endswith("/sim/truth")
        )
    }
    poses = _views(path)[f"view/{keys.DEFAULT_VEHICLE}/pose"]
    assert len(poses) == len(truth)
    for *_, body in poses:
        t = truth[_stamp(body["timestamp"])]
        assert (body["parent_frame_id"], body["child_frame_id"]) == ("world", keys.DEFAULT_VEHICLE)
        tr, q = body["translation"], body["rotation"]
        assert (tr["x"], tr["y"], tr["z"]) == pytest.approx((t.drone_x_m, t.drone_y_m, t.drone_z_m))
        # the quaternion's yaw (this run flies level) is the drone's
        yaw = 2 * np.arctan2(q["z"], q["w"])
        assert np.angle(np.exp(1j * (yaw - t.drone_yaw_rad))) == pytest.approx(0.0, abs=1e-6)


def test_camera_view_is_the_frame_as_jpeg_at_the_frame_stamp(run_file):
    path, items, stats = run_file
    frames = {
        schemas.decode(p, schemas.CameraImage).stamp_ns: p
        for k, p, _ in items
        if k.endswith("/camera/image")
    }
    views = _views(path)[f"view/{keys.DEFAULT_VEHICLE}/camera"]
    assert views and len(views) + stats.view_dropped == len(frames)  # an unpaced test run
    for _, _, message, body in views[:5]:
        stamp = _stamp(body["timestamp"])
        assert stamp in frames and message.publish_time == stamp
        assert body["format"] == "jpeg" and body["frame_id"] == "camera"
        assert body["data"][:2] == b"\xff\xd8", "raw JPEG bytes, not base64"
        jpeg: Any = cv2.imdecode(np.frombuffer(body["data"], np.uint8), cv2.IMREAD_GRAYSCALE)
        original = schemas.decode(frames[stamp], schemas.CameraImage).to_array()
        assert jpeg.shape == original.shape
        assert np.abs(jpeg.astype(int) - original).mean() < 4.0, "JPEG is not this frame"
        assert len(message.data) < len(body["data"]) + 64  # no base64 third


def test_detection_annotation_draws_the_circle_and_the_12_labelled_corners(run_file):
    path, items, _ = run_file
    det = next(
        schemas.decode(p, schemas.Detection) for k, p, _ in items if k.endswith("/detection")
    )
    ((*_, body),) = _views(path)[f"view/{keys.DEFAULT_VEHICLE}/detection"]
    (circle,) = body["circles"]
    assert (circle["position"]["x"], circle["position"]["y"]) == pytest.approx(det.center_uv)
    assert circle["diameter"] == pytest.approx(2 * det.radius_px)
    (points,) = body["points"]
    assert points["type"] == POINTS
    drawn = np.array([(p["x"], p["y"]) for p in points["points"]])
    np.testing.assert_allclose(drawn, det.corners_array())
    assert [t["text"] for t in body["texts"]] == [str(i) for i in range(12)]
    assert _stamp(circle["timestamp"]) == det.stamp_ns


def test_without_foxglove_sdk_only_the_raw_channels_are_written(tmp_path, monkeypatch):
    monkeypatch.setattr(foxglove, "SDK_ERROR", "the viewing channels need foxglove-sdk")
    items = list(synthetic_run(SyntheticRun(duration_s=0.3), seed=4))
    stats = _write(tmp_path / "raw.mcap", items)
    _, by_topic = _read(tmp_path / "raw.mcap")
    assert stats.view_messages == 0 and sum(stats.raw_messages.values()) == len(items)
    assert not [t for t in by_topic if t.startswith("view/")]


def test_unknown_keys_and_undecodable_payloads_are_recorded_raw_and_counted(tmp_path):
    good = schemas.encode(schemas.Altitude(5_000, 1, 1.5, "sim"))
    items = [
        (keys.key_expr("altitude"), good, 10_000),
        ("helipad/bebop1/not/a/key", b"\x93\x01\x02\x03", 11_000),
        (keys.key_expr("altitude"), b"\xc1garbage", 12_000),
        (keys.key_expr("track"), good, 13_000),  # valid msgpack, wrong message type
    ]
    path = tmp_path / "bad.mcap"
    stats = _write(path, items)
    assert stats.unknown_key_messages == 1
    assert stats.decode_errors == 2
    _, by_topic = _read(path)
    assert [m.data for _, _, m in by_topic[keys.key_expr("altitude")]] == [good, b"\xc1garbage"]
    assert [m.publish_time for _, _, m in by_topic[keys.key_expr("altitude")]] == [5_000, 12_000]
    ((schema, channel, message),) = by_topic["helipad/bebop1/not/a/key"]
    assert schema is None and channel.schema_id == 0 and channel.message_encoding == "msgpack"
    assert message.data == b"\x93\x01\x02\x03" and message.publish_time == 11_000
    with open(path, "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert meta["helipad.recorder"]["decode_errors"] == "2"
    assert meta["helipad.recorder"]["unknown_key_messages"] == "1"


def test_a_full_jpeg_queue_drops_viewing_frames_never_raw_ones(tmp_path):
    items = [
        it
        for it in synthetic_run(SyntheticRun(duration_s=1.0), seed=1)
        if it[0].endswith("/camera/image")
    ]
    stats = _write(tmp_path / "burst.mcap", items, WriterParams(view_queue_size=1))
    _, by_topic = _read(tmp_path / "burst.mcap")
    raw = by_topic[keys.key_expr("camera/image")]
    views = by_topic.get(f"view/{keys.DEFAULT_VEHICLE}/camera", [])
    assert len(raw) == len(items) == 30
    assert stats.view_dropped > 0, "an unpaced burst into a 1-deep queue must overflow it"
    assert len(views) + stats.view_dropped == len(items)


def test_chunks_close_after_their_duration_and_idle_flush_reaches_the_stream(tmp_path):
    items = list(synthetic_run(SyntheticRun(duration_s=3.0), seed=2))
    buf = io.BytesIO()
    writer = RunWriter(buf, WriterParams(chunk_duration_s=0.5, view=False))
    for key, payload, log_ns in items[:10]:
        writer.write(key, payload, log_ns)
    assert not writer.flush_if_due(items[9][2] + 100_000_000), "chunk is not yet 0.5 s old"
    assert writer.flush_if_due(items[9][2] + 600_000_000), "idle chunk must be flushed"
    partial = tmp_path / "partial.mcap"
    partial.write_bytes(buf.getvalue())  # what a SIGKILL would leave now
    kept = [r for r in scan(partial) if isinstance(r, Message)]
    assert [m.data for m in kept] == [payload for _, payload, _ in items[:10]]
    for key, payload, log_ns in items[10:]:
        writer.write(key, payload, log_ns)
    writer.close()
    summary: Any = make_reader(io.BytesIO(buf.getvalue())).get_summary()
    assert 6 <= summary.statistics.chunk_count <= 8  # 3 s of log time in 0.5 s chunks


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda w: w.write("", b"x", 1), "key_expr"),
        (lambda w: w.write(keys.key_expr("altitude"), "text", 1), "payload"),
        (lambda w: w.write(keys.key_expr("altitude"), b"x", -5), "log_time_ns"),
        (lambda w: w.write(keys.key_expr("altitude"), b"x", 1.5), "log_time_ns"),
    ],
)
def test_write_rejects_bad_arguments_by_name(call, match):
    writer = RunWriter(io.BytesIO())
    with pytest.raises(ValueError, match=match):
        call(writer)
    writer.close()


def test_write_after_close_and_bad_params_are_clear_errors():
    writer = RunWriter(io.BytesIO())
    writer.close()
    with pytest.raises(ValueError, match="closed"):
        writer.write(keys.key_expr("altitude"), b"x", 1)
    bad: list[tuple[dict[str, Any], str]] = [
        ({"compression": "gzip"}, "compression"),
        ({"chunk_duration_s": 0}, "chunk_duration_s"),
        ({"jpeg_quality": 0}, "jpeg_quality"),
        ({"view_queue_size": 0}, "view_queue_size"),
    ]
    for kwargs, match in bad:
        with pytest.raises(ValueError, match=match):
            WriterParams(**kwargs)
    with pytest.raises(ValueError, match="output"):
        RunWriter(42)  # type: ignore[arg-type]


def test_track_annotation_draws_the_box_only_while_tracking(run_file):
    path, items, _ = run_file
    tracks = {
        schemas.decode(p, schemas.Track).stamp_ns: schemas.decode(p, schemas.Track)
        for k, p, _ in items
        if k.endswith("/track")
    }
    views = _views(path)[f"view/{keys.DEFAULT_VEHICLE}/track"]
    assert len(views) == len(tracks)
    statuses = set()
    for *_, body in views:
        track = tracks[_stamp(body["texts"][0]["timestamp"])]
        statuses.add(track.status)
        assert body["texts"][0]["text"] == track.status
        if track.status == "tracking":
            box, corners = body["points"]
            assert box["type"] == LINE_LOOP
            x, y, w, h = track.bbox_uv
            assert (box["points"][2]["x"], box["points"][2]["y"]) == pytest.approx((x + w, y + h))
            assert len(corners["points"]) == 12
        else:
            assert body["points"] == []
    assert statuses == {"searching", "tracking"}
