"""Reading protobuf viewing messages back: the wire format walked against a descriptor.

The viewing channels are encoded by foxglove-sdk, whose schema records are protobuf
``FileDescriptorSet`` s. Reading them back (``helipad inspect`` checks every payload,
``helipad report`` draws the camera view, tests check the layout against real
messages) needs no encoder, only the wire format: varints, fixed 32/64-bit values
and length-delimited fields, read here against the message types of the descriptor
set. Decoded messages are dicts with proto3 defaults filled in (the encoder leaves
zero values out), so they read like the Foxglove JSON of the same message.

Pure: bytes in, dicts out; every malformed input is a :class:`ProtobufError`.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

# FieldDescriptorProto.Type values (google/protobuf/descriptor.proto).
_DOUBLE, _FLOAT, _INT64, _UINT64, _INT32, _FIXED64, _FIXED32, _BOOL = 1, 2, 3, 4, 5, 6, 7, 8
_STRING, _GROUP, _MESSAGE, _BYTES, _UINT32, _ENUM = 9, 10, 11, 12, 13, 14
_SFIXED32, _SFIXED64, _SINT32, _SINT64 = 15, 16, 17, 18
_LABEL_REPEATED = 3

_VARINT_TYPES = {_INT64, _UINT64, _INT32, _BOOL, _UINT32, _ENUM, _SINT32, _SINT64}
_FIXED64_TYPES = {_DOUBLE, _FIXED64, _SFIXED64}
_FIXED32_TYPES = {_FLOAT, _FIXED32, _SFIXED32}
_DEFAULTS: dict[int, Any] = {_STRING: "", _BYTES: b"", _BOOL: False, _DOUBLE: 0.0, _FLOAT: 0.0}
_WIRE_OF = {
    **dict.fromkeys(_VARINT_TYPES, 0),
    **dict.fromkeys(_FIXED64_TYPES, 1),
    **dict.fromkeys(_FIXED32_TYPES, 5),
    _STRING: 2,
    _BYTES: 2,
    _MESSAGE: 2,
}
#: Nesting deeper than this is refused (a hostile payload must not exhaust the stack).
MAX_DEPTH = 32


class ProtobufError(ValueError):
    """A payload or descriptor that is not valid protobuf of the expected type."""


@dataclass(frozen=True)
class FieldType:
    """One field of a message type: its name, wire-level type and, for messages, type."""

    name: str
    type: int
    type_name: str
    repeated: bool

    @property
    def is_message(self) -> bool:
        return self.type == _MESSAGE

    @property
    def is_numeric(self) -> bool:
        return self.type in (_VARINT_TYPES | _FIXED32_TYPES | _FIXED64_TYPES) - {_BOOL}

    @property
    def is_string(self) -> bool:
        return self.type == _STRING


def _varint(data: bytes | memoryview, pos: int) -> tuple[int, int]:
    result = shift = 0
    while True:
        if pos >= len(data):
            raise ProtobufError("truncated varint")
        byte = data[pos]
        pos += 1
        result |= (byte & 0x7F) << shift
        if not byte & 0x80:
            return result, pos
        shift += 7
        if shift >= 70:
            raise ProtobufError("varint longer than 10 bytes")


def wire_fields(data: bytes | memoryview) -> Iterator[tuple[int, int, Any]]:
    """``(field number, wire type, raw value)`` of each field of one message, in order.

    The raw value is an int for varint and fixed fields (fixed ones as unsigned
    little-endian) and a memoryview for length-delimited ones.
    """
    view = memoryview(data)
    pos, end = 0, len(view)
    while pos < end:
        key, pos = _varint(view, pos)
        number, wire = key >> 3, key & 7
        if number == 0:
            raise ProtobufError("field number 0")
        value: Any
        if wire == 0:
            value, pos = _varint(view, pos)
        elif wire in (1, 5):
            size = 8 if wire == 1 else 4
            if pos + size > end:
                raise ProtobufError(f"truncated fixed{8 * size} field {number}")
            value = int.from_bytes(view[pos : pos + size], "little")
            pos += size
        elif wire == 2:
            size, pos = _varint(view, pos)
            if pos + size > end:
                raise ProtobufError(f"field {number} claims {size} bytes, {end - pos} remain")
            value = view[pos : pos + size]
            pos += size
        else:
            raise ProtobufError(f"wire type {wire} of field {number} is not supported")
        yield number, wire, value


def _text(value: Any, what: str) -> str:
    try:
        return bytes(value).decode("utf-8")
    except (UnicodeDecodeError, TypeError) as exc:
        raise ProtobufError(f"{what}: not UTF-8 text") from exc


class Descriptors:
    """The message types of one ``FileDescriptorSet``, by full name (``foxglove.Color``).

    Raises
    ------
    ProtobufError
        When ``data`` is not a readable descriptor set.
    """

    def __init__(self, data: bytes) -> None:
        self.types: dict[str, dict[int, FieldType]] = {}
        for number, wire, file_bytes in wire_fields(data):
            if number == 1 and wire == 2:
                self._file(file_bytes)
        if not self.types:
            raise ProtobufError("descriptor set defines no message type")

    def _file(self, data: memoryview) -> None:
        package, messages = "", []
        for number, wire, value in wire_fields(data):
            if number == 2 and wire == 2:
                package = _text(value, "package name")
            elif number == 4 and wire == 2:
                messages.append(value)
        for message in messages:
            self._message(message, package)

    def _message(self, data: memoryview, scope: str) -> None:
        name, fields, nested = "", {}, []
        for number, wire, value in wire_fields(data):
            if number == 1 and wire == 2:
                name = _text(value, "message name")
            elif number == 2 and wire == 2:
                field = self._field(value)
                fields[field[0]] = field[1]
            elif number == 3 and wire == 2:
                nested.append(value)
        full = f"{scope}.{name}" if scope else name
        self.types[full] = fields
        for message in nested:
            self._message(message, full)

    @staticmethod
    def _field(data: memoryview) -> tuple[int, FieldType]:
        name, number, label, kind, type_name = "", 0, 1, 0, ""
        for num, wire, value in wire_fields(data):
            if num == 1 and wire == 2:
                name = _text(value, "field name")
            elif num == 3 and wire == 0:
                number = value
            elif num == 4 and wire == 0:
                label = value
            elif num == 5 and wire == 0:
                kind = value
            elif num == 6 and wire == 2:
                type_name = _text(value, "field type name").lstrip(".")
        if not name or number <= 0 or kind not in _WIRE_OF:
            raise ProtobufError(f"field {name or '?'}: number {number}, type {kind} not readable")
        return number, FieldType(name, kind, type_name, label == _LABEL_REPEATED)

    def fields(self, type_name: str) -> dict[str, FieldType]:
        """The fields of message type ``type_name`` by name (KeyError if unknown)."""
        return {f.name: f for f in self.types[type_name].values()}

    def decode(self, type_name: str, data: bytes | memoryview, depth: int = 0) -> dict[str, Any]:
        """Message ``data`` of type ``type_name`` as a dict, proto3 defaults filled in."""
        if type_name not in self.types:
            raise ProtobufError(f"type {type_name!r} is not in the descriptor set")
        if depth > MAX_DEPTH:
            raise ProtobufError(f"messages nested deeper than {MAX_DEPTH}")
        spec = self.types[type_name]
        out: dict[str, Any] = {}
        for f in spec.values():
            if f.repeated:
                out[f.name] = []
            elif not f.is_message:
                out[f.name] = _DEFAULTS.get(f.type, 0)
        for number, wire, raw in wire_fields(data):
            found = spec.get(number)
            if found is None:
                continue  # an unknown field is skipped, as every protobuf reader does
            f = found
            if f.repeated and wire == 2 and _WIRE_OF[f.type] != 2:
                out[f.name].extend(self._packed(f, raw))
                continue
            if wire != _WIRE_OF[f.type]:
                raise ProtobufError(f"{type_name}.{f.name}: wire type {wire}, expected another")
            value = self._value(f, raw, depth)
            if f.repeated:
                out[f.name].append(value)
            else:
                out[f.name] = value
        return out

    def _value(self, f: FieldType, raw: Any, depth: int) -> Any:
        if f.type == _MESSAGE:
            return self.decode(f.type_name, raw, depth + 1)
        if f.type == _STRING:
            return _text(raw, f.name)
        if f.type == _BYTES:
            return bytes(raw)
        return _scalar(f.type, raw)

    @staticmethod
    def _packed(f: FieldType, raw: memoryview) -> list[Any]:
        values, pos = [], 0
        size = {0: 0, 1: 8, 5: 4}[_WIRE_OF[f.type]]
        while pos < len(raw):
            if size:
                if pos + size > len(raw):
                    raise ProtobufError(f"{f.name}: truncated packed values")
                value, pos = int.from_bytes(raw[pos : pos + size], "little"), pos + size
            else:
                value, pos = _varint(raw, pos)
            values.append(_scalar(f.type, value))
        return values


def _scalar(kind: int, raw: int) -> Any:
    if kind == _DOUBLE:
        return struct.unpack("<d", raw.to_bytes(8, "little"))[0]
    if kind == _FLOAT:
        return struct.unpack("<f", raw.to_bytes(4, "little"))[0]
    if kind == _BOOL:
        return bool(raw)
    if kind in (_SINT32, _SINT64):
        return (raw >> 1) ^ -(raw & 1)
    if kind in (_INT32, _INT64, _ENUM, _SFIXED64) and raw >= 1 << 63:
        return raw - (1 << 64)
    if kind == _SFIXED32 and raw >= 1 << 31:
        return raw - (1 << 32)
    return raw
