"""Every message survives encode -> decode unchanged, and the helpers agree."""

from __future__ import annotations

from typing import Any

import cv2
import msgpack
import numpy as np
import pytest
from hypothesis import given

from helipad.camera import BEBOP2
from schemas import (
    MESSAGE_TYPES,
    CameraImage,
    CameraInfo,
    Detection,
    SearchFrame,
    VelocityCommand,
    corners_from_array,
    decode,
    decode_any,
    encode,
)
from tests.contract.strategies import FIXED, any_message, example, message_strategy, real_jpeg


@pytest.mark.parametrize("msg_type", MESSAGE_TYPES, ids=lambda t: t.__name__)
def test_every_message_type_round_trips(msg_type):
    @FIXED
    @given(message_strategy(msg_type))
    def check(msg):
        data = encode(msg)
        assert decode(data, msg_type) == msg
        assert decode_any(data) == msg
        # Canonical form: re-encoding the decoded message gives the same bytes.
        assert encode(decode(data, msg_type)) == data

    check()


@FIXED
@given(any_message())
def test_wire_map_holds_schema_version_and_every_field(msg):
    wire = msgpack.unpackb(encode(msg), raw=False)
    assert wire["schema"] == type(msg).SCHEMA
    assert wire["version"] == type(msg).VERSION
    assert set(wire) == {"schema", "version"} | {name for name, _ in msg.field_specs()}


def test_schema_names_are_unique_and_namespaced():
    names = [t.SCHEMA for t in MESSAGE_TYPES]
    assert len(set(names)) == len(names)
    assert all(n == f"helipad.{t.__name__}" for n, t in zip(names, MESSAGE_TYPES, strict=True))


@pytest.mark.parametrize("shape", [(480, 856), (480, 856, 3), (1, 1), (7, 5, 3)])
def test_image_from_array_round_trips_to_the_same_pixels(shape):
    pixels = np.random.default_rng(3).integers(0, 256, shape, dtype=np.uint8)
    msg = decode(encode(CameraImage.from_array(pixels, 10, 11)), CameraImage)
    assert msg.encoding == ("mono8" if len(shape) == 2 else "bgr8")
    assert (msg.width_px, msg.height_px) == (shape[1], shape[0])
    out = msg.to_array()
    np.testing.assert_array_equal(out, pixels)
    # A view on the message's bytes, not a copy, and read-only (messages are frozen).
    assert np.shares_memory(out, np.frombuffer(msg.data, np.uint8))
    assert not out.flags.writeable


def test_image_from_non_contiguous_array_keeps_pixel_order():
    pixels = np.arange(48, dtype=np.uint8).reshape(6, 8)[:, ::2]
    np.testing.assert_array_equal(CameraImage.from_array(pixels, 0, 0).to_array(), pixels)


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.zeros((4, 4), np.float32), "uint8"),
        (np.zeros((4, 4, 4), np.uint8), "shape"),
        (np.zeros(4, np.uint8), "shape"),
    ],
)
def test_image_from_array_rejects_bad_arrays(bad, match):
    with pytest.raises(ValueError, match=match):
        CameraImage.from_array(bad, 0, 0)


def test_camera_info_round_trips_the_bebop_intrinsics():
    info = decode(encode(CameraInfo.from_intrinsics(BEBOP2, 5, "bebop2")), CameraInfo)
    assert info.to_intrinsics() == BEBOP2
    assert info.camera_id == "bebop2"


def test_search_frame_carries_a_decodable_jpeg_and_its_scale():
    jpeg = real_jpeg(214, 120)
    msg = decode(encode(SearchFrame(1, 2, 214, 120, 856, 480, "jpeg", jpeg)), SearchFrame)
    img = cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_GRAYSCALE)
    assert img is not None
    assert img.shape == (msg.height_px, msg.width_px)
    assert msg.scale_to_source == (4.0, 4.0)


def test_detection_not_found_has_zeroed_geometry_and_round_trips():
    msg = Detection.not_found(100, 7, 3.5)
    assert not msg.found
    assert msg.radius_px == 0.0 and msg.center_uv == (0.0, 0.0)
    np.testing.assert_array_equal(msg.corners_array(), np.zeros((12, 2)))
    assert decode(encode(msg), Detection) == msg


def test_detection_corners_keep_label_order():
    corners = np.random.default_rng(1).uniform(0, 856, (12, 2))
    base = example(Detection)
    msg = Detection(**{**base.__dict__, "corners_uv": corners_from_array(corners)})
    np.testing.assert_array_equal(decode(encode(msg), Detection).corners_array(), corners)
    assert msg.checks == {"diag_offset": 0.01, "centroid_offset": 0.02, "area_ratio": 0.31}


def test_numpy_values_are_canonicalised_to_plain_python():
    corners = np.random.default_rng(2).uniform(0, 400, (12, 2))
    values: list[Any] = [
        np.int64(5),
        np.uint32(6),
        np.bool_(True),
        np.array([1.0, 2.0]),
        np.float32(3.5),
        corners,
        0.0,
        0.0,
        0.3,
        False,
        1,
    ]
    msg = Detection(*values)
    assert type(msg.stamp_ns) is int and type(msg.found) is bool
    assert type(msg.radius_px) is float and type(msg.detect_ms) is float
    assert isinstance(msg.corners_uv, tuple) and type(msg.corners_uv[0][0]) is float
    assert decode(encode(msg), Detection) == msg


def test_int_is_accepted_for_a_float_field_and_widened():
    msg = decode(encode(VelocityCommand(1, 2, 1, 0, 0, 0)), VelocityCommand)
    assert type(msg.vx_mps) is float and msg.vx_mps == 1.0


def test_messages_are_frozen():
    msg = example(VelocityCommand)
    with pytest.raises(AttributeError):
        msg.vx_mps = 2.0  # type: ignore[misc]


@pytest.mark.parametrize("not_a_message", [object(), {"schema": "helipad.LandCommand"}, b"", 3])
def test_encode_refuses_anything_but_a_message(not_a_message):
    with pytest.raises(TypeError, match="schemas message"):
        encode(not_a_message)


def test_decode_refuses_a_non_message_expected_type():
    with pytest.raises(TypeError, match="expected_type"):
        decode(encode(example(VelocityCommand)), dict)  # type: ignore[type-var]
