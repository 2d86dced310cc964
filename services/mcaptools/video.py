"""The camera as H.264 video in a run file: one ``foxglove.CompressedVideo`` channel.

Raw frames cost about 680 MB a minute; the drone's own H.264 stream a few MB. The
recorder keeps the camera as one video channel (Foxglove shows it as it is):

* ``bridge`` source: the access units the bridge published on ``camera/video`` (the
  bebop backend), exactly as they arrived. The bridge's frames are what its decoder
  made of them, so a replay that decodes them with the same decoder gets the same
  frames, bit for bit; the raw ``camera/image`` frames they decode to are not written.
* ``recorder`` source (``record_video="h264"``): the recorder encodes the raw frames
  itself at the Bebop's bit rate (``helipad.h264.H264Encoder``). Lossy:
  a replay of it sees other pixels than the live services did.

Each message: topic ``helipad/<vehicle>/camera/video`` (bridge) or ``.../camera/image``
(recorder), encoding ``protobuf``, publish time the frame's ``stamp_ns`` and MCAP
``sequence`` its ``seq``; the channel's metadata says the source, the pixel layout the
frames decode to (``image_encoding``) and the key (``kind: video``). A frame the
recorder cannot put in the video (encoder error, a seq beyond 32 bits) is written raw.
"""

from __future__ import annotations

import functools
import logging
import queue
import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from schemas.messages import CameraImage, CameraVideo
from services.mcaptools.protodecode import Descriptors, ProtobufError

log = logging.getLogger(__name__)

VIDEO_SCHEMA = "foxglove.CompressedVideo"
VIDEO_ENCODING = "protobuf"
#: The channel ``kind`` of a video channel (raw channels: ``raw``, viewing: ``view``).
VIDEO_KIND = "video"
SOURCE_BRIDGE, SOURCE_RECORDER = "bridge", "recorder"
#: ``record_video`` values: raw frames (exact sim replay) or H.264 made by the recorder.
RECORD_VIDEO_MODES = ("raw", "h264")
#: Frame id of the camera in Foxglove.
FRAME_ID = "camera"
#: Recent bridge units remembered per vehicle to recognise the frames they decode to.
COVERED_MEMORY = 512
_U32 = 1 << 32


def video_schema() -> tuple[str, str, bytes]:
    """``(name, encoding, data)`` of the schema record: Foxglove's own descriptor set."""
    from foxglove.messages import CompressedVideo

    schema = CompressedVideo.get_schema()
    return schema.name, schema.encoding, bytes(schema.data)


def encode_video(stamp_ns: int, data: bytes, video_format: str = "h264") -> bytes:
    """One ``foxglove.CompressedVideo`` message (protobuf bytes)."""
    from foxglove.messages import CompressedVideo, Timestamp

    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return bytes(
        CompressedVideo(
            timestamp=Timestamp(sec=sec, nsec=nsec),
            frame_id=FRAME_ID,
            data=bytes(data),
            format=video_format,
        ).encode()
    )


@dataclass(frozen=True)
class VideoMessage:
    """A decoded ``foxglove.CompressedVideo``."""

    stamp_ns: int
    frame_id: str
    data: bytes
    format: str


@functools.cache
def _descriptors() -> Descriptors:
    return Descriptors(video_schema()[2])


def decode_video(buf: bytes) -> VideoMessage:
    """Read a ``foxglove.CompressedVideo`` against Foxglove's own descriptor.

    Raises
    ------
    ValueError
        Malformed protobuf (:class:`ProtobufError`), or a timestamp out of range.
    """
    msg = _descriptors().decode(VIDEO_SCHEMA, bytes(buf))
    ts = msg.get("timestamp", {})
    sec, nsec = ts.get("seconds", 0), ts.get("nanos", 0)
    if sec < 0 or not 0 <= nsec < 1_000_000_000:
        raise ProtobufError(f"timestamp: bad seconds/nanos {sec!r}/{nsec!r}")
    return VideoMessage(sec * 1_000_000_000 + nsec, msg["frame_id"], msg["data"], msg["format"])


def channel_metadata(name: str, source: str, image_encoding: str) -> dict[str, str]:
    """The metadata of a video channel (see the module docstring)."""
    return {
        "kind": VIDEO_KIND,
        "key": name,
        "source": source,
        "image_encoding": image_encoding,
        "exact": "true" if source == SOURCE_BRIDGE else "false",
    }


#: ``add(topic, metadata, log_time_ns, data, publish_time_ns, sequence)``: write one message.
AddVideo = Callable[[str, dict[str, str], int, bytes, int, int], None]


@dataclass
class VideoStats:
    """What the camera's video channels took in."""

    bridge_units: int = 0
    frames_covered: int = 0
    frames_encoded: int = 0
    encode_fallbacks: int = 0


