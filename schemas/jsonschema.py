"""JSON Schemas (draft 2020-12) generated from the message dataclasses.

They go into MCAP schema records with encoding ``"jsonschema"``. ``bytes``
fields are described as base64 strings (``contentEncoding: base64``), the
Foxglove/MCAP convention, and :func:`to_json_dict` produces exactly that form
of a message, so a JSON view of any recorded message validates against its
schema.
"""

from __future__ import annotations

import base64
from typing import Any

from schemas.fields import BytesSpec
from schemas.messages import BY_SCHEMA, Message

DRAFT = "https://json-schema.org/draft/2020-12/schema"


def jsonschema_for(msg_type: type[Message]) -> dict[str, Any]:
    """The JSON Schema of one message type.

    Raises
    ------
    ValueError
        If ``msg_type`` is not one of the message classes.
    """
    if BY_SCHEMA.get(getattr(msg_type, "SCHEMA", None)) is not msg_type:  # type: ignore[arg-type]
        raise ValueError(f"msg_type must be a schemas message class, got {msg_type!r}")
    properties: dict[str, Any] = {
        "schema": {"const": msg_type.SCHEMA, "description": "message type name"},
        "version": {"const": msg_type.VERSION, "description": "message type version"},
    }
    defaults = msg_type.field_defaults()
    for name, spec in msg_type.field_specs():
        properties[name] = spec.json_schema()
        if name in defaults:
            properties[name]["default"] = defaults[name]
    doc = (msg_type.__doc__ or "").strip().split("\n\n")[0]
    return {
        "$schema": DRAFT,
        "$id": f"urn:helipad:{msg_type.SCHEMA}:v{msg_type.VERSION}",
        "title": msg_type.SCHEMA,
        "description": " ".join(doc.split()),
        "type": "object",
        "properties": properties,
        "required": [name for name in properties if name not in defaults],
        "additionalProperties": False,
    }


def to_json_dict(msg: Message) -> dict[str, Any]:
    """A message as a JSON-ready dict (bytes as base64, arrays as lists)."""
    cls = type(msg)
    out: dict[str, Any] = {"schema": cls.SCHEMA, "version": cls.VERSION}
    for name, spec in cls.field_specs():
        value = getattr(msg, name)
        if isinstance(spec, BytesSpec):
            value = base64.b64encode(value).decode("ascii")
        elif isinstance(value, tuple):
            value = [list(v) if isinstance(v, tuple) else v for v in value]
        out[name] = value
    return out
