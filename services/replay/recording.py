"""The raw messages of one run file, ready to be replayed.

A run file (``services.mcaptools``) holds one raw channel per key expression,
carrying the exact payload bytes that were published, and derived viewing
channels under ``view/...``. Only raw channels of keys in the table
(``schemas.keys``) are read; viewing channels and unknown keys are never
republished. Messages are ordered by log time (the recorder's receive time),
file order breaking ties, which is the order the services heard them in.

The camera kept as H.264 (``foxglove.CompressedVideo`` channels) is decoded back into
``camera/image`` messages at the log times of their units (``services.replay.video``);
the ``camera/video`` units themselves are read by no replayed service.

An unfinished file (a recorder killed with SIGKILL) is refused: what it lost
is unknown, so a replay of it could not be compared with anything.
``helipad mcap recover IN OUT`` turns it into a finished file that can be replayed.
"""

from __future__ import annotations

import fnmatch
import os
from dataclasses import dataclass, field
from typing import Any

from mcap.records import Channel, Message

from schemas import keys
from schemas.io import SERVICES, published_by, service_io
from services.mcaptools.recover import NotMcapError, ScanState, scan
from services.replay.video import (
    VideoReadStats,
    VideoUnitRecord,
    decode_units,
    video_channel,
)

#: The services a recording is replayed through: those that publish on input only
#: (the bridge acts on its own clock, the recorder and viz publish nothing).
REPLAYED = tuple(row.name for row in SERVICES if row.outputs and not row.periodic)
#: What they publish: the outputs a replay compares.
OUTPUT_KEYS = published_by(*REPLAYED)
#: What they read that none of them publishes: what the bridge gives them, republished
#: by default (``sim/truth`` and ``bridge/status`` are read by none).
INPUT_KEYS = tuple(
    dict.fromkeys(
        i.name for name in REPLAYED for i in service_io(name).inputs if i.name not in OUTPUT_KEYS
    )
)


class ReplayError(ValueError):
    """A run file that cannot be replayed, with the reason in plain words."""


@dataclass(frozen=True)
class Recorded:
    """One raw message of the run file.

    Attributes
    ----------
    key_expr : str
        The Zenoh key it was published on (the channel topic).
    name : str
        Its key-table name, e.g. ``"camera/image"``.
    vehicle : str
        The ``<vehicle>`` chunk of the key.
    payload : bytes
        The exact bytes received by the recorder.
    log_time_ns, publish_time_ns : int
        Receive time and message stamp.
    index : int
        Position in the file (ties in log time keep file order).
    """

    key_expr: str
    name: str
    vehicle: str
    payload: bytes
    log_time_ns: int
    publish_time_ns: int
    index: int


@dataclass
class Recording:
    """Every raw message of one vehicle in a run file, in log-time order."""

    path: str
    vehicle: str
    messages: list[Recorded] = field(default_factory=list)
    skipped_view: int = 0
    skipped_unknown: int = 0
    #: What decoding the camera's video gave (None: the file has no video channel).
    video: VideoReadStats | None = None

    def by_name(self, name: str) -> list[Recorded]:
        """The messages of one key, in log-time order."""
        return [m for m in self.messages if m.name == name]

    def names(self) -> set[str]:
        return {m.name for m in self.messages}


def select_keys(available: set[str], pattern: str | None) -> tuple[str, ...]:
    """The key names to republish: the input set, or those matching ``pattern``.

    ``pattern`` is a comma-separated list of shell-style globs over key names
    (``"camera/*,altitude"``); ``**`` and ``*`` both match across ``/``. It
    restricts the default input set.

    Raises
    ------
    ValueError
        If ``pattern`` is empty or selects no input key of the table.
    """
    if pattern is None:
        return tuple(n for n in INPUT_KEYS if n in available)
    globs = [g.strip() for g in pattern.split(",") if g.strip()]
    if not globs:
        raise ValueError(f"keys: empty pattern {pattern!r}")
    chosen = tuple(n for n in INPUT_KEYS if any(fnmatch.fnmatchcase(n, g) for g in globs))
    if not chosen:
        raise ValueError(f"keys: {pattern!r} matches none of the input keys {list(INPUT_KEYS)}")
    return tuple(n for n in chosen if n in available)


