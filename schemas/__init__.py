"""The wire contract: every message the services exchange, and where.

* One frozen dataclass per key of the key table (:mod:`schemas.messages`),
  each with a wire name ``SCHEMA`` (``"helipad.CameraImage"``), a ``VERSION``
  and unit-bearing fields; a message is checked when it is built, so an
  instance is always valid.
* ``encode(msg) -> bytes`` writes a msgpack map holding ``schema``,
  ``version`` and every field; images are ``bin`` bytes plus
  encoding/width/height, never nested lists.
* ``decode(data, Type)`` and ``decode_any(data)`` reject anything else with a
  :class:`DecodeError` (a ``ValueError``) whose ``field`` names the culprit:
  wrong schema, unknown version, missing or extra field, wrong type (a bool
  is not an int; an int is accepted for a float), wrong array length, NaN or
  infinity, out-of-range value or enum, oversized payload, image size
  mismatch, truncated or garbage bytes. A receiving service drops, counts and
  logs such a message and keeps running.
* :mod:`schemas.keys` is the key-expression table (key, type, rate, recorded,
  crosses the link); services take keys from it, never from literals.
  :mod:`schemas.io` says what each service reads and publishes, and
  :mod:`schemas.link` which role may send what across the link, built from both.
* :func:`jsonschema_for` gives each type's JSON Schema for MCAP records.

Nothing here imports Zenoh: the glue in ``services.common`` moves the bytes.
"""

from typing import TYPE_CHECKING

# Loaded on first use (PEP 562), so that importing a light submodule such as
# ``schemas.phases`` (the landing library does) does not pull in msgpack.
_EXPORTS = {
    "schemas.codec": ("PAYLOAD", "DecodeError", "decode", "decode_any", "encode"),
    "schemas.fields": ("InvalidMessage",),
    "schemas.jsonschema": ("jsonschema_for", "to_json_dict"),
    "schemas.messages": (
        "BY_SCHEMA",
        "MESSAGE_TYPES",
        "N_CORNERS",
        "Altitude",
        "BridgeStatus",
        "CameraImage",
        "CameraInfo",
        "Detection",
        "EmergencyCommand",
        "HoverCommand",
        "IbvsStatus",
        "LandCommand",
        "Message",
        "ResumeCommand",
        "SearchFrame",
        "SimTruth",
        "TakeoffCommand",
        "Track",
        "VehicleState",
        "VelocityCommand",
        "corners_from_array",
    ),
}
_MODULE_OF = {name: module for module, names in _EXPORTS.items() for name in names}

if TYPE_CHECKING:
    from schemas.codec import PAYLOAD, DecodeError, decode, decode_any, encode
    from schemas.fields import InvalidMessage
    from schemas.jsonschema import jsonschema_for, to_json_dict
    from schemas.messages import (
        BY_SCHEMA,
        MESSAGE_TYPES,
        N_CORNERS,
        Altitude,
        BridgeStatus,
        CameraImage,
        CameraInfo,
        Detection,
        EmergencyCommand,
        HoverCommand,
        IbvsStatus,
        LandCommand,
        Message,
        ResumeCommand,
        SearchFrame,
        SimTruth,
        TakeoffCommand,
        Track,
        VehicleState,
        VelocityCommand,
        corners_from_array,
    )

__all__ = [
    "BY_SCHEMA",
    "MESSAGE_TYPES",
    "N_CORNERS",
    "PAYLOAD",
    "Altitude",
    "BridgeStatus",
    "CameraImage",
    "CameraInfo",
    "DecodeError",
    "Detection",
    "EmergencyCommand",
    "HoverCommand",
    "IbvsStatus",
    "InvalidMessage",
    "LandCommand",
    "Message",
    "ResumeCommand",
    "SearchFrame",
    "SimTruth",
    "TakeoffCommand",
    "Track",
    "VehicleState",
    "VelocityCommand",
    "corners_from_array",
    "decode",
    "decode_any",
    "encode",
    "jsonschema_for",
    "to_json_dict",
]


def __getattr__(name: str) -> object:
    module = _MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f"module 'schemas' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_MODULE_OF])
