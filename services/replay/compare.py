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

Two figures sum up how far apart the differing pairs are: the largest corner
distance in pixels (tracks both tracking, detections both found: a corner set
of a lost track is zeros and says nothing), and the largest difference of a
velocity component (``cmd/velocity`` and ``ibvs/status``, m/s or rad/s).
"""

from __future__ import annotations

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
    recorded: Mapping[str, Sequence[bytes]],
    fresh: Mapping[str, Sequence[bytes]],
    last_input_seq: Mapping[str, int] | None = None,
) -> Comparison:
    """Compare the payloads of each key name in ``recorded`` (arrival order) with ``fresh``.

    Parameters
    ----------
    recorded, fresh : mapping of key name to list of bytes
        Payloads per key-table name, in the order they were received. Keys of
        ``fresh`` absent from ``recorded`` are compared too (all extra).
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
        msg_type = keys.spec_for(name).msg_type
        rec = _by_seq(recorded.get(name, ()), msg_type)
        new = _by_seq(fresh.get(name, ()), msg_type)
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


def _by_seq(payloads: Sequence[bytes], msg_type: type) -> dict[int | None, list[tuple[bytes, Any]]]:
    groups: dict[int | None, list[tuple[bytes, Any]]] = defaultdict(list)
    for payload in payloads:
        msg: Any
        try:
            msg = schemas.decode(payload, msg_type)
        except DecodeError:
            msg = None
        groups[getattr(msg, "seq", None)].append((payload, msg))
    return groups


def _compare_pair(
    name: str, a: tuple[bytes, Any], b: tuple[bytes, Any], result: Comparison
) -> str | None:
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
        recorded = msgpack.unpackb(a[0], raw=False)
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
