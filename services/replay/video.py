"""The camera's video channels of a run file, decoded back into ``camera/image`` frames.

A run file may keep the camera as H.264 (``services.mcaptools.video``) instead of raw
frames. Each video channel is one stream, decoded in file order (the order it was
written, its decoding order) with the bridge's own decoder and settings
(``helipad.h264.H264Decoder``, to the channel's ``image_encoding``):

* ``bridge`` streams: the units the live bridge decoded, so the frames are bit for bit
  the ``camera/image`` it published (seq: the unit's MCAP ``sequence``; stamp: its
  publish time). A unit missing from the file (a gap in the sequence) breaks the
  references of what follows: frames are skipped, counted, until the next IDR. A
  sequence that goes back is a restarted bridge: a fresh decoder.
* ``recorder`` streams: encoded by the recorder from raw frames; lossy (``exact``
  false), so a replay of them is not the live run.

A stream is decoded once when the file is indexed (which units give a frame, and the
counts), and again, on demand, by each reader of its frames (:class:`VideoCursor`):
a replay holds the frame it delivers, never the decoded camera.

A message that does not parse is counted and the stream resynchronised at the next
IDR. A unit the decoder rejects is counted and decoding goes on, as the live decoder
did with the same unit. Nothing fails the replay and nothing is lost silently:
:class:`VideoReadStats` goes into the replay's summary.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

import schemas
from schemas import keys
from schemas.messages import IMAGE_ENCODINGS, CameraImage, CameraVideo
from services.mcaptools.video import (
    SOURCE_BRIDGE,
    SOURCE_RECORDER,
    VIDEO_ENCODING,
    VIDEO_KIND,
    decode_video,
)
from services.replay.mcapstream import Location

log = logging.getLogger("helipad.replay")

NAL_IDR = 5


@dataclass(frozen=True)
class VideoChannel:
    """A video channel of the file: its topic's vehicle, source and pixel layout.

    ``raw``: a msgpack ``camera/video`` channel (units the recorder could not put in
    the video channel), each message a ``CameraVideo`` with its own layout.
    """

    channel_id: int
    vehicle: str
    source: str
    image_encoding: str
    raw: bool = False


@dataclass(frozen=True)
class VideoUnitRecord:
    """One message of a video channel (``data``: its protobuf bytes, or a
    ``CameraVideo`` msgpack payload on a raw channel)."""

    channel: VideoChannel
    data: bytes
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    index: int


@dataclass
class VideoReadStats:
    """What decoding the video channels gave (in the replay summary as ``video``)."""

    sources: set[str] = field(default_factory=set)
    units: int = 0
    frames: int = 0
    frames_already_raw: int = 0
    bad_messages: int = 0
    decode_errors: int = 0
    no_frame: int = 0
    units_lost: int = 0
    skipped_to_idr: int = 0
    restarts: int = 0

    @property
    def exact(self) -> bool:
        """The frames are the live ones: bridge video, nothing missing or unreadable (a
        unit the decoder rejects is not counted against it: the live decoder did too)."""
        return SOURCE_RECORDER not in self.sources and not (
            self.bad_messages or self.units_lost or self.skipped_to_idr
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "sources": sorted(self.sources),
            "exact": self.exact,
            "units": self.units,
            "frames": self.frames,
            "frames_already_raw": self.frames_already_raw,
            "bad_messages": self.bad_messages,
            "decode_errors": self.decode_errors,
            "units_without_frame": self.no_frame,
            "units_lost": self.units_lost,
            "skipped_to_idr": self.skipped_to_idr,
            "restarts": self.restarts,
        }


def video_channel(channel: Any) -> VideoChannel | None:
    """The :class:`VideoChannel` of an MCAP channel record, None if it is not one."""
    meta = channel.metadata
    if meta.get("kind") == VIDEO_KIND and channel.message_encoding == VIDEO_ENCODING:
        source = meta.get("source", "")
        image_encoding = meta.get("image_encoding", "")
    elif channel.message_encoding == "msgpack" and channel.topic.endswith("/camera/video"):
        source, image_encoding = SOURCE_BRIDGE, ""  # raw units: layout in each message
    else:
        return None
    raw = channel.message_encoding == "msgpack"
    try:
        vehicle, _ = keys.spec_for_key_expr(channel.topic)
    except ValueError:
        return None
    if source not in (SOURCE_BRIDGE, SOURCE_RECORDER):
        return None
    return VideoChannel(channel.id, vehicle, source, image_encoding, raw)


def has_idr(annexb: bytes) -> bool:
    """Whether an Annex-B access unit holds an IDR slice."""
    from services.bebop_bridge.video import split_annexb

    return any(nal and nal[0] & 0x1F == NAL_IDR for nal in split_annexb(annexb))


@dataclass
class _Stream:
    """Decoding state of one channel."""

    decoder: Any = None
    encoding: str = ""
    last_seq: int | None = None
    need_idr: bool = False


@dataclass(frozen=True)
class _Unit:
    """One unit, parsed: seq, stamp, pixel layout, Annex-B."""

    seq: int
    stamp_ns: int
    encoding: str
    data: bytes


def _parse(rec: VideoUnitRecord) -> _Unit:
    """Raises ValueError (schemas.DecodeError is one) for a message that does not parse."""
    if rec.channel.raw:
        msg = schemas.decode(rec.data, CameraVideo)
        return _Unit(msg.seq, msg.stamp_ns, msg.encoding, msg.data)
    video = decode_video(rec.data)
    if video.format != "h264":
        raise ValueError(f"format {video.format!r}, not h264")
    if rec.channel.image_encoding not in IMAGE_ENCODINGS:
        raise ValueError(f"channel image_encoding {rec.channel.image_encoding!r}")
    if video.stamp_ns != rec.publish_time_ns:
        raise ValueError(
            f"timestamp {video.stamp_ns} is not the publish time {rec.publish_time_ns}"
        )
    return _Unit(rec.sequence, video.stamp_ns, rec.channel.image_encoding, video.data)


class UnitDecoder:
    """Decodes the units of every channel in file order, one call a unit.

    The decoder state of a channel is sequential: a unit decodes only after every unit
    of its channel before it, so this is fed in file order, never skipping one.
    """

    def __init__(self, stats: VideoReadStats) -> None:
        self.stats = stats
        self._streams: dict[int, _Stream] = {}

    def decode(self, rec: VideoUnitRecord) -> tuple[_Unit, np.ndarray] | None:
        """The unit and its frame, None when it gives none (counted in ``stats``)."""
        from helipad.h264 import H264Decoder

        stats = self.stats
        stream = self._streams.setdefault(rec.channel.channel_id, _Stream())
        stats.sources.add(rec.channel.source)
        try:
            unit = _parse(rec)
        except ValueError as exc:
            stats.bad_messages += 1
            stream.need_idr = True
            if stats.bad_messages == 1:  # the count is in the summary
                log.warning("video message %d of %s unreadable: %s", rec.index, rec.channel, exc)
            return None
        stats.units += 1
        if stream.decoder is None or unit.encoding != stream.encoding or _restarted(stream, unit):
            if stream.decoder is not None:
                stats.restarts += 1
            stream.decoder = H264Decoder(color=unit.encoding == "bgr8")
            stream.encoding = unit.encoding
            stream.need_idr = False
        elif rec.channel.source == SOURCE_BRIDGE and stream.last_seq is not None:
            lost = unit.seq - stream.last_seq - 1
            if lost > 0:
                stats.units_lost += lost
                stream.need_idr = True
        stream.last_seq = unit.seq
        if stream.need_idr:
            if not has_idr(unit.data):
                stats.skipped_to_idr += 1
                return None
            stream.need_idr = False
        errors = stream.decoder.errors
        images = stream.decoder.decode(unit.data)
        if stream.decoder.errors > errors:
            stats.decode_errors += 1
            return None
        if not images:
            stats.no_frame += 1
            return None
        stats.frames += 1
        return unit, images[-1]


def frame_payload(unit: _Unit, image: np.ndarray) -> bytes:
    """The ``camera/image`` payload the bridge published for a decoded unit."""
    return schemas.encode(CameraImage.from_array(image, unit.stamp_ns, unit.seq))


@dataclass(frozen=True, slots=True)
class UnitEntry:
    """Where one unit of a video channel lies in the file, and its record's times."""

    at: Location
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    index: int


