"""Every kind of bad input is a DecodeError that names the field at fault."""

from __future__ import annotations

import math

import msgpack
import pytest

from schemas import (
    MESSAGE_TYPES,
    PAYLOAD,
    CameraImage,
    DecodeError,
    InvalidMessage,
    LandCommand,
    SearchFrame,
    Track,
    VelocityCommand,
    decode,
    decode_any,
    encode,
)
from schemas.fields import (
    INT64_MAX,
    INT64_MIN,
    BoolSpec,
    BytesSpec,
    EnumSpec,
    FieldSpec,
    FloatSpec,
    IntSpec,
    MatSpec,
    StrSpec,
    VecSpec,
)
from tests.contract.strategies import example

NAN, INF = math.nan, math.inf


def _bad_values(name: str, spec: FieldSpec) -> list[tuple[str, object, str]]:
    """(label, bad wire value, field the error must name) for one field."""
    cases: list[tuple[str, object, str]] = [("none", None, name), ("map", {"a": 1}, name)]
    if isinstance(spec, IntSpec):
        cases += [
            ("str", "1", name),
            ("bool", True, name),
            ("float", 1.0, name),
            ("uint64", 2**64 - 1, name),
        ]
        if spec.ge > INT64_MIN:
            cases.append(("below_min", spec.ge - 1, name))
        if spec.le < INT64_MAX:
            cases.append(("above_max", spec.le + 1, name))
    elif isinstance(spec, FloatSpec):
        cases += [
            ("str", "1.0", name),
            ("bool", False, name),
            ("nan", NAN, name),
            ("inf", INF, name),
            ("-inf", -INF, name),
            ("list", [1.0], name),
        ]
        if math.isfinite(spec.ge):
            cases.append(("below_min", spec.ge - 1.0, name))
        if math.isfinite(spec.le):
            cases.append(("above_max", spec.le + 1.0, name))
    elif isinstance(spec, BoolSpec):
        cases += [("int", 1, name), ("str", "true", name)]
    elif isinstance(spec, EnumSpec):
        cases += [
            ("not_allowed", "nope", name),
            ("upper", spec.values[0].upper(), name),
            ("int", 0, name),
            ("bin", spec.values[0].encode(), name),
        ]
    elif isinstance(spec, StrSpec):
        cases += [
            ("int", 5, name),
            ("bin", b"x", name),
            ("too_long", "x" * (spec.max_len + 1), name),
        ]
    elif isinstance(spec, BytesSpec):
        cases += [("str", "abc", name), ("list", [1, 2], name)]
    elif isinstance(spec, VecSpec):
        n = spec.length
        cases += [
            ("short", [0.0] * (n - 1), name),
            ("long", [0.0] * (n + 1), name),
            ("scalar", 1.0, name),
            ("nan_elem", [0.0] * (n - 1) + [NAN], f"{name}[{n - 1}]"),
            ("inf_elem", [INF] + [0.0] * (n - 1), f"{name}[0]"),
            ("str_elem", ["0"] + [0.0] * (n - 1), f"{name}[0]"),
            ("bool_elem", [True] + [0.0] * (n - 1), f"{name}[0]"),
        ]
    elif isinstance(spec, MatSpec):
        row = [0.0] * spec.cols
        grid = [list(row) for _ in range(spec.rows)]

        def with_cell(r: int, c: int, v: object) -> list[list[object]]:
            g: list[list[object]] = [list(x) for x in grid]
            g[r][c] = v
            return g

        cases += [
            ("few_rows", grid[:-1], name),
            ("many_rows", [*grid, row], name),
            ("short_row", [*grid[:3], row[:-1], *grid[4:]], f"{name}[3]"),
            ("flat", [0.0] * (spec.rows * spec.cols), name),
            ("scalar_rows", [0.0] * spec.rows, f"{name}[0]"),
            ("nan_cell", with_cell(5, 1, NAN), f"{name}[5][1]"),
            ("inf_cell", with_cell(11, 0, -INF), f"{name}[11][0]"),
            ("str_cell", with_cell(0, 0, "1"), f"{name}[0][0]"),
        ]
    else:
        raise AssertionError(f"untested field kind {spec!r}")
    return cases


FIELD_CASES = [
    pytest.param(t, name, value, field, id=f"{t.__name__}.{name}.{label}")
    for t in MESSAGE_TYPES
    for name, spec in t.field_specs()
    for label, value, field in _bad_values(name, spec)
]
FIELDS = [
    pytest.param(t, name, id=f"{t.__name__}.{name}")
    for t in MESSAGE_TYPES
    for name, _ in t.field_specs()
    if name not in t.field_defaults()
]
DEFAULTED = [
    pytest.param(t, name, id=f"{t.__name__}.{name}")
    for t in MESSAGE_TYPES
    for name in t.field_defaults()
]
TYPES = pytest.mark.parametrize("msg_type", MESSAGE_TYPES, ids=lambda t: t.__name__)


