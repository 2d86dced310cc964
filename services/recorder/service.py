"""The recorder service: every key of the vehicle, undecoded, into one MCAP file.

Its one input is the service table's :data:`schemas.io.ALL_KEYS`: a raw subscription
to ``helipad/<vehicle>/**`` (``helipad/**`` with ``all_vehicles``) that never drops
and stamps each sample with its receive time, the MCAP log time. With ``camera_video``
it is one subscription per recorded key of the key table instead, in one queue, without
the raw frames (see below). ``on_sample`` hands
the exact bytes to :class:`services.mcaptools.writer.RunWriter`; ``tick`` flushes the
open chunk when the bus is quiet, so a SIGKILL loses at most about a chunk, and logs
the writer's counts. On stop the runner hands over what is still queued, then
``close`` finishes the file.

The camera: the bebop backend's H.264 units (``camera/video``) are kept as one
``foxglove.CompressedVideo`` channel in place of the raw frames they decode to; with
``record_video=h264`` the writer encodes the simulator's raw frames too
(``services.mcaptools.video``). Told that the bridge sends its video
(``camera_video``), the recorder does not subscribe to the raw frames at all: they would
cross the router at 30 fps (12 MB/s grey) only to be dropped, and keys outside the table
are then not recorded.

The landing loop comes first: the recorder runs ``nice`` (and, with ``sched_idle``,
at ``SCHED_IDLE``, which yields the CPU at once but can starve its Zenoh threads until
the router drops what it cannot hand over; off by default). Short of CPU, the recorder
only lags (its input queue never drops, memory grows) until the CPU frees, at the latest
when the run stops.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass

from schemas import CameraImage, keys
from schemas.io import service_io
from services.common.node import Node, RawSample
from services.common.runner import ServiceStartError, serve
from services.common.settings import ServiceSettings
from services.mcaptools.writer import RunWriter, WriterParams

SERVICE = "recorder"

log = logging.getLogger("services.recorder")

#: How often the open chunk is checked for flushing when no sample arrives, seconds.
FLUSH_POLL_S = 0.1
#: Messages waiting beyond which the status line is a warning (about 6 s of a landing).
BACKLOG_WARNING = 1000
#: Messages waiting beyond which an idle-policy recorder takes normal CPU time (its nice
#: value kept) until the backlog is back under ``BACKLOG_WARNING // 10``: on a machine
#: the loop saturates, an idle recorder would otherwise never catch up and its memory
#: would grow until the flight ends (about 18 s of a landing).
BACKLOG_LEAVE_IDLE = 3000


@dataclass(frozen=True)
class RecorderSettings(ServiceSettings):
    """Recorder settings (defaults < settings file < HELIPAD_* env < flags).

    Attributes
    ----------
    output : str
        The MCAP file to write (``-o``; required to record).
    all_vehicles : bool
        Record ``helipad/**`` (every vehicle) instead of ``helipad/<vehicle>/**``.
    compression : str
        Chunk compression: zstd, lz4 or none.
    chunk_duration_s : float
        Log time one chunk spans before it is flushed (what a SIGKILL can lose).
    jpeg_quality : int
        Quality of the Foxglove camera channel.
    view : bool
        Write the Foxglove viewing channels.
    record_video : str
        Raw frames the bridge's video does not carry: ``raw`` (written as they are: an
        exact sim replay) or ``h264`` (encoded by the recorder at the Bebop's bit rate;
        lossy).
    nice : int
        Added to the recorder process's nice value at start (0: unchanged).
    sched_idle : bool
        Run every thread of the recorder at the ``SCHED_IDLE`` policy (Linux; one way:
        an unprivileged process cannot return to the normal policy). Off by default: its
        Zenoh threads starve on a loaded machine, and the router then drops samples it
        cannot hand over (a frame and ibvs inputs went missing from recordings so).
    camera_video : bool
        The bridge sends every frame as an H.264 unit on ``camera/video`` (the bebop
        backend, frames not rectified): subscribe to each recorded key of the table but
        the raw frames the units replace, not to the vehicle's wildcard.
    """

    output: str = ""
    all_vehicles: bool = False
    compression: str = "zstd"
    chunk_duration_s: float = 1.0
    jpeg_quality: int = 80
    view: bool = True
    record_video: str = "raw"
    nice: int = 10
    sched_idle: bool = False
    camera_video: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        self.writer_params()  # validates compression, chunk duration, quality, video
        if not 0 <= self.nice <= 19:
            raise ValueError(f"nice: must be in [0, 19], got {self.nice}")
        if self.output:
            out_dir = os.path.dirname(os.path.abspath(self.output))
            if not os.path.isdir(out_dir):
                raise ValueError(f"output: directory {out_dir!r} does not exist")

    def writer_params(self) -> WriterParams:
        return WriterParams(
            compression=self.compression,
            chunk_duration_s=self.chunk_duration_s,
            jpeg_quality=self.jpeg_quality,
            view=self.view,
            record_video=self.record_video,
        )

    def key_pattern(self) -> str | tuple[str, ...]:
        """What the recorder subscribes to: the wildcard, or (``camera_video``) every
        recorded key of the table but the raw frames, one key expression each."""
        vehicle = "*" if self.all_vehicles else self.vehicle
        if not self.camera_video:
            return f"{keys.ROOT}/**" if self.all_vehicles else keys.vehicle_wildcard(vehicle)
        return tuple(
            f"{keys.ROOT}/{vehicle}/{spec.name}"
            for spec in keys.KEYS
            if spec.recorded and spec.msg_type is not CameraImage
        )


class RecorderService:
    """Writes every sample it is handed, exactly as received, at its receive time.

    Raises
    ------
    ServiceStartError
        When no output file is named.
    """

    IO = service_io(SERVICE)

    def __init__(self, node: Node, settings: RecorderSettings) -> None:
        if not settings.output:
            raise ServiceStartError("--output: required (the MCAP file to write)")
        self.node, self.settings = node, settings
        #: The raw subscription's key expression (read by the runner).
        self.key_pattern = settings.key_pattern()
        self.written = 0
        self.writer = RunWriter(
            settings.output,
            settings.writer_params(),
            metadata={
                "key_pattern": _text(self.key_pattern),
                "vehicle": settings.vehicle,
                "started_unix_ns": str(node.time_ns()),
                "record_video": settings.record_video,
            },
        )
        self._status_period_ns = int(settings.status_period_s * 1e9)
        self._next_status_ns = node.time_ns() + self._status_period_ns
        #: Whether this process was put at the idle policy (``run_niced``): only then
        #: does a backlog take it out, and back in once drained.
        self.runs_idle = False
        #: True while a backlog has the recorder out of the idle policy.
        self.catching_up = False
        log.info("recording %s to %s", _text(self.key_pattern), settings.output)

    def on_sample(self, sample: RawSample) -> None:
        self.writer.write(sample.key_expr, sample.payload, sample.received_ns)
        self.written += 1

    def tick(self, now_s: float) -> float:
        """Flush the open chunk once it is due; log the counts every status period."""
        now_ns = self.node.time_ns()
        self.writer.flush_if_due(now_ns)
        if self.runs_idle:
            self._guard_backlog(self.node.pending())
        if self._status_period_ns > 0 and now_ns >= self._next_status_ns:
            self._log_status()
            self._next_status_ns = now_ns + self._status_period_ns
        return FLUSH_POLL_S

    def _guard_backlog(self, waiting: int) -> None:
        """Leave the idle policy while a backlog grows past ``BACKLOG_LEAVE_IDLE``, back to
        it once drained: the loop keeps priority, and the recording is never lost to
        memory."""
        if not self.catching_up and waiting > BACKLOG_LEAVE_IDLE:
            self.catching_up = True
            done = normal_process()
            log.warning(
                "%d messages waiting: the recorder %s normal CPU time to catch up",
                waiting,
                "takes" if done else "could not take (not allowed here)",
            )
        elif self.catching_up and waiting < BACKLOG_WARNING // 10:
            self.catching_up = False
            idle_process()
            log.info("backlog drained (%d waiting): the recorder runs idle again", waiting)

    def _log_status(self) -> None:
        s = self.writer.stats
        waiting = self.node.pending()
        # A growing backlog: the CPU (the recorder runs idle), the disk or the compression
        # cannot keep up; nothing is dropped, memory grows instead.
        log.log(
            logging.WARNING if waiting > BACKLOG_WARNING else logging.INFO,
            "recorded %d messages (%.1f MB) on %d channels, %d waiting; decode errors %d, "
            "unknown keys %d, view frames dropped %d",
            sum(s.raw_messages.values()),
            s.raw_bytes / 1e6,
            len(s.raw_messages),
            waiting,
            s.decode_errors,
            s.unknown_key_messages,
            s.view_dropped,
        )

    def close(self) -> None:
        """Finish the file (summary, index, footer)."""
        stats = self.writer.close()
        if self.settings.camera_video and not stats.video_messages:
            log.warning(
                "no camera/video heard: this recording has no camera (camera_video is for "
                "a bridge that sends its frames' H.264 units)"
            )
        log.info(
            "finished %s: %d messages, %d decode errors, %d unknown-key messages, "
            "%d view frames dropped; camera: %d video messages, %d frames kept as video, "
            "%d written raw by the encoder's fallback",
            self.settings.output,
            sum(stats.raw_messages.values()),
            stats.decode_errors,
            stats.unknown_key_messages,
            stats.view_dropped,
            stats.video_messages,
            stats.frames_as_video,
            stats.video_fallbacks,
        )


def _text(key_pattern: str | tuple[str, ...]) -> str:
    return key_pattern if isinstance(key_pattern, str) else ",".join(key_pattern)


def run(node: Node, settings: RecorderSettings) -> None:
    """The recorder's logic: the service class under the shared runner."""
    serve(node, RecorderService(node, settings), RecorderService.IO)


def run_niced(node: Node, settings: RecorderSettings) -> None:
    """The recorder process's logic (``python -m services.recorder``): its priority
    lowered, then the service under the shared runner."""
    if settings.nice:
        renice_process(settings.nice)
    idle = settings.sched_idle and idle_process()
    service = RecorderService(node, settings)
    service.runs_idle = idle
    serve(node, service, RecorderService.IO)


def renice_process(increment: int) -> None:
    """Lower the priority of every thread of this process by ``increment``.

    Linux applies a nice value per thread, and the Zenoh session's threads exist
    already, so each one is reniced (threads started later inherit it). A refusal is
    logged, not fatal: the recording is the same, only its priority is not.
    """
    for tid in _threads():
        try:
            value = os.getpriority(os.PRIO_PROCESS, tid)
            os.setpriority(os.PRIO_PROCESS, tid, min(19, value + increment))
        except OSError as exc:  # a thread that ended meanwhile, or not allowed
            log.debug("renice of thread %d: %s", tid, exc)


def idle_process() -> bool:
    """Put every thread of this process at the ``SCHED_IDLE`` policy (threads started
    later inherit it): it runs only on CPU time no other policy's thread wants, and is
    preempted by them at once. Where there is no such policy, or it is refused, the
    recorder keeps its nice value (logged, not fatal). True if every thread is idle."""
    if not hasattr(os, "SCHED_IDLE"):
        log.info("no SCHED_IDLE on this system: the recorder keeps its nice value only")
        return False
    return _set_policy("SCHED_IDLE")


def normal_process() -> bool:
    """Every thread of this process back to the normal policy (its nice value kept);
    False where that is refused (an unprivileged process may not leave ``SCHED_IDLE``)
    or there is no such policy."""
    return _set_policy("SCHED_OTHER")


def _set_policy(name: str) -> bool:
    """Every thread of this process at the scheduling policy ``os.<name>``; False if one
    was refused (a thread that ended meanwhile does not count)."""
    policy = getattr(os, name, None)
    if policy is None:
        return False
    done = True
    for tid in _threads():
        try:
            os.sched_setscheduler(tid, policy, os.sched_param(0))
        except ProcessLookupError:
            continue
        except OSError as exc:  # not allowed
            log.debug("%s for thread %d: %s", name, tid, exc)
            done = False
    return done


def _threads() -> list[int]:
    """This process's thread ids (``[0]``, the calling thread, without ``/proc``)."""
    task_dir = "/proc/self/task"
    return [int(t) for t in os.listdir(task_dir)] if os.path.isdir(task_dir) else [0]
