"""Fresh outputs against recorded ones, message by message, matched by frame seq.

Pure: payload bytes in, a :class:`Comparison` out. For each output key the
recorded and the fresh messages are grouped by ``seq`` and paired in arrival
order within a seq (the tracker publishes two tracks for a frame after which
it applied a detection: the frame's, then the catch-up result). A pair is
identical when the payloads are the same bytes, or when the decoded messages
are equal field for field (floats exactly) outside the measurement fields of
:data:`MEASUREMENTS`, which report the wall-clock cost of a computation and
are not decisions (the detector's ``detect_ms``). A field the recorded payload lacks
(added after it was written: it decoded to its default) is not compared either.

A long replay keeps its outputs condensed where they may be large (search JPEGs:
:func:`condense`): the payload's digest and the decoded fields, bytes fields as their
digests, which decide identity exactly as the bytes do.

Two figures sum up how far apart the differing pairs are: the largest corner
distance in pixels (tracks both tracking, detections both found: a corner set
of a lost track is zeros and says nothing), and the largest difference of a
velocity component (``cmd/velocity`` and ``ibvs/status``, m/s or rad/s).
"""

from __future__ import annotations

import copy
import hashlib
from collections import defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import msgpack
import numpy as np

import schemas
from schemas import DecodeError, keys

#: Fields that measure a computation's wall-clock cost: excluded from identity.
MEASUREMENTS: dict[str, frozenset[str]] = {"detection": frozenset({"detect_ms"})}

_VELOCITY_FIELDS = ("vx_mps", "vy_mps", "vz_mps", "yaw_rate_radps")

#: Keys whose messages may exceed this (``MAX_BYTES``) are compared condensed.
LARGE_MESSAGE_BYTES = 16 * 1024


@dataclass(frozen=True)
class Condensed:
    """What comparing a large payload needs, without its bytes.

    Attributes
    ----------
    digest : bytes
        SHA-256 of the payload.
    msg : message or None
        The decoded message with each bytes field replaced by its SHA-256 (None:
        undecodable).
    present : frozenset of str
        The fields the payload's map holds (a field it lacks decoded to its default).
    """

    digest: bytes
    msg: Any
    present: frozenset[str]


def condense(name: str, payload: bytes) -> bytes | Condensed:
    """``payload`` itself on a key of small messages, its :class:`Condensed` form on a key
    whose messages may be large (the same for every payload of a key)."""
    msg_type = keys.spec_for(name).msg_type
    if msg_type.MAX_BYTES <= LARGE_MESSAGE_BYTES:
        return payload
    digest = hashlib.sha256(payload).digest()
    try:
        msg = schemas.decode(payload, msg_type)
    except DecodeError:
        return Condensed(digest, None, frozenset())
    slim = copy.copy(msg)  # frozen and validated: the digests are set past the checks
    for f, _ in msg.field_specs():
        value = getattr(msg, f)
        if isinstance(value, bytes):
            object.__setattr__(slim, f, hashlib.sha256(value).digest())
    return Condensed(digest, slim, frozenset(msgpack.unpackb(payload, raw=False)))


@dataclass
class KeyComparison:
    """Counts of one output key.

    ``missing``: recorded, not produced again; ``extra``: produced, not recorded;
    ``cut_at_end``: produced at its service's last recorded step (or later), not
    recorded: an output the run's stop cut off (not a difference).
    """

    recorded: int = 0
    fresh: int = 0
    identical: int = 0
    different: int = 0
    missing: int = 0
    extra: int = 0
    cut_at_end: int = 0

    def to_dict(self) -> dict[str, int]:
        return dict(vars(self))


@dataclass
class Comparison:
    """The outcome of comparing every output key."""

    per_key: dict[str, KeyComparison] = field(default_factory=dict)
    max_corner_diff_px: float = 0.0
    max_velocity_diff: float = 0.0
    differences: list[tuple[int, str]] = field(default_factory=list)  # (seq, description)

    @property
    def identical(self) -> int:
        return sum(k.identical for k in self.per_key.values())

    @property
    def different(self) -> int:
        return sum(k.different + k.missing + k.extra for k in self.per_key.values())

    @property
    def all_identical(self) -> bool:
        """Every recorded output produced again, identical, and nothing extra."""
        return self.different == 0 and self.identical > 0

    def first_differences(self, n: int = 5) -> list[str]:
        return [text for _, text in sorted(self.differences, key=lambda d: d[0])[:n]]

    def to_dict(self, n_listed: int = 5) -> dict[str, Any]:
        return {
            "identical": self.identical,
            "different": self.different,
            "all_identical": self.all_identical,
            "max_corner_diff_px": round(self.max_corner_diff_px, 6),
            "max_velocity_diff": round(self.max_velocity_diff, 6),
            "per_key": {name: k.to_dict() for name, k in sorted(self.per_key.items())},
            "first_differences": self.first_differences(n_listed),
        }