def _wire(msg_type):
    return msgpack.unpackb(encode(example(msg_type)), raw=False)


def _pack(wire) -> bytes:
    return msgpack.packb(wire, use_bin_type=True)


def _rejects(data, msg_type, field: str) -> DecodeError:
    with pytest.raises(DecodeError) as info:
        decode(data, msg_type)
    assert info.value.field == field
    assert field in str(info.value)
    assert isinstance(info.value, ValueError)
    return info.value


@pytest.mark.parametrize("msg_type, name, value, field", FIELD_CASES)
def test_wrong_type_range_length_or_non_finite_value_is_rejected(msg_type, name, value, field):
    wire = _wire(msg_type)
    wire[name] = value
    _rejects(_pack(wire), msg_type, field)
    # decode_any applies the same rules.
    with pytest.raises(DecodeError) as info:
        decode_any(_pack(wire))
    assert info.value.field == field


@pytest.mark.parametrize("msg_type, name", FIELDS)
def test_missing_field_is_rejected(msg_type, name):
    wire = _wire(msg_type)
    del wire[name]
    err = _rejects(_pack(wire), msg_type, name)
    assert "missing" in str(err)


def test_some_field_is_added_with_a_default():
    assert DEFAULTED, "no field has a default: the test below checks nothing"


@pytest.mark.parametrize("msg_type, name", DEFAULTED)
def test_missing_field_with_a_default_decodes_to_it(msg_type, name):
    # A field added after the first writers: an older recording lacks it.
    wire = _wire(msg_type)
    del wire[name]
    msg = decode(_pack(wire), msg_type)
    assert getattr(msg, name) == msg_type.field_defaults()[name]
    assert decode_any(_pack(wire)) == msg
    others = [n for n, _ in msg_type.field_specs() if n != name]
    assert all(getattr(msg, n) == getattr(example(msg_type), n) for n in others)


@TYPES
@pytest.mark.parametrize("extra", ["z_ft", "Schema", "seq_"])
def test_extra_field_is_rejected(msg_type, extra):
    wire = _wire(msg_type)
    wire[extra] = 1
    _rejects(_pack(wire), msg_type, extra)


@TYPES
def test_binary_map_key_is_an_extra_field(msg_type):
    wire = _wire(msg_type)
    wire[b"stamp_ns"] = 1
    _rejects(_pack(wire), msg_type, "b'stamp_ns'")


@TYPES
@pytest.mark.parametrize("schema", ["helipad.Nope", "", "helipad.camera_image", 3, None])
def test_wrong_schema_name_is_rejected(msg_type, schema):
    wire = _wire(msg_type)
    wire["schema"] = schema
    _rejects(_pack(wire), msg_type, "schema")


@TYPES
def test_message_of_another_type_is_rejected_on_schema(msg_type):
    other = LandCommand if msg_type is not LandCommand else VelocityCommand
    _rejects(encode(example(other)), msg_type, "schema")


@TYPES
@pytest.mark.parametrize("version", [0, 2, -1, 2**40, "1", 1.0, True, None])
def test_unknown_or_mistyped_version_is_rejected(msg_type, version):
    wire = _wire(msg_type)
    wire["version"] = version
    _rejects(_pack(wire), msg_type, "version")


@TYPES
@pytest.mark.parametrize("key", ["schema", "version"])
def test_missing_schema_or_version_is_rejected(msg_type, key):
    wire = _wire(msg_type)
    del wire[key]
    _rejects(_pack(wire), msg_type, key)


