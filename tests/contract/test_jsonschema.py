"""The generated JSON Schemas describe exactly what the codec accepts."""

from __future__ import annotations

import base64
import binascii
import json
import math
from typing import Any

import msgpack
import pytest
from hypothesis import given

from schemas import (
    MESSAGE_TYPES,
    CameraImage,
    Detection,
    decode,
    encode,
    jsonschema_for,
    to_json_dict,
)
from tests.contract.strategies import FIXED, example, message_strategy

TYPES = pytest.mark.parametrize("msg_type", MESSAGE_TYPES, ids=lambda t: t.__name__)

_SUPPORTED = {
    "$schema",
    "$id",
    "title",
    "description",
    "default",  # an annotation: nothing to validate
    "type",
    "properties",
    "required",
    "additionalProperties",
    "const",
    "enum",
    "minimum",
    "maximum",
    "maxLength",
    "contentEncoding",
    "items",
    "minItems",
    "maxItems",
}


def errors(instance: Any, schema: dict[str, Any], path: str = "$") -> list[str]:
    """A small validator for the subset of draft 2020-12 the generator emits."""
    unknown = set(schema) - _SUPPORTED
    assert not unknown, f"{path}: validator does not know {unknown}"
    out: list[str] = []
    if "const" in schema and (instance != schema["const"] or type(instance) is bool):
        out.append(f"{path}: {instance!r} != const {schema['const']!r}")
    if "enum" in schema and instance not in schema["enum"]:
        out.append(f"{path}: {instance!r} not in enum")
    kind = schema.get("type")
    type_ok = {
        "object": isinstance(instance, dict),
        "array": isinstance(instance, list),
        "string": isinstance(instance, str),
        "boolean": isinstance(instance, bool),
        "integer": isinstance(instance, int) and not isinstance(instance, bool),
        "number": isinstance(instance, int | float)
        and not isinstance(instance, bool)
        and math.isfinite(instance),
        None: True,
    }[kind]
    if not type_ok:
        return [*out, f"{path}: {instance!r} is not {kind}"]
    if kind in ("integer", "number"):
        if "minimum" in schema and instance < schema["minimum"]:
            out.append(f"{path}: below minimum")
        if "maximum" in schema and instance > schema["maximum"]:
            out.append(f"{path}: above maximum")
    if kind == "string":
        if "maxLength" in schema and len(instance) > schema["maxLength"]:
            out.append(f"{path}: too long")
        if schema.get("contentEncoding") == "base64":
            try:
                base64.b64decode(instance, validate=True)
            except binascii.Error:
                out.append(f"{path}: not base64")
    if kind == "array":
        if not schema["minItems"] <= len(instance) <= schema["maxItems"]:
            out.append(f"{path}: {len(instance)} items")
        for i, item in enumerate(instance):
            out += errors(item, schema["items"], f"{path}[{i}]")
    if kind == "object":
        for name in schema["required"]:
            if name not in instance:
                out.append(f"{path}.{name}: missing")
        for name, value in instance.items():
            if name in schema["properties"]:
                out += errors(value, schema["properties"][name], f"{path}.{name}")
            elif schema["additionalProperties"] is False:
                out.append(f"{path}.{name}: not allowed")
    return out


def _json_view_of_wire(data: bytes) -> Any:
    """What a JSON viewer sees of a msgpack payload: bytes become base64."""

    def convert(v: Any) -> Any:
        if isinstance(v, bytes):
            return base64.b64encode(v).decode()
        if isinstance(v, list):
            return [convert(x) for x in v]
        if isinstance(v, dict):
            return {k: convert(x) for k, x in v.items()}
        return v

    return json.loads(json.dumps(convert(msgpack.unpackb(data, raw=False))))


@TYPES
def test_schema_is_draft_2020_12_object_requiring_every_wire_field(msg_type):
    schema = jsonschema_for(msg_type)
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    assert schema["title"] == msg_type.SCHEMA
    assert schema["type"] == "object" and schema["additionalProperties"] is False
    wire_fields = set(msgpack.unpackb(encode(example(msg_type)), raw=False))
    assert set(schema["properties"]) == wire_fields
    defaults = msg_type.field_defaults()
    assert set(schema["required"]) == wire_fields - set(defaults)
    assert all(schema["properties"][n]["default"] == v for n, v in defaults.items())
    assert schema["properties"]["schema"]["const"] == msg_type.SCHEMA
    assert schema["properties"]["version"]["const"] == msg_type.VERSION
    assert all(p.get("description") for p in schema["properties"].values())
    json.dumps(schema)  # plain JSON, ready for an MCAP schema record


@TYPES
def test_encoded_instances_validate_against_their_schema(msg_type):
    schema = jsonschema_for(msg_type)

    @FIXED
    @given(message_strategy(msg_type))
    def check(msg):
        assert errors(_json_view_of_wire(encode(msg)), schema) == []
        assert errors(json.loads(json.dumps(to_json_dict(msg))), schema) == []

    check()


def test_bytes_fields_are_base64_strings():
    prop = jsonschema_for(CameraImage)["properties"]["data"]
    assert prop["type"] == "string" and prop["contentEncoding"] == "base64"
    msg = example(CameraImage)
    assert base64.b64decode(to_json_dict(msg)["data"]) == msg.data


def test_fixed_arrays_are_described_with_their_shape():
    corners = jsonschema_for(Detection)["properties"]["corners_uv"]
    assert (corners["minItems"], corners["maxItems"]) == (12, 12)
    assert (corners["items"]["minItems"], corners["items"]["maxItems"]) == (2, 2)


@pytest.mark.parametrize(
    "field, value",
    [
        ("found", 1),
        ("corners_uv", [[0.0, 0.0]] * 11),
        ("radius_px", -1.0),
        ("seq", "3"),
        ("extra", 1),
    ],
)
def test_schema_rejects_what_the_decoder_rejects(field, value):
    # The validator is not vacuous: invalid instances fail both checks.
    wire = msgpack.unpackb(encode(example(Detection)), raw=False)
    wire[field] = value
    assert errors(wire, jsonschema_for(Detection))
    with pytest.raises(ValueError):
        decode(msgpack.packb(wire), Detection)


def test_jsonschema_for_refuses_non_messages():
    with pytest.raises(ValueError, match="msg_type"):
        jsonschema_for(dict)  # type: ignore[arg-type]
