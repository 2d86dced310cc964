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

A :class:`Recording` is an index: one pass over the file (``services.replay.mcapstream``)
keeps the small payloads and locates the large ones (frames, search JPEGs) with their
seq; a :class:`PayloadReader` per replay thread reads those, or decodes the video's
frames, as they are delivered. So the memory a replay needs does not grow with the
length of its camera.

An unfinished file (a recorder killed with SIGKILL) is refused: what it lost
is unknown, so a replay of it could not be compared with anything.
``helipad mcap recover IN OUT`` turns it into a finished file that can be replayed.
"""

from __future__ import annotations

import fnmatch
import os
import threading
from dataclasses import dataclass, field
from typing import Any

from mcap.records import Channel, Schema

import schemas
from schemas import keys
from schemas.io import SERVICES, published_by, service_io
from services.mcaptools.recover import NotMcapError, ScanState, scan
from services.replay.mcapstream import (
    ChunkCursor,
    ChunkInfo,
    Located,
    Location,
    StreamError,
    walk,
)
from services.replay.video import (
    UnitDecoder,
    UnitEntry,
    VideoChannel,
    VideoCursor,
    VideoReadStats,
    VideoUnitRecord,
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


#: Payloads up to this size are kept with the index of the file; larger ones (camera
#: frames, search JPEGs) are read from the file when a replay delivers them.
HELD_MAX_BYTES = 16 * 1024


class ReplayError(ValueError):
    """A run file that cannot be replayed, with the reason in plain words."""


@dataclass(frozen=True, slots=True)
class FileRef:
    """A payload left in the file: where it lies, and the ``seq`` it carries."""

    source: RunFile
    at: Location
    seq: int | None


@dataclass(frozen=True, slots=True)
class FrameRef:
    """A ``camera/image`` payload decoded from unit ``unit`` of a video channel."""

    source: RunFile
    channel_id: int
    unit: int
    seq: int


@dataclass(frozen=True, slots=True)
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
    data : bytes or None
        The exact bytes received, when held (None: left in the file, see ``ref``).
    log_time_ns, publish_time_ns : int
        Receive time and message stamp.
    index : int
        Position in the file (ties in log time keep file order).
    ref : FileRef, FrameRef or None
        Where the payload is read (or decoded) from when it is not held.
    """

    key_expr: str
    name: str
    vehicle: str
    data: bytes | None
    log_time_ns: int
    publish_time_ns: int
    index: int
    ref: FileRef | FrameRef | None = None

    @property
    def payload(self) -> bytes:
        """The exact bytes received. One left in the file is read through the file's
        shared reader: a replay reads through a :class:`PayloadReader` of its own."""
        if self.data is not None:
            return self.data
        assert self.ref is not None, "a Recorded holds its data or a ref"
        return self.ref.source.read_shared(self)


class PayloadReader:
    """Reads the payloads of recorded messages for one thread, in the order it needs them.

    A reader keeps, per file, one position in the raw messages and one decoder per
    video channel: delivering in log-time order (what every replay does) reads each
    chunk once and decodes each unit once. Use as a context manager (it closes its files).
    """

    def __init__(self) -> None:
        self._cursors: dict[int, ChunkCursor] = {}  # by id of the RunFile
        self._videos: dict[tuple[int, int], VideoCursor] = {}
        self._video_files: list[ChunkCursor] = []

    def payload(self, message: Recorded) -> bytes:
        """The payload of ``message``.

        Raises
        ------
        ReplayError
            The file cannot be read again, or changed since it was indexed.
        """
        ref = message.ref
        if ref is None:
            assert message.data is not None
            return message.data
        try:
            if isinstance(ref, FileRef):
                return self._cursor(ref.source).read(ref.at)
            key = (id(ref.source), ref.channel_id)
            if key not in self._videos:
                source = ref.source
                read = ChunkCursor(source.path, source.chunks)  # its own: units interleave
                self._video_files.append(read)
                self._videos[key] = VideoCursor(
                    source.video_channels[ref.channel_id], source.units[ref.channel_id], read.read
                )
            return self._videos[key].frame(ref.unit)
        except OSError as exc:
            raise ReplayError(f"{ref.source.path}: cannot read: {exc}") from None
        except StreamError as exc:
            raise ReplayError(f"{ref.source.path}: changed since it was indexed ({exc})") from None
        except ValueError as exc:  # a video unit that decoded to a frame then, not now
            raise ReplayError(f"{ref.source.path}: {exc}") from None

    def _cursor(self, source: RunFile) -> ChunkCursor:
        cursor = self._cursors.get(id(source))
        if cursor is None:
            cursor = self._cursors[id(source)] = ChunkCursor(source.path, source.chunks)
        return cursor

    def close(self) -> None:
        for cursor in (*self._cursors.values(), *self._video_files):
            cursor.close()
        self._cursors.clear()
        self._videos.clear()
        self._video_files.clear()

    def __enter__(self) -> PayloadReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass(eq=False)