@TYPES
def test_every_truncation_is_rejected(msg_type):
    data = encode(example(msg_type))
    # Every prefix of a small message; a spread of cut points for large ones.
    cuts = range(len(data)) if len(data) < 2000 else range(0, len(data), len(data) // 97)
    for cut in cuts:
        _rejects(data[:cut], msg_type, PAYLOAD)


@TYPES
def test_trailing_bytes_are_rejected(msg_type):
    _rejects(encode(example(msg_type)) + b"\x00", msg_type, PAYLOAD)


@TYPES
@pytest.mark.parametrize(
    "top",
    [[], [1, 2], 5, "helipad.LandCommand", b"\x00", None, 1.5, True],
    ids=["empty_list", "list", "int", "str", "bin", "nil", "float", "bool"],
)
def test_non_map_top_level_is_rejected(msg_type, top):
    err = _rejects(_pack(top), msg_type, PAYLOAD)
    assert "map" in str(err)


@TYPES
def test_oversized_payload_is_rejected_before_parsing(msg_type):
    wire = _wire(msg_type)
    wire["padding"] = b"\x00" * msg_type.MAX_BYTES
    err = _rejects(_pack(wire), msg_type, PAYLOAD)
    assert "exceeds" in str(err)


def test_size_caps_are_large_for_images_and_small_for_commands():
    assert CameraImage.MAX_BYTES >= 856 * 480 * 3 * 8
    assert SearchFrame.MAX_BYTES >= 1024 * 1024
    assert VelocityCommand.MAX_BYTES <= 4096 and LandCommand.MAX_BYTES <= 4096


@TYPES
def test_ext_type_value_is_a_wrong_type(msg_type):
    wire = _wire(msg_type)
    name = msg_type.field_specs()[0][0]
    wire[name] = msgpack.ExtType(5, b"\x01\x02")
    _rejects(_pack(wire), msg_type, name)


@pytest.mark.parametrize("delta", [-1, 1, -856 * 480])
@pytest.mark.parametrize("encoding", ["mono8", "bgr8"])
def test_image_size_mismatch_is_rejected(delta, encoding):
    wire = _wire(CameraImage)
    wire["encoding"] = encoding
    channels = 3 if encoding == "bgr8" else 1
    n = wire["width_px"] * wire["height_px"] * channels
    wire["data"] = b"\x00" * max(0, n + delta)
    err = _rejects(_pack(wire), CameraImage, "data")
    assert "expected" in str(err)


def test_mono_data_labelled_bgr_is_rejected():
    wire = _wire(CameraImage)
    wire["encoding"] = "bgr8"
    _rejects(_pack(wire), CameraImage, "data")


def test_search_frame_that_is_not_a_jpeg_is_rejected():
    wire = _wire(SearchFrame)
    wire["data"] = b"\x89PNG\r\n\x1a\n" + b"\x00" * 32
    err = _rejects(_pack(wire), SearchFrame, "data")
    assert "JPEG" in str(err)


@pytest.mark.parametrize("data", ["a string", None, 12, [1, 2]])
def test_non_bytes_payload_is_rejected(data):
    _rejects(data, VelocityCommand, PAYLOAD)


def test_invalid_utf8_string_is_rejected():
    good = encode(LandCommand(1, "abc"))
    bad = good.replace(b"\xa3abc", b"\xa3\xff\xfe\xfd")
    assert bad != good
    _rejects(bad, LandCommand, PAYLOAD)


def test_bytearray_and_memoryview_payloads_decode():
    data = encode(example(Track))
    assert decode(bytearray(data), Track) == decode(memoryview(data), Track) == example(Track)


@pytest.mark.parametrize("schema", ["helipad.Nope", 7, None])
def test_decode_any_rejects_unknown_or_mistyped_schema(schema):
    wire = _wire(LandCommand)
    wire["schema"] = schema
    with pytest.raises(DecodeError) as info:
        decode_any(_pack(wire))
    assert info.value.field == "schema"


def test_decode_any_applies_the_named_types_size_cap():
    wire = _wire(LandCommand)
    wire["reason"] = "x" * (LandCommand.MAX_BYTES + 10)
    with pytest.raises(DecodeError) as info:
        decode_any(_pack(wire))
    assert info.value.field == PAYLOAD and "exceeds" in str(info.value)


@pytest.mark.parametrize(
    "build, field",
    [
        (lambda: VelocityCommand(1, 2, math.nan, 0.0, 0.0, 0.0), "vx_mps"),
        (lambda: VelocityCommand(-1, 2, 0.0, 0.0, 0.0, 0.0), "stamp_ns"),
        (lambda: LandCommand(1, 7), "reason"),  # type: ignore[arg-type]
        (lambda: CameraImage(1, 2, 4, 4, "mono8", b"\x00" * 15), "data"),
        (lambda: CameraImage(1, 2, 4, 4, "rgb8", b"\x00" * 16), "encoding"),
        (
            lambda: Track(1, 2, "tracking", "", (0.0, 0.0, 1.0), ((0.0, 0.0),) * 12, 3),  # type: ignore[arg-type]
            "bbox_uv",
        ),
    ],
)
def test_building_an_invalid_message_raises_naming_the_field(build, field):
    with pytest.raises(InvalidMessage) as info:
        build()
    assert info.value.field == field
    assert not isinstance(info.value, DecodeError)