class VideoCursor:
    """The frames of one video channel, decoded on demand as a replay advances.

    ``frame(k)`` decodes the channel's units up to its ``k``-th (reading them with
    ``read``) and returns that unit's ``camera/image`` payload; asking for an earlier
    unit than the last starts the channel's decoding again from its first unit.
    """

    def __init__(
        self,
        channel: VideoChannel,
        units: Sequence[UnitEntry],
        read: Callable[[Location], bytes],
    ) -> None:
        self._channel, self._units, self._read = channel, units, read
        self._decoder = UnitDecoder(VideoReadStats())
        self._next = 0
        self._last: tuple[int, bytes] | None = None

    def frame(self, k: int) -> bytes:
        """The payload of the frame unit ``k`` decodes to.

        Raises
        ------
        ValueError
            If unit ``k`` gives no frame (it gave one when the file was indexed).
        """
        if self._last is not None and self._last[0] == k:
            return self._last[1]
        if k < self._next:
            self._decoder, self._next = UnitDecoder(VideoReadStats()), 0
        got = None
        while self._next <= k:
            entry = self._units[self._next]
            rec = VideoUnitRecord(
                self._channel,
                self._read(entry.at),
                entry.log_time_ns,
                entry.publish_time_ns,
                entry.sequence,
                entry.index,
            )
            got = self._decoder.decode(rec)
            self._next += 1
        if got is None:
            raise ValueError(f"video unit {k} of {self._channel} gives no frame a second time")
        self._last = (k, frame_payload(*got))
        return self._last[1]


def _restarted(stream: _Stream, unit: _Unit) -> bool:
    """A bridge unit numbered at or below the last one: a new bridge, a new stream."""
    return stream.last_seq is not None and unit.seq <= stream.last_seq