def load_recording(path: str | os.PathLike[str], vehicle: str | None = None) -> Recording:
    """Read the raw channels of a finished run file.

    Parameters
    ----------
    path : path-like
        The MCAP file.
    vehicle : str, optional
        The vehicle to replay when the file holds several.

    Raises
    ------
    ReplayError
        Not an MCAP file, unfinished or corrupt, no raw channels, several
        vehicles and none chosen, or the chosen vehicle absent.
    """
    path = os.fspath(path)
    state = ScanState(path)
    channels: dict[int, tuple[str, str, str] | None] = {}
    videos: dict[int, Any] = {}
    units: list[VideoUnitRecord] = []
    raw: list[Recorded] = []
    skipped_view = skipped_unknown = 0
    try:
        for record in scan(path, state):
            if isinstance(record, Channel):
                videos[record.id] = video_channel(record)
                channels[record.id] = None if videos[record.id] else _classify(record)
            elif isinstance(record, Message):
                vch = videos.get(record.channel_id)
                if vch is not None:
                    units.append(
                        VideoUnitRecord(
                            vch,
                            bytes(record.data),
                            int(record.log_time),
                            int(record.publish_time),
                            int(record.sequence),
                            len(raw) + len(units),
                        )
                    )
                    continue
                info = channels.get(record.channel_id)
                if info is None:
                    channel = state.channels.get(record.channel_id)
                    if channel is not None and _is_view(channel):
                        skipped_view += 1
                    else:
                        skipped_unknown += 1
                    continue
                key, name, veh = info
                raw.append(
                    Recorded(
                        key,
                        name,
                        veh,
                        bytes(record.data),
                        int(record.log_time),
                        int(record.publish_time),
                        len(raw) + len(units),
                    )
                )
    except NotMcapError as exc:
        raise ReplayError(str(exc)) from None
    except OSError as exc:
        raise ReplayError(f"{path}: cannot read: {exc}") from None
    if not state.complete or state.chunks_bad:
        reason = state.problem or f"{state.chunks_bad} corrupt chunks"
        raise ReplayError(
            f"{path}: not a finished recording ({reason}); "
            f"run 'helipad mcap recover {path} OUT.mcap' and replay OUT.mcap"
        )
    video_stats = None
    if units and state.complete and not state.chunks_bad:
        video_stats = VideoReadStats()
        raw += _decoded_frames(units, raw, video_stats)
    vehicles = sorted({m.vehicle for m in raw})
    if not vehicles:
        raise ReplayError(f"{path}: no raw helipad channels to replay (only viewing or unknown)")
    if vehicle is None:
        if len(vehicles) > 1:
            raise ReplayError(f"{path}: holds vehicles {vehicles}; choose one with --vehicle")
        vehicle = vehicles[0]
    elif vehicle not in vehicles:
        raise ReplayError(f"{path}: no messages of vehicle {vehicle!r} (it holds {vehicles})")
    mine = sorted((m for m in raw if m.vehicle == vehicle), key=lambda m: (m.log_time_ns, m.index))
    return Recording(path, vehicle, mine, skipped_view, skipped_unknown, video_stats)


def _decoded_frames(
    units: list[VideoUnitRecord], raw: list[Recorded], stats: VideoReadStats
) -> list[Recorded]:
    """The ``camera/image`` messages the video channels decode to, at their units' log
    times (a frame the file also holds raw is kept once, raw)."""
    from services.replay.consumed import decode_recorded

    raw_frames = set()
    for m in raw:
        if m.name == "camera/image" and (msg := decode_recorded(m)) is not None:
            raw_frames.add((msg.seq, msg.stamp_ns))
    out = []
    for unit, payload in decode_units(units, raw_frames, stats):
        vehicle = unit.channel.vehicle
        out.append(
            Recorded(
                keys.key_expr("camera/image", vehicle),
                "camera/image",
                vehicle,
                payload,
                unit.log_time_ns,
                unit.publish_time_ns,
                unit.index,
            )
        )
    return out


def _is_view(channel: Channel) -> bool:
    return channel.metadata.get("kind") == "view" or channel.topic.startswith("view/")


def _classify(channel: Channel) -> tuple[str, str, str] | None:
    """``(key_expr, name, vehicle)`` of a raw channel of the key table, else None."""
    if _is_view(channel) or channel.message_encoding != "msgpack":
        return None
    try:
        vehicle, spec = keys.spec_for_key_expr(channel.topic)
    except ValueError:
        return None
    return channel.topic, spec.name, vehicle
