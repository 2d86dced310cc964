"""protodecode: foxglove-sdk's protobuf read back field by field, and every kind of bad input."""

from __future__ import annotations

import pytest

from services.mcaptools.protodecode import MAX_DEPTH, Descriptors, ProtobufError, wire_fields

fgm = pytest.importorskip("foxglove.messages", reason="the viz extra (foxglove-sdk)")


def _roundtrip(message):
    schema = type(message).get_schema()
    assert schema.encoding == "protobuf"
    return Descriptors(schema.data).decode(schema.name, message.encode())


def test_every_scalar_kind_reads_back_as_encoded():
    ts = fgm.Timestamp(1_700_000_000, 999_999_999)
    log = _roundtrip(
        fgm.Log(
            timestamp=ts, level=fgm.LogLevel.Fatal, message="héllo", name="n", line=4_000_000_000
        )
    )
    assert log == {
        "timestamp": {"seconds": 1_700_000_000, "nanos": 999_999_999},
        "level": 5,
        "message": "héllo",
        "name": "n",
        "file": "",
        "line": 4_000_000_000,
    }
    image = _roundtrip(fgm.CompressedImage(data=bytes(range(256)), format="jpeg"))
    assert image["data"] == bytes(range(256)) and image["frame_id"] == ""
    color = _roundtrip(fgm.Color(r=0.25, g=-1.5, b=1e300, a=0.0))
    assert color == {"r": 0.25, "g": -1.5, "b": 1e300, "a": 0.0}


def test_nested_repeated_and_packed_fields_read_back():
    scan = _roundtrip(
        fgm.LaserScan(
            frame_id="lidar",
            start_angle=-1.0,
            end_angle=1.0,
            ranges=[0.5, 1.5, 2.5],
            intensities=[],
            pose=fgm.Pose(position=fgm.Vector3(x=1, y=-2, z=3)),
        )
    )
    assert scan["ranges"] == [0.5, 1.5, 2.5] and scan["intensities"] == []
    assert scan["pose"]["position"] == {"x": 1.0, "y": -2.0, "z": 3.0}
    assert "orientation" not in scan["pose"]  # an absent message stays absent
    joints = _roundtrip(
        fgm.JointStates(joints=[fgm.JointState(name=f"j{i}", position=i / 4) for i in range(5)])
    )
    assert [(j["name"], j["position"]) for j in joints["joints"]] == [
        (f"j{i}", i / 4) for i in range(5)
    ]


def test_the_descriptor_set_lists_the_types_and_their_fields():
    d = Descriptors(fgm.ImageAnnotations.get_schema().data)
    assert {"foxglove.ImageAnnotations", "foxglove.Point2", "google.protobuf.Timestamp"} <= set(
        d.types
    )
    points = d.fields("foxglove.PointsAnnotation")["points"]
    assert points.repeated and points.is_message and points.type_name == "foxglove.Point2"
    assert d.fields("foxglove.Point2")["x"].is_numeric
    assert d.fields("foxglove.TextAnnotation")["text"].is_string


@pytest.mark.parametrize(
    ("data", "match"),
    [
        (b"\x0a\x05ab", "claims 5 bytes"),
        (b"\x08", "truncated varint"),
        (b"\x08" + b"\xff" * 11, "longer than 10 bytes"),
        (b"\x11\x00\x00", "truncated fixed64"),
        (b"\x0b", "wire type 3"),
        (b"\x00\x01", "field number 0"),
    ],
)
def test_malformed_wire_data_is_a_protobuf_error(data, match):
    with pytest.raises(ProtobufError, match=match):
        list(wire_fields(data))


def test_a_field_of_the_wrong_wire_type_or_bad_text_is_an_error_and_unknown_fields_are_skipped():
    d = Descriptors(fgm.Log.get_schema().data)
    with pytest.raises(ProtobufError, match="wire type"):
        d.decode("foxglove.Log", b"\x18\x05")  # field 3 (message, a string) sent as a varint
    with pytest.raises(ProtobufError, match="not UTF-8"):
        d.decode("foxglove.Log", b"\x1a\x02\xff\xfe")
    assert d.decode("foxglove.Log", b"\xf8\x01\x07\x1a\x02ok")["message"] == "ok"  # field 31
    with pytest.raises(ProtobufError, match="not in the descriptor set"):
        d.decode("foxglove.Nothing", b"")


def test_nesting_past_the_limit_is_refused_not_a_stack_overflow():
    d = Descriptors(fgm.Log.get_schema().data)
    with pytest.raises(ProtobufError, match="nested deeper"):
        d.decode("foxglove.Log", b"", depth=MAX_DEPTH + 1)


@pytest.mark.parametrize("data", [b"", b"\x0a\x00", b"\x0a\x03\x0b\x00\x00", b"\xff"])
def test_what_is_not_a_descriptor_set_is_an_error(data):
    with pytest.raises(ProtobufError):
        Descriptors(data)