class RunFile:
    """What the index of a file keeps to read its payloads again: its chunks, and per
    video channel its units."""

    path: str
    chunks: list[ChunkInfo] = field(default_factory=list)
    video_channels: dict[int, VideoChannel] = field(default_factory=dict)
    units: dict[int, list[UnitEntry]] = field(default_factory=dict)
    _shared: PayloadReader = field(default_factory=PayloadReader, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def read_shared(self, message: Recorded) -> bytes:
        """``message``'s payload through the reader every ``Recorded.payload`` shares."""
        with self._lock:
            return self._shared.payload(message)

    def close(self) -> None:
        with self._lock:
            self._shared.close()


@dataclass
class Recording:
    """Every raw message of one vehicle in a run file, in log-time order.

    ``messages`` is the index: payloads larger than :data:`HELD_MAX_BYTES` stay in the
    file (``source``) and are read when delivered (:class:`PayloadReader`).
    """

    path: str
    vehicle: str
    messages: list[Recorded] = field(default_factory=list)
    skipped_view: int = 0
    skipped_unknown: int = 0
    #: What decoding the camera's video gave (None: the file has no video channel).
    video: VideoReadStats | None = None
    source: RunFile | None = None

    def by_name(self, name: str) -> list[Recorded]:
        """The messages of one key, in log-time order."""
        return [m for m in self.messages if m.name == name]

    def names(self) -> set[str]:
        return {m.name for m in self.messages}

    def close(self) -> None:
        """Close the file the shared reader of ``Recorded.payload`` keeps open."""
        if self.source is not None:
            self.source.close()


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
    """Index the raw channels of a finished run file.

    One pass over the file, one message in memory at a time: small payloads are kept,
    large ones located (their ``seq`` read), video channels decoded once to know which
    units give a frame (the frames are decoded again when delivered).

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
    index = _Index(RunFile(path))
    try:
        for item in walk(path, index.source.chunks):
            index.add(item)
    except NotMcapError as exc:
        raise ReplayError(str(exc)) from None
    except OSError as exc:
        raise ReplayError(f"{path}: cannot read: {exc}") from None
    except StreamError as exc:
        raise ReplayError(
            f"{path}: not a finished recording ({_scan_problem(path) or exc}); "
            f"run 'helipad mcap recover {path} OUT.mcap' and replay OUT.mcap"
        ) from None
    raw = index.raw + index.decoded_frames()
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
    return Recording(
        path, vehicle, mine, index.skipped_view, index.skipped_unknown, index.stats, index.source
    )


def _scan_problem(path: str) -> str | None:
    """Why ``scan`` finds the file unfinished or corrupt (the words ``helipad mcap``
    uses), None if it does not."""
    state = ScanState(path)
    try:
        for _ in scan(path, state):
            pass
    except (NotMcapError, OSError) as exc:
        return str(exc)
    if state.complete and not state.chunks_bad:
        return None
    return state.problem or f"{state.chunks_bad} corrupt chunks"


class _Index:
    """What one pass over a file keeps (see :func:`load_recording`)."""

    def __init__(self, source: RunFile) -> None:
        self.source = source
        self.channels: dict[int, tuple[str, str, str] | None] = {}
        self.views: set[int] = set()
        self.raw: list[Recorded] = []
        self.skipped_view = self.skipped_unknown = 0
        self.stats: VideoReadStats | None = None
        self._decoder: UnitDecoder | None = None
        self._frames: list[tuple[VideoUnitRecord, int, int, int]] = []  # unit, k, seq, stamp
        self._raw_frames: set[tuple[int, int]] = set()  # (seq, stamp) of raw camera/image
        self._count = 0

    def add(self, item: Schema | Channel | Located) -> None:
        if isinstance(item, Channel):
            vch = video_channel(item)
            if vch is not None:
                self.source.video_channels[item.id] = vch
                self.source.units[item.id] = []
            self.channels[item.id] = None if vch else _classify(item)
            if _is_view(item):
                self.views.add(item.id)
        elif isinstance(item, Located):
            self._message(item)

    def _message(self, item: Located) -> None:
        record = item.message
        vch = self.source.video_channels.get(record.channel_id)
        if vch is not None:
            self._unit(vch, item)
            return
        info = self.channels.get(record.channel_id)
        if info is None:
            if record.channel_id in self.views:
                self.skipped_view += 1
            else:
                self.skipped_unknown += 1
            return
        key, name, veh = info
        data = bytes(record.data)
        ref = None
        if len(data) > HELD_MAX_BYTES or name == "camera/image":
            msg = _decode(name, data)
            if name == "camera/image" and msg is not None:
                self._raw_frames.add((msg.seq, msg.stamp_ns))
            if len(data) > HELD_MAX_BYTES:
                seq = getattr(msg, "seq", None)
                ref = FileRef(self.source, item.at, seq if isinstance(seq, int) else None)
        self.raw.append(
            Recorded(
                key,
                name,
                veh,
                None if ref else data,
                int(record.log_time),
                int(record.publish_time),
                self._next_index(),
                ref,
            )
        )

    def _unit(self, vch: VideoChannel, item: Located) -> None:
        record = item.message
        entry = UnitEntry(
            item.at,
            int(record.log_time),
            int(record.publish_time),
            int(record.sequence),
            self._next_index(),
        )
        units = self.source.units[vch.channel_id]
        units.append(entry)
        if self._decoder is None:
            self.stats = VideoReadStats()
            self._decoder = UnitDecoder(self.stats)
        unit = VideoUnitRecord(
            vch,
            bytes(record.data),
            entry.log_time_ns,
            entry.publish_time_ns,
            entry.sequence,
            entry.index,
        )
        got = self._decoder.decode(unit)
        if got is not None:
            self._frames.append((unit, len(units) - 1, got[0].seq, got[0].stamp_ns))

    def _next_index(self) -> int:
        self._count += 1
        return self._count - 1

    def decoded_frames(self) -> list[Recorded]:
        """The ``camera/image`` messages the video channels decode to, at their units' log
        times (a frame the file also holds raw is kept once, raw)."""
        out = []
        for unit, k, seq, stamp_ns in self._frames:
            if (seq, stamp_ns) in self._raw_frames:
                assert self.stats is not None
                self.stats.frames_already_raw += 1
                continue
            vehicle = unit.channel.vehicle
            out.append(
                Recorded(
                    keys.key_expr("camera/image", vehicle),
                    "camera/image",
                    vehicle,
                    None,
                    unit.log_time_ns,
                    unit.publish_time_ns,
                    unit.index,
                    FrameRef(self.source, unit.channel.channel_id, k, seq),
                )
            )
        return out


def _decode(name: str, data: bytes) -> Any:
    try:
        return schemas.decode(data, keys.spec_for(name).msg_type)
    except schemas.DecodeError:
        return None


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