class CameraRecorder:
    """Routes the camera's messages of a run writer (see the module docstring).

    ``on_video`` writes a bridge unit; ``on_image`` says whether a raw frame is taken
    care of (carried by a unit already written, or queued for the recorder's encoder);
    False: write it raw. The encoder runs on a thread of its own behind a bounded
    queue whose ``put`` waits (the recorder lags, nothing is dropped); a frame it fails
    on goes to ``write_raw``.
    """

    def __init__(
        self,
        mode: str,
        add: AddVideo,
        write_raw: Callable[[str, bytes, int], None],
        *,
        max_bitrate_bps: int | None = None,
        queue_size: int = 30,
    ) -> None:
        if mode not in RECORD_VIDEO_MODES:
            raise ValueError(f"record_video must be one of {RECORD_VIDEO_MODES}, got {mode!r}")
        self.mode = mode
        self.stats = VideoStats()
        self._add, self._write_raw = add, write_raw
        self._bitrate = max_bitrate_bps  # None: the Bebop's own (H264Encoder's default)
        self._covered: dict[str, OrderedDict[tuple[int, int], None]] = {}
        self._bridge_vehicles: set[str] = set()
        self._queue: queue.Queue[tuple[str, str, CameraImage, bytes, int] | None] = queue.Queue(
            maxsize=queue_size
        )
        self._encoders: dict[str, tuple[tuple[int, int, str], Any]] = {}
        self._thread: threading.Thread | None = None
        if mode == "h264":
            self._thread = threading.Thread(target=self._encode_loop, name="mcap-h264", daemon=True)
            self._thread.start()

    def on_video(self, vehicle: str, key_expr: str, msg: CameraVideo, log_time_ns: int) -> bool:
        """Write one bridge unit; False when it cannot be (write it raw)."""
        if msg.seq >= _U32:
            return False
        self._add(
            key_expr,
            channel_metadata("camera/video", SOURCE_BRIDGE, msg.encoding),
            log_time_ns,
            encode_video(msg.stamp_ns, msg.data, msg.format),
            msg.stamp_ns,
            msg.seq,
        )
        self.stats.bridge_units += 1
        self._bridge_vehicles.add(vehicle)
        covered = self._covered.setdefault(vehicle, OrderedDict())
        covered[(msg.seq, msg.stamp_ns)] = None
        while len(covered) > COVERED_MEMORY:
            covered.popitem(last=False)
        return True

    def on_image(
        self, vehicle: str, key_expr: str, msg: CameraImage, payload: bytes, log_time_ns: int
    ) -> bool:
        """True when the frame needs no raw copy (a written unit decodes to it, or it is
        queued for encoding)."""
        covered = self._covered.get(vehicle)
        if covered is not None and (msg.seq, msg.stamp_ns) in covered:
            del covered[(msg.seq, msg.stamp_ns)]
            self.stats.frames_covered += 1
            return True
        if self._thread is None or vehicle in self._bridge_vehicles or msg.seq >= _U32:
            return False
        self._queue.put((vehicle, key_expr, msg, payload, log_time_ns))  # waits when full
        return True

    def close(self) -> None:
        """Encode what is queued, then stop the encoder thread."""
        if self._thread is not None:
            self._queue.put(None)
            self._thread.join()
            self._thread = None

    def _encode_loop(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            vehicle, key_expr, msg, payload, log_time_ns = item
            try:
                unit = self._encode(vehicle, msg)
            except Exception as exc:  # a bad frame must not stop the encoder
                log.warning("camera frame %d not H.264-encoded: %s", msg.seq, exc)
                unit = b""
            if not unit:
                self.stats.encode_fallbacks += 1
                self._write_raw(key_expr, payload, log_time_ns)
                continue
            self._add(
                key_expr,
                channel_metadata("camera/image", SOURCE_RECORDER, msg.encoding),
                log_time_ns,
                encode_video(msg.stamp_ns, unit),
                msg.stamp_ns,
                msg.seq,
            )
            self.stats.frames_encoded += 1

    def _encode(self, vehicle: str, msg: CameraImage) -> bytes:
        from helipad.h264 import H264Encoder

        shape = (msg.width_px, msg.height_px, msg.encoding)
        current = self._encoders.get(vehicle)
        if current is None or current[0] != shape:  # a new size starts a new stream (IDR)
            rate = {} if self._bitrate is None else {"max_bitrate_bps": self._bitrate}
            encoder = H264Encoder(msg.width_px, msg.height_px, **rate)
            self._encoders[vehicle] = current = (shape, encoder)
        image: np.ndarray = msg.to_array()
        return bytes(current[1].encode(image))
