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

A message that does not parse is counted and the stream resynchronised at the next
IDR. A unit the decoder rejects is counted and decoding goes on, as the live decoder
did with the same unit. Nothing fails the replay and nothing is lost silently:
:class:`VideoReadStats` goes into the replay's summary.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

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


def decode_units(
    units: list[VideoUnitRecord], raw_frames: set[tuple[int, int]], stats: VideoReadStats
) -> list[tuple[VideoUnitRecord, bytes]]:
    """Decode every channel's units (file order); ``(unit, camera/image payload)`` pairs.

    ``raw_frames``: ``(seq, stamp_ns)`` of frames the file also holds raw; those are
    decoded (the stream needs them) but not returned twice.
    """
    from helipad.h264 import H264Decoder

    streams: dict[int, _Stream] = {}
    out: list[tuple[VideoUnitRecord, bytes]] = []
    for rec in sorted(units, key=lambda u: u.index):
        stream = streams.setdefault(rec.channel.channel_id, _Stream())
        stats.sources.add(rec.channel.source)
        try:
            unit = _parse(rec)
        except ValueError as exc:
            stats.bad_messages += 1
            stream.need_idr = True
            if stats.bad_messages == 1:  # the count is in the summary
                log.warning("video message %d of %s unreadable: %s", rec.index, rec.channel, exc)
            continue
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
                continue
            stream.need_idr = False
        errors = stream.decoder.errors
        images = stream.decoder.decode(unit.data)
        if stream.decoder.errors > errors:
            stats.decode_errors += 1
            continue
        if not images:
            stats.no_frame += 1
            continue
        stats.frames += 1
        if (unit.seq, unit.stamp_ns) in raw_frames:
            stats.frames_already_raw += 1
            continue
        image = CameraImage.from_array(images[-1], unit.stamp_ns, unit.seq)
        out.append((rec, schemas.encode(image)))
    return out


def _restarted(stream: _Stream, unit: _Unit) -> bool:
    """A bridge unit numbered at or below the last one: a new bridge, a new stream."""
    return stream.last_seq is not None and unit.seq <= stream.last_seq
