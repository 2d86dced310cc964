"""``python -m services.recorder -o run.mcap``: record a run to MCAP.

Reads: parse settings -> open the writer and the session (the shared
``ZenohNode``: liveliness token, signals, guaranteed close) -> subscribe the
wildcard raw with a callback that only enqueues (the node's typed, bounded
subscriptions may drop; the recorder must not, and needs the receive time)
-> declare the liveliness token ``helipad/<vehicle>/alive/recorder`` -> loop
(take with timeout, write, flush due chunks, log counts) -> on
SIGINT/SIGTERM undeclare, drain, close the session, finish the file.
"""

from __future__ import annotations

import logging
import os
import queue
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import zenoh

from schemas import keys
from services.common.runner import (
    EXIT_FAILED,
    EXIT_OK,
    EXIT_USAGE,
    ZenohNode,
    build_service_parser,
    setup_logging,
    stop_on_signals,
)
from services.common.settings import ServiceSettings, settings_from_args
from services.common.zenoh_config import config_from_args
from services.mcaptools.writer import RunWriter, WriterParams

log = logging.getLogger("services.recorder")

SERVICE = "recorder"

#: One received sample: key expression, payload bytes, receive time (ns).
Sample = tuple[str, bytes, int]


@dataclass(frozen=True)
class RecorderSettings(ServiceSettings):
    """Recorder settings (defaults < settings file < HELIPAD_* env < flags).

    Attributes
    ----------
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
    """

    all_vehicles: bool = False
    compression: str = "zstd"
    chunk_duration_s: float = 1.0
    jpeg_quality: int = 80
    view: bool = True

    def writer_params(self) -> WriterParams:
        return WriterParams(
            compression=self.compression,
            chunk_duration_s=self.chunk_duration_s,
            jpeg_quality=self.jpeg_quality,
            view=self.view,
        )

    def key_pattern(self) -> str:
        return f"{keys.ROOT}/**" if self.all_vehicles else keys.vehicle_wildcard(self.vehicle)


def record_loop(
    inbox: queue.SimpleQueue[Sample],
    writer: RunWriter,
    running: Callable[[], bool],
    *,
    clock_ns: Callable[[], int] = time.time_ns,
    status_period_s: float = 5.0,
    poll_s: float = 0.1,
) -> int:
    """Write samples from ``inbox`` while ``running()``, then drain what is left.

    Returns the number of samples written. Between samples the open chunk is
    flushed once it is ``chunk_duration_s`` old, so a quiet bus still reaches
    the disk.
    """
    written = 0
    next_status = clock_ns() + int(status_period_s * 1e9)
    while running():
        try:
            key, payload, log_ns = inbox.get(timeout=poll_s)
        except queue.Empty:
            writer.flush_if_due(clock_ns())
        else:
            writer.write(key, payload, log_ns)
            written += 1
        if status_period_s > 0 and clock_ns() >= next_status:
            _log_status(writer, inbox.qsize())
            next_status = clock_ns() + int(status_period_s * 1e9)
    while True:
        try:
            key, payload, log_ns = inbox.get_nowait()
        except queue.Empty:
            return written
        writer.write(key, payload, log_ns)
        written += 1


def _log_status(writer: RunWriter, backlog: int) -> None:
    s = writer.stats
    # A growing backlog means the disk or compression cannot keep up (nothing is dropped).
    log.info(
        "recorded %d messages (%.1f MB) on %d channels, %d waiting; decode errors %d, "
        "unknown keys %d, view frames dropped %d",
        sum(s.raw_messages.values()), s.raw_bytes / 1e6, len(s.raw_messages), backlog,
        s.decode_errors, s.unknown_key_messages, s.view_dropped,
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_service_parser(
        SERVICE, RecorderSettings, description="Record helipad/** to an MCAP file."
    )
    parser.add_argument("-o", "--output", required=True, metavar="PATH", help="MCAP file to write")
    args = parser.parse_args(argv)
    try:
        settings = settings_from_args(RecorderSettings, args, service=SERVICE)
        params = settings.writer_params()
        config = config_from_args(args)
        setup_logging(settings.log_level)
        out_dir = os.path.dirname(os.path.abspath(args.output))
        if not os.path.isdir(out_dir):
            raise ValueError(f"--output: directory {out_dir!r} does not exist")
    except ValueError as exc:
        parser.print_usage(sys.stderr)
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE

    inbox: queue.SimpleQueue[Sample] = queue.SimpleQueue()
    pattern = settings.key_pattern()
    writer = RunWriter(args.output, params, metadata={
        "key_pattern": pattern, "vehicle": settings.vehicle, "started_unix_ns": str(time.time_ns()),
    })
    status = EXIT_OK
    try:
        with (
            stop_on_signals() as signals,
            ZenohNode.open(SERVICE, settings.vehicle, config) as node,
        ):
            signals.attach(node)
            subscriber = node.session.declare_subscriber(pattern, _enqueue_to(inbox))
            # The runner declares the liveliness token at the logic's first receive, wait
            # or sleep; this loop does none of those (it takes from its own queue), so the
            # token is declared here, once the subscriber is: whoever sees it knows what it
            # publishes from now on is recorded.
            node.announce()
            log.info("recording %s to %s", pattern, args.output)
            try:
                record_loop(inbox, writer, node.ok, status_period_s=settings.status_period_s)
            except KeyboardInterrupt:  # a second signal: stop waiting, still finish the file
                log.warning("second signal: finishing the file now")
            finally:
                subscriber.undeclare()
        # Samples that arrived between the loop's last drain and the undeclare.
        record_loop(inbox, writer, lambda: False)
    except zenoh.ZError as exc:
        log.error("recorder: Zenoh session failed: %s", exc)
        status = EXIT_FAILED
    finally:
        stats = writer.close()
    log.info(
        "finished %s: %d messages, %d decode errors, %d unknown-key messages, "
        "%d view frames dropped",
        args.output, sum(stats.raw_messages.values()), stats.decode_errors,
        stats.unknown_key_messages, stats.view_dropped,
    )
    return status


def _enqueue_to(inbox: queue.SimpleQueue[Sample]) -> Callable[[zenoh.Sample], None]:
    put_kind = zenoh.SampleKind.PUT

    def enqueue(sample: zenoh.Sample) -> None:
        # On a Zenoh thread: copy the bytes, stamp the receive time, enqueue, return.
        if sample.kind == put_kind:  # a DELETE carries no message
            inbox.put((str(sample.key_expr), sample.payload.to_bytes(), time.time_ns()))

    return enqueue


if __name__ == "__main__":
    raise SystemExit(main())
