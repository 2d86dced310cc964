"""The run writer: Zenoh samples in, one chunked, compressed MCAP file out.

``RunWriter.write(key_expr, payload, log_time_ns)`` is the whole interface; it
knows nothing of Zenoh, so it is tested on synthetic message sequences.

Raw channels (one per key expression, encoding ``msgpack``, exact payload
bytes) never drop: every payload handed to ``write`` is written, including
payloads on keys the table does not know (schema-less channel) and payloads
that fail to decode (written raw, counted). Viewing channels (Foxglove protobuf,
see ``views.py``; left out, with a warning, without foxglove-sdk) are derived;
the costly one, JPEG-encoding raw camera frames, runs on a worker thread behind
a bounded queue and is counted and skipped when the queue is full, so it can
never slow the raw path.

The camera can be kept as H.264 instead of raw frames (``video.py``): the bridge's
``camera/video`` units always go to one ``foxglove.CompressedVideo`` channel, and the
raw frames they decode to are then not written; with ``record_video="h264"`` the
writer encodes the other raw frames itself. A frame kept as video gets no JPEG view
(the video channel is the camera's view).

Chunks are closed after ``chunk_duration_s`` of log time (and flushed to the
file), so a recorder killed with SIGKILL loses at most the chunk in progress;
``recover.py`` rebuilds a valid file from the rest.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import queue
import threading
from collections import Counter
from dataclasses import dataclass, field
from typing import IO, Any

from mcap.writer import CompressionType, Writer

import schemas
from schemas import DecodeError
from schemas import keys as schema_keys
from services.mcaptools import foxglove, video, views

log = logging.getLogger(__name__)

# Re-exported: the recorder's viewing channels are the views of ``views.py``.
VIEW_PREFIX, CAMERA_KEY = views.VIEW_PREFIX, views.CAMERA_KEY

_COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}
#: zstd level of the chunks. mcap's own is zstandard's default, 3, which on raw camera
#: frames (the recorder's largest cost) takes several times the CPU of level 1 for a file
#: a few percent smaller (docs/recording.md).
ZSTD_LEVEL = 1


class _ZstdAtLevel:
    """Stands for the ``zstandard`` module in ``mcap.writer``, which calls only its
    ``compress(data)`` (the writer takes no level), compressing at ``ZSTD_LEVEL``."""

    @staticmethod
    def compress(data: bytes) -> bytes:
        import zstandard

        return bytes(zstandard.compress(data, ZSTD_LEVEL))


def _use_zstd_level() -> None:
    """Have mcap's writer compress zstd chunks at :data:`ZSTD_LEVEL` (readers are
    unchanged: any level decompresses alike). Idempotent."""
    import mcap.writer

    if getattr(mcap.writer, "zstandard", None) is not None:  # None: zstd not installed
        mcap.writer.zstandard = _ZstdAtLevel  # type: ignore[assignment]


@dataclass(frozen=True)
class WriterParams:
    """How a run file is written.

    Attributes
    ----------
    compression : str
        Chunk compression: ``"zstd"`` (default), ``"lz4"`` or ``"none"``.
    chunk_duration_s : float
        A chunk is closed and flushed once it spans this much log time (1 s:
        at most about a second is lost to a SIGKILL).
    chunk_size_bytes : int
        Upper bound on a chunk's uncompressed size (64 MiB, about two seconds
        of 856x480 bgr8 frames at 30 fps), so duration usually decides.
    view : bool
        Write the Foxglove viewing channels.
    jpeg_quality : int
        JPEG quality of the camera viewing channel.
    view_queue_size : int
        Raw frames waiting for JPEG encoding; beyond it, viewing frames are
        dropped (counted), raw frames never.
    honour_recorded_flag : bool
        Skip keys whose ``KeySpec.recorded`` is false (counted).
    record_video : str
        ``"raw"``: raw frames not carried by the bridge's video are written raw (exact
        sim replay); ``"h264"``: the writer encodes them (``video.py``).
    video_bitrate_bps : int or None
        Bit rate cap of the writer's own encoding (None: the Bebop 2's).
    """

    compression: str = "zstd"
    chunk_duration_s: float = 1.0
    chunk_size_bytes: int = 64 * 1024 * 1024
    view: bool = True
    jpeg_quality: int = 80
    view_queue_size: int = 8
    honour_recorded_flag: bool = True
    record_video: str = "raw"
    video_bitrate_bps: int | None = None

    def __post_init__(self) -> None:
        if self.compression not in _COMPRESSION:
            raise ValueError(
                f"compression must be one of {sorted(_COMPRESSION)}, got {self.compression!r}"
            )
        if not self.chunk_duration_s > 0:
            raise ValueError(f"chunk_duration_s must be > 0, got {self.chunk_duration_s}")
        if self.chunk_size_bytes <= 0:
            raise ValueError(f"chunk_size_bytes must be > 0, got {self.chunk_size_bytes}")
        if not 1 <= self.jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality must be in [1, 100], got {self.jpeg_quality}")
        if self.view_queue_size < 1:
            raise ValueError(f"view_queue_size must be >= 1, got {self.view_queue_size}")
        if self.record_video not in video.RECORD_VIDEO_MODES:
            raise ValueError(
                f"record_video must be one of {video.RECORD_VIDEO_MODES}, got {self.record_video!r}"
            )
        if self.video_bitrate_bps is not None and self.video_bitrate_bps <= 0:
            raise ValueError(f"video_bitrate_bps must be > 0, got {self.video_bitrate_bps}")


@dataclass
class WriterStats:
    """Counters of one run file (also stored in its ``helipad.recorder`` metadata)."""

    raw_messages: Counter[str] = field(default_factory=Counter)
    raw_bytes: int = 0
    unknown_key_messages: int = 0
    decode_errors: int = 0
    not_recorded: int = 0
    view_messages: int = 0
    view_dropped: int = 0
    view_errors: int = 0
    chunks_flushed: int = 0
    video_messages: int = 0
    frames_as_video: int = 0
    video_fallbacks: int = 0

    def as_metadata(self) -> dict[str, str]:
        return {
            "raw_messages": str(sum(self.raw_messages.values())),
            "raw_bytes": str(self.raw_bytes),
            "unknown_key_messages": str(self.unknown_key_messages),
            "decode_errors": str(self.decode_errors),
            "not_recorded": str(self.not_recorded),
            "view_messages": str(self.view_messages),
            "view_dropped": str(self.view_dropped),
            "view_errors": str(self.view_errors),
            "video_messages": str(self.video_messages),
            "frames_as_video": str(self.frames_as_video),
            "video_fallbacks": str(self.video_fallbacks),
            "per_topic": json.dumps(dict(self.raw_messages), sort_keys=True),
        }


@dataclass(frozen=True)
class _Classified:
    """What the key table says about a key expression (spec None: unknown key)."""

    vehicle: str | None
    spec: Any


class RunWriter:
    """Writes one run to MCAP. Thread-safe; use as a context manager or ``close()``.

    Parameters
    ----------
    output : str, os.PathLike or binary stream
        The file to create, or an open seekable binary stream (left open).
    params : WriterParams
    metadata : dict of str to str, optional
        Stored as the ``helipad.run`` metadata record at the start.
    """

    def __init__(
        self,
        output: str | os.PathLike[str] | IO[bytes],
        params: WriterParams = WriterParams(),
        *,
        metadata: dict[str, str] | None = None,
    ) -> None:
        if isinstance(output, str | os.PathLike):
            self._stream: IO[bytes] = open(output, "wb")  # noqa: SIM115 - closed in close()
            self._owns_stream = True
        elif hasattr(output, "write"):
            self._stream = output
            self._owns_stream = False
        else:
            raise ValueError(
                f"output must be a path or a binary stream, got {type(output).__name__}"
            )
        if params.view and foxglove.SDK_ERROR:
            log.warning("recording raw channels only: %s", foxglove.SDK_ERROR)
            params = dataclasses.replace(params, view=False)
        self.params = params
        self.stats = WriterStats()
        if params.compression == "zstd":
            _use_zstd_level()
        self._lock = threading.Lock()
        self._writer = Writer(
            self._stream,
            chunk_size=params.chunk_size_bytes,
            compression=_COMPRESSION[params.compression],
        )
        self._writer.start(profile="", library="helipad-recorder")
        if metadata:
            self._writer.add_metadata("helipad.run", {str(k): str(v) for k, v in metadata.items()})
        self._schema_ids: dict[str, int] = {}
        self._channel_ids: dict[str, int] = {}
        self._sequence: Counter[int] = Counter()
        self._classified: dict[str, _Classified] = {}
        self._chunk_start_ns: int | None = None
        self._closed = False
        self._jpeg_queue: queue.Queue[tuple[str, Any, int] | None] = queue.Queue(
            maxsize=params.view_queue_size
        )
        self._jpeg_thread: threading.Thread | None = None
        self._camera = video.CameraRecorder(
            params.record_video,
            self._add_video,
            self._write_fallback,
            max_bitrate_bps=params.video_bitrate_bps,
        )
        if params.view:
            self._jpeg_thread = threading.Thread(
                target=self._jpeg_worker, name="mcap-jpeg", daemon=True
            )
            self._jpeg_thread.start()

    # -- public ---------------------------------------------------------------

    def write(
        self,
        key_expr: str,
        payload: bytes,
        log_time_ns: int,
        publish_time_ns: int | None = None,
    ) -> None:
        """Record one payload on ``key_expr``'s channel.

        Parameters
        ----------
        key_expr : str
            The Zenoh key expression the payload arrived on (the channel topic).
        payload : bytes
            The exact bytes received; written unchanged whatever they contain.
        log_time_ns : int
            Receive time.
        publish_time_ns : int, optional
            Defaults to the message's ``stamp_ns`` when it decodes, else the
            log time.
        """
        if self._closed:
            raise ValueError("write() on a closed RunWriter")
        if not isinstance(key_expr, str) or not key_expr:
            raise ValueError(f"key_expr must be a non-empty str, got {key_expr!r}")
        if not isinstance(payload, bytes | bytearray | memoryview):
            raise ValueError(f"payload must be bytes, got {type(payload).__name__}")
        if not isinstance(log_time_ns, int) or log_time_ns < 0:
            raise ValueError(f"log_time_ns must be a non-negative int, got {log_time_ns!r}")
        payload = bytes(payload)
        info = self._classify(key_expr)
        if info.spec is not None and self.params.honour_recorded_flag and not info.spec.recorded:
            self.stats.not_recorded += 1
            return
        msg = self._decode(info, payload)
        if msg is not None and self._as_video(info, key_expr, msg, payload, log_time_ns):
            self.flush_if_due(log_time_ns)
            return
        self._write_raw(key_expr, info, msg, payload, log_time_ns, publish_time_ns)
        if msg is not None and self.params.view:
            self._view(info, msg, log_time_ns)
        self.flush_if_due(log_time_ns)

    def flush_if_due(self, now_ns: int) -> bool:
        """Close and flush the open chunk once it spans ``chunk_duration_s``.

        Call it periodically when no messages arrive, so the last messages
        reach the disk too. Returns True when a chunk was flushed.
        """
        with self._lock:
            start = self._chunk_start_ns
            if self._closed or start is None:
                return False
            if now_ns - start < self.params.chunk_duration_s * 1e9:
                return False
            self._writer.flush()
            self._chunk_start_ns = None
            self.stats.chunks_flushed += 1
            return True

    def close(self) -> WriterStats:
        """Finish the file: drain the viewing queue, write summary, index and footer."""
        if self._closed:
            return self.stats
        self._camera.close()  # its fallbacks are raw messages: before the file closes
        if self._jpeg_thread is not None:
            self._jpeg_queue.put(None)
            self._jpeg_thread.join()
        with self._lock:
            self._closed = True
            self._writer.add_metadata("helipad.recorder", self.stats.as_metadata())
            self._writer.finish()
            self._stream.flush()
            if self._owns_stream:
                self._stream.close()
        return self.stats

    def __enter__(self) -> RunWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- raw ------------------------------------------------------------------

    def _write_raw(
        self,
        key_expr: str,
        info: _Classified,
        msg: Any,
        payload: bytes,
        log_time_ns: int,
        publish_time_ns: int | None,
    ) -> None:
        if publish_time_ns is None:
            stamp = getattr(msg, "stamp_ns", None)
            publish_time_ns = stamp if isinstance(stamp, int) and stamp >= 0 else log_time_ns
        with self._lock:
            if self._closed:
                return
            channel_id = self._raw_channel(key_expr, info)
            self._add(channel_id, log_time_ns, payload, publish_time_ns)
            self.stats.raw_messages[key_expr] += 1
            self.stats.raw_bytes += len(payload)

    def _write_fallback(self, key_expr: str, payload: bytes, log_time_ns: int) -> None:
        """A frame the encoder could not take: written raw after all."""
        info = self._classify(key_expr)
        self._write_raw(key_expr, info, self._decode(info, payload), payload, log_time_ns, None)
        self.stats.video_fallbacks += 1

    # -- camera as video --------------------------------------------------------

    def _as_video(
        self, info: _Classified, key_expr: str, msg: Any, payload: bytes, log_time_ns: int
    ) -> bool:
        """True when the camera message is kept as video (then nothing raw is written)."""
        vehicle = info.vehicle or "unknown"
        name = info.spec.name
        if name == "camera/video":
            return self._camera.on_video(vehicle, key_expr, msg, log_time_ns)
        if name == CAMERA_KEY and self._camera.on_image(
            vehicle, key_expr, msg, payload, log_time_ns
        ):
            with self._lock:
                self.stats.frames_as_video += 1
            return True
        return False

    def _add_video(
        self,
        topic: str,
        metadata: dict[str, str],
        log_time_ns: int,
        data: bytes,
        publish_time_ns: int,
        sequence: int,
    ) -> None:
        with self._lock:
            if self._closed:
                return
            # One channel per stream: its source and pixel layout are in its metadata.
            handle = f"{topic}\n{metadata['source']}\n{metadata['image_encoding']}"
            channel_id = self._channel_ids.get(handle)
            if channel_id is None:
                name, encoding, schema = video.video_schema()
                schema_id = self._schema(name, encoding, schema)
                channel_id = self._writer.register_channel(
                    topic, video.VIDEO_ENCODING, schema_id, metadata
                )
                self._channel_ids[handle] = channel_id
            self._add(channel_id, log_time_ns, data, publish_time_ns, sequence)
            self.stats.video_messages += 1

    def _classify(self, key_expr: str) -> _Classified:
        info = self._classified.get(key_expr)
        if info is None:
            info = _Classified(None, None)
            try:
                found = schema_keys.spec_for_key_expr(key_expr)
            except (KeyError, ValueError):
                found = None
            if found is not None:
                info = _Classified(found[0], found[1])
            self._classified[key_expr] = info
        return info

    def _decode(self, info: _Classified, payload: bytes) -> Any:
        if info.spec is None:
            self.stats.unknown_key_messages += 1
            return None
        try:
            return schemas.decode(payload, info.spec.msg_type)
        except DecodeError:
            self.stats.decode_errors += 1
            return None

    def _raw_channel(self, key_expr: str, info: _Classified) -> int:
        channel_id = self._channel_ids.get(key_expr)
        if channel_id is not None:
            return channel_id
        if info.spec is None:
            schema_id = 0
            meta = {"kind": "raw", "known": "false"}
        else:
            msg_type = info.spec.msg_type
            name = getattr(msg_type, "SCHEMA", msg_type.__name__)
            schema_id = self._schema(
                name, "jsonschema", json.dumps(schemas.jsonschema_for(msg_type)).encode()
            )
            meta = {"kind": "raw", "known": "true", "key": info.spec.name}
        channel_id = self._writer.register_channel(key_expr, "msgpack", schema_id, meta)
        self._channel_ids[key_expr] = channel_id
        return channel_id

    def _schema(self, name: str, encoding: str, data: bytes) -> int:
        schema_id = self._schema_ids.get(name)
        if schema_id is None:
            schema_id = self._writer.register_schema(name, encoding, data)
            self._schema_ids[name] = schema_id
        return schema_id

    def _add(
        self,
        channel_id: int,
        log_time_ns: int,
        data: bytes,
        publish_time_ns: int,
        sequence: int | None = None,
    ) -> None:
        # Caller holds the lock. ``sequence``: the publisher's own number (a video's seq).
        self._sequence[channel_id] += 1
        self._writer.add_message(
            channel_id,
            log_time_ns,
            data,
            publish_time_ns,
            sequence=self._sequence[channel_id] if sequence is None else sequence,
        )
        if self._chunk_start_ns is None:
            self._chunk_start_ns = log_time_ns

    # -- viewing --------------------------------------------------------------

    def _view(self, info: _Classified, msg: Any, log_time_ns: int) -> None:
        vehicle = info.vehicle or "unknown"
        name = info.spec.name
        try:
            if name == CAMERA_KEY:
                try:
                    self._jpeg_queue.put_nowait((vehicle, msg, log_time_ns))
                except queue.Full:
                    self.stats.view_dropped += 1
                return
            shown = views.light_views(name, msg, vehicle)
        except (ValueError, TypeError, AttributeError) as exc:
            self.stats.view_errors += 1
            log.debug("no viewing message for %s: %s", name, exc)
            return
        for view in shown:
            self._write_view(vehicle, view, log_time_ns, msg.stamp_ns)

    def _write_view(self, vehicle: str, view: views.View, log_time_ns: int, stamp_ns: int) -> None:
        data = view.encode()
        topic = views.view_topic(vehicle, view.suffix)
        with self._lock:
            if self._closed:
                return
            channel_id = self._channel_ids.get(topic)
            if channel_id is None:
                schema = view.schema()
                schema_id = self._schema(schema.name, schema.encoding, schema.data)
                channel_id = self._writer.register_channel(
                    topic, schema.encoding, schema_id, {"kind": "view"}
                )
                self._channel_ids[topic] = channel_id
            self._add(channel_id, log_time_ns, data, stamp_ns)
            self.stats.view_messages += 1

    def _jpeg_worker(self) -> None:
        while True:
            item = self._jpeg_queue.get()
            if item is None:
                return
            vehicle, msg, log_time_ns = item
            try:
                view = views.camera_view(msg, self.params.jpeg_quality)
                self._write_view(vehicle, view, log_time_ns, msg.stamp_ns)
            except Exception as exc:  # a bad frame must not kill the viewing thread
                self.stats.view_errors += 1
                log.warning("camera frame not JPEG-encoded: %s", exc)
