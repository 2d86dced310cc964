"""msgpack codec for the wire messages.

A message on the wire is one msgpack map: ``schema`` (str), ``version``
(int) and every dataclass field under its own name; bytes travel as msgpack
``bin``, fixed-size arrays as arrays. :func:`decode` checks, in this order:
payload size against the type's cap, msgpack well-formedness, a map at the
top level, ``schema``, ``version``, missing then extra fields (a field declared
with a default, added after the first writers, may be missing: it takes the
default, so older recordings still decode), and finally every field's type
and range plus the cross-field rules (through the message's own constructor).
Any failure is a :class:`DecodeError` naming the field; nothing else escapes.
"""

from __future__ import annotations

from typing import Any, TypeVar

import msgpack

from schemas.fields import InvalidMessage
from schemas.messages import BY_SCHEMA, MESSAGE_TYPES, Message

M = TypeVar("M", bound=Message)

#: What the decoders accept (a Zenoh payload's ``to_bytes()`` is ``bytes``).
Buffer = bytes | bytearray | memoryview

#: ``DecodeError.field`` for problems with the payload as a whole.
PAYLOAD = "<payload>"

_RESERVED = ("schema", "version")
_LARGEST_MAX_BYTES = max(t.MAX_BYTES for t in MESSAGE_TYPES)


class DecodeError(InvalidMessage):
    """A payload is not a valid message of the expected type.

    Attributes
    ----------
    field : str
        The offending field (``"schema"``, ``"version"``, a field name, a
        nested path such as ``"corners_uv[3][1]"``), or ``"<payload>"``
        (:data:`PAYLOAD`) when the bytes as a whole are at fault.
    """


def encode(msg: Message) -> bytes:
    """Serialise a message to its msgpack map.

    Raises
    ------
    TypeError
        If ``msg`` is not one of the message types.
    """
    cls = type(msg)
    if BY_SCHEMA.get(getattr(cls, "SCHEMA", None)) is not cls:  # type: ignore[arg-type]
        raise TypeError(f"msg must be a schemas message, got {cls.__name__}")
    wire: dict[str, Any] = {"schema": cls.SCHEMA, "version": cls.VERSION}
    for name, _ in cls.field_specs():
        wire[name] = getattr(msg, name)
    return msgpack.packb(wire, use_bin_type=True)


def decode(data: Buffer, expected_type: type[M]) -> M:
    """Parse and check a payload as a message of ``expected_type``.

    Parameters
    ----------
    data : bytes-like
        The payload (``bytes``, ``bytearray`` or ``memoryview``).
    expected_type : type
        One of the message classes.

    Raises
    ------
    DecodeError
        If the payload is not a valid ``expected_type`` message.
    TypeError
        If ``expected_type`` is not a message class (a programming error).
    """
    if BY_SCHEMA.get(getattr(expected_type, "SCHEMA", None)) is not expected_type:  # type: ignore[arg-type]
        raise TypeError(f"expected_type must be a schemas message class, got {expected_type!r}")
    wire = _parse(data, expected_type.MAX_BYTES)
    _check_schema(wire, expected_type)
    return _build(wire, expected_type)


def decode_any(data: Buffer) -> Message:
    """Parse a payload as whichever message type its ``schema`` field names.

    Raises
    ------
    DecodeError
        If the payload is not a valid message of a known type.
    """
    wire = _parse(data, _LARGEST_MAX_BYTES)
    schema = wire.get("schema", None)
    if "schema" not in wire:
        raise DecodeError("schema", "missing")
    if not isinstance(schema, str) or schema not in BY_SCHEMA:
        raise DecodeError("schema", f"unknown schema {_short(schema)}")
    cls = BY_SCHEMA[schema]
    size = len(data)
    if size > cls.MAX_BYTES:
        raise DecodeError(PAYLOAD, f"{size} bytes exceeds the {cls.MAX_BYTES} cap of {schema}")
    _check_schema(wire, cls)
    return _build(wire, cls)


def _short(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _parse(data: Any, max_bytes: int) -> dict[Any, Any]:
    if not isinstance(data, bytes | bytearray | memoryview):
        raise DecodeError(PAYLOAD, f"expected bytes, got {type(data).__name__}")
    size = memoryview(data).nbytes
    if size > max_bytes:
        raise DecodeError(PAYLOAD, f"{size} bytes exceeds the {max_bytes} cap")
    try:
        # strict_map_key: only str/bytes keys, so a map key can never be unhashable.
        wire = msgpack.unpackb(data, raw=False, strict_map_key=True, use_list=True)
    except Exception as exc:  # any malformation (truncated, bad utf-8, trailing bytes...)
        problem = f"not a msgpack document ({type(exc).__name__}: {exc})"
        raise DecodeError(PAYLOAD, problem) from None
    if not isinstance(wire, dict):
        raise DecodeError(PAYLOAD, f"top level is {type(wire).__name__}, expected a map")
    return wire


def _check_schema(wire: dict[Any, Any], cls: type[Message]) -> None:
    if "schema" not in wire:
        raise DecodeError("schema", "missing")
    if wire["schema"] != cls.SCHEMA:
        raise DecodeError("schema", f"got {_short(wire['schema'])}, expected {cls.SCHEMA!r}")
    if "version" not in wire:
        raise DecodeError("version", "missing")
    version = wire["version"]
    if isinstance(version, bool) or not isinstance(version, int):
        raise DecodeError("version", f"expected an integer, got {type(version).__name__}")
    if version != cls.VERSION:
        raise DecodeError(
            "version", f"unknown version {version} of {cls.SCHEMA} (knows {cls.VERSION})"
        )


def _build(wire: dict[Any, Any], cls: type[M]) -> M:
    specs = cls.field_specs()
    defaults = cls.field_defaults()
    for name, _ in specs:
        if name not in wire and name not in defaults:
            raise DecodeError(name, "missing")
    known = {name for name, _ in specs}.union(_RESERVED)
    extra = next((k for k in wire if k not in known), None)
    if extra is not None:
        raise DecodeError(str(extra)[:60], f"unexpected field in {cls.SCHEMA}")
    try:
        return cls(**{name: wire[name] for name, _ in specs if name in wire})
    except InvalidMessage as exc:
        raise DecodeError(exc.field, exc.problem) from None
