"""RunWriter: a synthetic run written to MCAP and read back with the official reader."""

from __future__ import annotations

import base64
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
from services.mcaptools.writer import RunWriter, WriterParams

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


def _validate(instance: Any, schema: dict[str, Any], where: str = "$") -> None:
    """Enough of JSON Schema for the Foxglove schemas: types, properties, items, enums, ranges."""
    if "oneOf" in schema:
        matches = [s for s in schema["oneOf"] if "const" in s and s["const"] == instance]
        assert len(matches) == 1, f"{where}: {instance!r} matches none of oneOf"
        return
    types = schema.get("type")
    if types is not None:
        types = types if isinstance(types, list) else [types]
        py: dict[str, Any] = {
            "object": dict,
            "array": list,
            "string": str,
            "boolean": bool,
            "integer": int,
            "number": (int, float),
        }
        ok = any(
            isinstance(instance, py[t])
            and not (t in ("integer", "number") and isinstance(instance, bool))
            for t in types
        )
        assert ok, f"{where}: {instance!r} is not of type {types}"
    if "minimum" in schema:
        assert instance >= schema["minimum"], f"{where}: below minimum"
    if "maximum" in schema:
        assert instance <= schema["maximum"], f"{where}: above maximum"
    if schema.get("contentEncoding") == "base64":
        base64.b64decode(instance, validate=True)
    if isinstance(instance, dict):
        props = schema.get("properties", {})
        for name, value in instance.items():
            if name in props:
                _validate(value, props[name], f"{where}.{name}")
            else:
                extra = schema.get("additionalProperties", True)
                assert extra is not False, f"{where}: unexpected property {name}"
                if isinstance(extra, dict):
                    _validate(value, extra, f"{where}.{name}")
        for name in schema.get("required", []):
            assert name in instance, f"{where}: missing {name}"
    if isinstance(instance, list) and "items" in schema:
        for i, item in enumerate(instance):
            _validate(item, schema["items"], f"{where}[{i}]")


def test_viewing_channels_are_json_valid_against_their_foxglove_schemas(run_file):
    path, _, stats = run_file
    _, by_topic = _read(path)
    view = {t: v for t, v in by_topic.items() if t.startswith("view/")}
    vehicle = keys.DEFAULT_VEHICLE
    expected = {
        f"view/{vehicle}/camera": "foxglove.CompressedImage",
        f"view/{vehicle}/search": "foxglove.CompressedImage",
        f"view/{vehicle}/detection": "foxglove.ImageAnnotations",
        f"view/{vehicle}/track": "foxglove.ImageAnnotations",
        f"view/{vehicle}/plot/ibvs_status": "helipad.PlotSample",
        f"view/{vehicle}/plot/cmd_velocity": "helipad.PlotSample",
        f"view/{vehicle}/plot/altitude": "helipad.PlotSample",
    }
    assert {t: v[0][0].name for t, v in view.items()} == expected
    count = 0
    for topic, records in view.items():
        schema, channel, _ = records[0]
        assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
        schema_dict = json.loads(schema.data)
        assert schema_dict["title"] == expected[topic]
        for _, _, message in records:
            body = json.loads(message.data)
            _validate(body, schema_dict, topic)
            count += 1
    assert count == stats.view_messages


def test_camera_view_is_the_frame_as_jpeg_at_the_frame_stamp(run_file):
    path, items, _ = run_file
    _, by_topic = _read(path)
    frames = {
        schemas.decode(p, schemas.CameraImage).stamp_ns: p
        for k, p, _ in items
        if k.endswith("/camera/image")
    }
    views = by_topic[f"view/{keys.DEFAULT_VEHICLE}/camera"]
    assert views
    for _, _, message in views[:5]:
        body = json.loads(message.data)
        stamp = body["timestamp"]["sec"] * 1_000_000_000 + body["timestamp"]["nsec"]
        assert stamp in frames and message.publish_time == stamp
        jpeg: Any = cv2.imdecode(
            np.frombuffer(base64.b64decode(body["data"]), np.uint8), cv2.IMREAD_GRAYSCALE
        )
        original = schemas.decode(frames[stamp], schemas.CameraImage).to_array()
        assert jpeg.shape == original.shape
        assert np.abs(jpeg.astype(int) - original).mean() < 4.0, "JPEG is not this frame"


def test_detection_annotation_draws_the_circle_and_the_12_labelled_corners(run_file):
    path, items, _ = run_file
    _, by_topic = _read(path)
    det = next(
        schemas.decode(p, schemas.Detection) for k, p, _ in items if k.endswith("/detection")
    )
    ((_, _, message),) = by_topic[f"view/{keys.DEFAULT_VEHICLE}/detection"]
    body = json.loads(message.data)
    (circle,) = body["circles"]
    assert (circle["position"]["x"], circle["position"]["y"]) == pytest.approx(det.center_uv)
    assert circle["diameter"] == pytest.approx(2 * det.radius_px)
    (points,) = body["points"]
    assert points["type"] == foxglove.POINTS
    drawn = np.array([(p["x"], p["y"]) for p in points["points"]])
    np.testing.assert_allclose(drawn, det.corners_array())
    assert [t["text"] for t in body["texts"]] == [str(i) for i in range(12)]
    assert foxglove.time_of(det.stamp_ns) == circle["timestamp"]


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
    _, by_topic = _read(path)
    tracks = {
        schemas.decode(p, schemas.Track).stamp_ns: schemas.decode(p, schemas.Track)
        for k, p, _ in items
        if k.endswith("/track")
    }
    views = by_topic[f"view/{keys.DEFAULT_VEHICLE}/track"]
    assert len(views) == len(tracks)
    statuses = set()
    for _, _, message in views:
        body = json.loads(message.data)
        stamp = body["texts"][0]["timestamp"]
        track = tracks[stamp["sec"] * 1_000_000_000 + stamp["nsec"]]
        statuses.add(track.status)
        assert body["texts"][0]["text"] == track.status
        if track.status == "tracking":
            box, corners = body["points"]
            assert box["type"] == foxglove.LINE_LOOP
            x, y, w, h = track.bbox_uv
            assert (box["points"][2]["x"], box["points"][2]["y"]) == pytest.approx((x + w, y + h))
            assert len(corners["points"]) == 12
        else:
            assert body["points"] == []
    assert statuses == {"searching", "tracking"}