def compare_outputs(
    recorded: Mapping[str, Sequence[bytes | Condensed]],
    fresh: Mapping[str, Sequence[bytes | Condensed]],
    last_input_seq: Mapping[str, int] | None = None,
) -> Comparison:
    """Compare the payloads of each key name in ``recorded`` (arrival order) with ``fresh``.

    Parameters
    ----------
    recorded, fresh : mapping of key name to list of bytes or Condensed
        Payloads per key-table name, in the order they were received, whole or
        condensed (:func:`condense`; whole ones of a large key are condensed here).
        Keys of ``fresh`` absent from ``recorded`` are compared too (all extra).
    last_input_seq : mapping of key name to int, optional
        Per output key, the seq of its service's last recorded step: an output
        produced at that seq or later and not recorded is ``cut_at_end`` (the run
        stopped before it was recorded), not extra.

    Raises
    ------
    ValueError
        If a name is not in the key table.
    """
    result = Comparison()
    for name in sorted(set(recorded) | set(fresh)):
        rec = _by_seq(name, recorded.get(name, ()))
        new = _by_seq(name, fresh.get(name, ()))
        stats = KeyComparison(recorded=len(recorded.get(name, ())), fresh=len(fresh.get(name, ())))
        result.per_key[name] = stats
        for seq in sorted(set(rec) | set(new), key=lambda s: (s is None, s or 0)):
            a, b = rec.get(seq, []), new.get(seq, [])
            label = "?" if seq is None else str(seq)
            for i in range(max(len(a), len(b))):
                where = f"{name} seq {label}" + (f" #{i + 1}" if i else "")
                order = -1 if seq is None else seq
                if i >= len(b):
                    stats.missing += 1
                    result.differences.append((order, f"{where}: recorded, not produced"))
                elif i >= len(a):
                    end = (last_input_seq or {}).get(name)
                    if end is not None and seq is not None and seq >= end:
                        stats.cut_at_end += 1
                        continue
                    stats.extra += 1
                    result.differences.append((order, f"{where}: produced, not recorded"))
                else:
                    text = _compare_pair(name, a[i], b[i], result)
                    if text is None:
                        stats.identical += 1
                    else:
                        stats.different += 1
                        result.differences.append((order, f"{where}: {text}"))
    return result


#: One output to compare: its bytes (or digest), decoded message, fields present (None:
#: read them from the bytes).
_Item = tuple[bytes, Any, frozenset[str] | None]


def _by_seq(name: str, payloads: Sequence[bytes | Condensed]) -> dict[int | None, list[_Item]]:
    msg_type = keys.spec_for(name).msg_type
    groups: dict[int | None, list[_Item]] = defaultdict(list)
    for payload in payloads:
        c = payload if isinstance(payload, Condensed) else condense(name, payload)
        if isinstance(c, Condensed):
            groups[getattr(c.msg, "seq", None)].append((c.digest, c.msg, c.present))
            continue
        msg: Any
        try:
            msg = schemas.decode(c, msg_type)
        except DecodeError:
            msg = None
        groups[getattr(msg, "seq", None)].append((c, msg, None))
    return groups


def _compare_pair(name: str, a: _Item, b: _Item, result: Comparison) -> str | None:
    """None when identical, else a one-line description; updates the figures."""
    if a[0] == b[0]:
        return None
    old, new = a[1], b[1]
    if old is None or new is None:
        return "payload bytes differ (undecodable)"
    ignored = MEASUREMENTS.get(name, frozenset())
    changed = [
        f
        for f in old.__dataclass_fields__
        if f not in ignored and getattr(old, f) != getattr(new, f)
    ]
    if any(f in old.field_defaults() for f in changed):  # added later: older files lack it
        recorded = a[2] if a[2] is not None else msgpack.unpackb(a[0], raw=False)
        changed = [f for f in changed if f in recorded]
    if not changed:
        return None
    parts = []
    if "corners_uv" in changed and _has_geometry(name, old) and _has_geometry(name, new):
        d = float(np.max(np.linalg.norm(old.corners_array() - new.corners_array(), axis=1)))
        result.max_corner_diff_px = max(result.max_corner_diff_px, d)
        parts.append(f"corners up to {d:.3g} px apart")
    velocity = [f for f in _VELOCITY_FIELDS if f in changed]
    if velocity:
        d = max(abs(float(getattr(old, f)) - float(getattr(new, f))) for f in velocity)
        result.max_velocity_diff = max(result.max_velocity_diff, d)
        parts.append(f"velocity up to {d:.3g} apart")
    for f in changed:
        if f in ("corners_uv", "data", *_VELOCITY_FIELDS):
            continue
        parts.append(f"{f} {_short(getattr(old, f))} -> {_short(getattr(new, f))}")
    if "data" in changed:
        parts.append("data bytes differ")
    return "; ".join(parts)


def _has_geometry(name: str, msg: Any) -> bool:
    if name == "track":
        return bool(msg.status == "tracking")
    if name == "detection":
        return bool(msg.found)
    return False


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."
