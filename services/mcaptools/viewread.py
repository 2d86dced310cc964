"""Reading viewing channels back, whichever format the recording has.

Recordings made before the viewing channels went protobuf carry them as JSON with the
Foxglove JSON schemas (binary fields base64); newer ones carry protobuf with a
``FileDescriptorSet`` schema. :class:`ViewReader` decodes either to the same dict
(field names of the Foxglove schema, binary fields as bytes), so ``helipad inspect``,
``helipad report`` and the layout check read old and new files alike. A channel in a
format it does not know is a :class:`ViewFormatError` naming it, never a crash.
"""

from __future__ import annotations

import base64
import binascii
import json
from typing import Any

from mcap.records import Channel, Schema

from services.mcaptools.protodecode import Descriptors, ProtobufError

#: Message encodings of viewing channels this reader knows, with their schema encodings.
KNOWN_FORMATS = {("json", "jsonschema"), ("protobuf", "protobuf")}


class ViewFormatError(ValueError):
    """A viewing payload or channel this reader cannot decode (the reason is the text)."""


class ViewReader:
    """Decodes viewing messages of any channel of one file (descriptors parsed once)."""

    def __init__(self) -> None:
        self._descriptors: dict[int, Descriptors | ViewFormatError] = {}

    def check_channel(self, channel: Channel, schema: Schema | None) -> None:
        """Raise :class:`ViewFormatError` when no payload of this channel can be decoded."""
        encoding = schema.encoding if schema is not None else ""
        if (channel.message_encoding, encoding) not in KNOWN_FORMATS:
            raise ViewFormatError(
                f"message encoding {channel.message_encoding!r} with schema encoding "
                f"{encoding!r} is not a viewing format this version reads "
                f"(known: {sorted(KNOWN_FORMATS)})"
            )
        if channel.message_encoding == "protobuf":
            assert schema is not None
            self._descriptor(schema)

    def decode(self, channel: Channel, schema: Schema | None, data: bytes) -> dict[str, Any]:
        """The message as a dict; :class:`ViewFormatError` when it cannot be read."""
        self.check_channel(channel, schema)
        assert schema is not None
        if channel.message_encoding == "json":
            return _from_json(schema.name, data)
        try:
            return self._descriptor(schema).decode(schema.name, data)
        except ProtobufError as exc:
            raise ViewFormatError(f"not a {schema.name} protobuf message: {exc}") from None

    def _descriptor(self, schema: Schema) -> Descriptors:
        known = self._descriptors.get(schema.id)
        if known is None:
            try:
                known = Descriptors(schema.data)
                if schema.name not in known.types:
                    known = ViewFormatError(f"schema {schema.name!r} is not in its descriptor set")
            except ProtobufError as exc:
                known = ViewFormatError(f"schema {schema.name!r}: unreadable descriptor: {exc}")
            self._descriptors[schema.id] = known
        if isinstance(known, ViewFormatError):
            raise known
        return known

    def descriptors(self, schema: Schema) -> Descriptors:
        """The message types of a protobuf schema (ViewFormatError if unreadable)."""
        return self._descriptor(schema)


def _from_json(schema_name: str, data: bytes) -> dict[str, Any]:
    try:
        message = json.loads(data)
    except ValueError as exc:
        raise ViewFormatError(f"not JSON: {exc}") from None
    if not isinstance(message, dict):
        raise ViewFormatError(f"not a JSON object: {type(message).__name__}")
    if schema_name == "foxglove.CompressedImage":  # its one binary field, base64 in JSON
        try:
            message["data"] = base64.b64decode(message.get("data", ""), validate=True)
        except (binascii.Error, TypeError, ValueError) as exc:
            raise ViewFormatError(f"image data is not base64: {exc}") from None
    return message
