"""Field kinds of the wire messages: one checker per kind, shared by
construction, decoding and JSON Schema generation.

A message field is declared with one of the helpers below (``int_field``,
``float_field``, ...), which attach a :class:`FieldSpec` to the dataclass
field. The spec turns a candidate value into its canonical Python form
(``int``, ``float``, ``bool``, ``str``, ``bytes`` or nested tuples of floats)
or raises :class:`InvalidMessage` naming the field, and describes itself as a
JSON Schema fragment. There is exactly one rule per kind, so a message built
in a service and a message decoded off the wire pass the same checks.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field
from typing import Any

import numpy as np

INT64_MIN = -(2**63)
INT64_MAX = 2**63 - 1

#: Default cap on string fields, in characters (reasons, ids): keeps small messages small.
DEFAULT_MAX_STR_LEN = 256

_SPEC_KEY = "helipad_spec"

#: Marks a value as "no default": the field is required on the wire.
_REQUIRED = object()


class InvalidMessage(ValueError):  # noqa: N818 (a value error, named for what it reports)
    """A message field holds a value the contract does not allow.

    Attributes
    ----------
    field : str
        The offending field, with an index path for nested arrays
        (``"corners_uv[3][1]"``), or ``"<payload>"`` for the payload as a whole.
    """

    def __init__(self, field: str, problem: str) -> None:
        super().__init__(f"{field}: {problem}")
        self.field = field
        self.problem = problem


def _type_name(value: object) -> str:
    return type(value).__name__


@dataclass(frozen=True)
class FieldSpec:
    """Base of the field kinds. ``doc`` becomes the JSON Schema description."""

    doc: str

    def check(self, value: Any, name: str) -> Any:
        """Return the canonical value or raise :class:`InvalidMessage`."""
        raise NotImplementedError

    def json_schema(self) -> dict[str, Any]:
        """This field as a JSON Schema (draft 2020-12) fragment."""
        raise NotImplementedError


@dataclass(frozen=True)
class IntSpec(FieldSpec):
    ge: int = INT64_MIN
    le: int = INT64_MAX

    def check(self, value: Any, name: str) -> int:
        if type(value) is int and self.ge <= value <= self.le:
            return value  # fast path: what the decoder almost always sees
        # bool is an int subclass in Python but a different type on the wire.
        if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Integral):
            raise InvalidMessage(name, f"expected an integer, got {_type_name(value)}")
        value = int(value)
        if not self.ge <= value <= self.le:
            raise InvalidMessage(name, f"{value} is outside [{self.ge}, {self.le}]")
        return value

    def json_schema(self) -> dict[str, Any]:
        return {"type": "integer", "minimum": self.ge, "maximum": self.le, "description": self.doc}


def _check_real(value: Any, name: str, ge: float, le: float) -> float:
    if type(value) is float and ge <= value <= le and math.isfinite(value):
        return value  # fast path: what the decoder almost always sees
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
        raise InvalidMessage(name, f"expected a number, got {_type_name(value)}")
    out = float(value)
    if not math.isfinite(out):
        raise InvalidMessage(name, f"{out} is not finite")
    if not ge <= out <= le:
        raise InvalidMessage(name, f"{out} is outside [{ge}, {le}]")
    return out


@dataclass(frozen=True)
class FloatSpec(FieldSpec):
    """A finite float; an integer is accepted and widened."""

    ge: float = -math.inf
    le: float = math.inf

    def check(self, value: Any, name: str) -> float:
        return _check_real(value, name, self.ge, self.le)

    def json_schema(self) -> dict[str, Any]:
        out: dict[str, Any] = {"type": "number", "description": self.doc}
        if math.isfinite(self.ge):
            out["minimum"] = self.ge
        if math.isfinite(self.le):
            out["maximum"] = self.le
        return out


@dataclass(frozen=True)
class BoolSpec(FieldSpec):
    def check(self, value: Any, name: str) -> bool:
        if not isinstance(value, bool | np.bool_):
            raise InvalidMessage(name, f"expected a bool, got {_type_name(value)}")
        return bool(value)

    def json_schema(self) -> dict[str, Any]:
        return {"type": "boolean", "description": self.doc}


@dataclass(frozen=True)
class StrSpec(FieldSpec):
    max_len: int = DEFAULT_MAX_STR_LEN

    def check(self, value: Any, name: str) -> str:
        if not isinstance(value, str):
            raise InvalidMessage(name, f"expected a string, got {_type_name(value)}")
        if len(value) > self.max_len:
            raise InvalidMessage(name, f"string of {len(value)} chars exceeds {self.max_len}")
        return value

    def json_schema(self) -> dict[str, Any]:
        return {"type": "string", "maxLength": self.max_len, "description": self.doc}


@dataclass(frozen=True)
class EnumSpec(FieldSpec):
    values: tuple[str, ...] = ()

    def check(self, value: Any, name: str) -> str:
        if not isinstance(value, str):
            raise InvalidMessage(name, f"expected a string, got {_type_name(value)}")
        if value not in self.values:
            raise InvalidMessage(name, f"{value[:40]!r} is not one of {list(self.values)}")
        return value

    def json_schema(self) -> dict[str, Any]:
        return {"type": "string", "enum": list(self.values), "description": self.doc}


@dataclass(frozen=True)
class BytesSpec(FieldSpec):
    """Opaque bytes (msgpack ``bin``); base64 in JSON, per the MCAP/Foxglove convention."""

    def check(self, value: Any, name: str) -> bytes:
        if isinstance(value, bytes):
            return value
        if isinstance(value, bytearray | memoryview):
            return bytes(value)
        raise InvalidMessage(name, f"expected bytes, got {_type_name(value)}")

    def json_schema(self) -> dict[str, Any]:
        return {"type": "string", "contentEncoding": "base64", "description": self.doc}


def _as_sequence(value: Any, name: str, length: int) -> list[Any]:
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, list | tuple):
        raise InvalidMessage(name, f"expected an array of {length}, got {_type_name(value)}")
    if len(value) != length:
        raise InvalidMessage(name, f"expected {length} elements, got {len(value)}")
    return list(value)


@dataclass(frozen=True)
class VecSpec(FieldSpec):
    """A fixed-length array of finite floats, held as a tuple."""

    length: int = 0

    def check(self, value: Any, name: str) -> tuple[float, ...]:
        items = _as_sequence(value, name, self.length)
        inf = math.inf
        return tuple(_check_real(v, f"{name}[{i}]", -inf, inf) for i, v in enumerate(items))

    def json_schema(self) -> dict[str, Any]:
        return {
            "type": "array",
            "items": {"type": "number"},
            "minItems": self.length,
            "maxItems": self.length,
            "description": self.doc,
        }


@dataclass(frozen=True)
class MatSpec(FieldSpec):
    """A fixed ``rows x cols`` array of finite floats: a list of rows on the wire."""

    rows: int = 0
    cols: int = 0

    def check(self, value: Any, name: str) -> tuple[tuple[float, ...], ...]:
        rows = _as_sequence(value, name, self.rows)
        inf = math.inf
        out = []
        for r, row in enumerate(rows):
            cells = _as_sequence(row, f"{name}[{r}]", self.cols)
            out.append(
                tuple(_check_real(v, f"{name}[{r}][{c}]", -inf, inf) for c, v in enumerate(cells))
            )
        return tuple(out)

    def json_schema(self) -> dict[str, Any]:
        row = {
            "type": "array",
            "items": {"type": "number"},
            "minItems": self.cols,
            "maxItems": self.cols,
        }
        return {
            "type": "array",
            "items": row,
            "minItems": self.rows,
            "maxItems": self.rows,
            "description": self.doc,
        }


def _declare(spec: FieldSpec, default: Any = _REQUIRED) -> Any:
    if default is _REQUIRED:
        return field(metadata={_SPEC_KEY: spec})
    return field(default=spec.check(default, "default"), metadata={_SPEC_KEY: spec})


def spec_of(dataclass_field: Any) -> FieldSpec:
    """The :class:`FieldSpec` attached to a dataclass field."""
    return dataclass_field.metadata[_SPEC_KEY]


def int_field(
    doc: str, *, ge: int = INT64_MIN, le: int = INT64_MAX, default: Any = _REQUIRED
) -> Any:
    """An integer field. With ``default``, a field added after the first writers: a payload
    without it (an older recording) decodes with that value. Declare such fields last."""
    return _declare(IntSpec(doc, ge, le), default)


def float_field(doc: str, *, ge: float = -math.inf, le: float = math.inf) -> Any:
    return _declare(FloatSpec(doc, ge, le))


def bool_field(doc: str) -> Any:
    return _declare(BoolSpec(doc))


def str_field(doc: str, *, max_len: int = DEFAULT_MAX_STR_LEN) -> Any:
    return _declare(StrSpec(doc, max_len))


def enum_field(doc: str, values: tuple[str, ...]) -> Any:
    return _declare(EnumSpec(doc, values))


def bytes_field(doc: str) -> Any:
    return _declare(BytesSpec(doc))


def vec_field(doc: str, length: int) -> Any:
    return _declare(VecSpec(doc, length))


def mat_field(doc: str, rows: int, cols: int) -> Any:
    return _declare(MatSpec(doc, rows, cols))
