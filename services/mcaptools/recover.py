"""Reading MCAP files that may be unfinished, and rebuilding them.

A recorder killed with SIGKILL leaves a file with a header and whole chunks
but no summary, index or footer, and usually half a chunk at the end. The
official seeking reader needs the footer, so everything here reads the file
front to back with ``mcap``'s ``StreamReader`` (chunks emitted whole), keeps
every chunk that decompresses and passes its CRC, and stops quietly at the
first record that cannot be read. ``recover`` writes what was kept to a new,
valid file; ``inspect`` and ``report`` read through the same ``scan``.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import IO

from mcap.exceptions import EndOfFile
from mcap.records import Attachment, Channel, Chunk, Footer, Message, Metadata, Schema, Statistics
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

#: The 8 bytes every MCAP file starts (and, when finished, ends) with.
MCAP_MAGIC = b"\x89MCAP0\r\n"

#: Largest record scan will load; a corrupt length field must not exhaust memory.
RECORD_SIZE_LIMIT_BYTES = 1 << 30


class NotMcapError(ValueError):
    """The file is missing, empty or not MCAP at all."""


@dataclass
class ScanState:
    """What a scan found, filled in while it runs.

    ``complete`` is True only when the footer was reached. ``problem`` says
    why reading stopped early (None for a complete file).
    """

    path: str
    size_bytes: int = 0
    complete: bool = False
    problem: str | None = None
    chunks_read: int = 0
    chunks_bad: int = 0
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: list[Metadata] = field(default_factory=list)
    statistics: Statistics | None = None


Record = Schema | Channel | Message | Metadata | Attachment


def open_mcap(path: str | os.PathLike[str]) -> tuple[IO[bytes], int]:
    """Open ``path`` for reading after checking it is an MCAP file.

    Returns the stream (positioned after the magic) and the file size.
    Raises ``NotMcapError`` with a plain reason otherwise.
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        raise NotMcapError(f"{path}: no such file")
    if os.path.isdir(path):
        raise NotMcapError(f"{path}: is a directory, not an MCAP file")
    size = os.path.getsize(path)
    if size == 0:
        raise NotMcapError(f"{path}: empty file (0 bytes), not an MCAP recording")
    stream = open(path, "rb")  # noqa: SIM115 - returned to the caller
    head = stream.read(len(MCAP_MAGIC))
    if head != MCAP_MAGIC:
        stream.close()
        raise NotMcapError(f"{path}: not an MCAP file (bad magic {head[:8]!r})")
    return stream, size


def scan(path: str | os.PathLike[str], state: ScanState | None = None) -> Iterator[Record]:
    """Yield schemas, channels, messages, metadata and attachments in file order.

    Tolerates a truncated or corrupt tail: reading stops at the first
    unreadable record and ``state.problem`` says where. Chunks that fail to
    decompress or fail their CRC are skipped and counted in
    ``state.chunks_bad``. Raises ``NotMcapError`` when the file is not MCAP.
    """
    if state is None:
        state = ScanState(os.fspath(path))
    stream, state.size_bytes = open_mcap(path)
    with stream:
        reader = StreamReader(
            stream,
            skip_magic=True,
            emit_chunks=True,
            record_size_limit=RECORD_SIZE_LIMIT_BYTES,
        )
        records = reader.records
        while True:
            offset = stream.tell()
            try:
                record = next(records)
            except StopIteration:
                break
            except Exception as exc:  # any unreadable byte ends the scan, never the caller
                state.problem = _describe_stop(exc, offset, state.size_bytes)
                return
            if isinstance(record, Chunk):
                yield from _chunk_records(record, state)
            elif isinstance(record, Schema | Channel | Message):
                yield from _remember(record, state)
            elif isinstance(record, Metadata):
                state.metadata.append(record)
                yield record
            elif isinstance(record, Attachment):
                yield record
            elif isinstance(record, Statistics):
                state.statistics = record
            elif isinstance(record, Footer):
                state.complete = True
    if not state.complete and state.problem is None:
        state.problem = "file ends without a footer (recording was not finished)"


def _chunk_records(chunk: Chunk, state: ScanState) -> Iterator[Record]:
    try:
        inner = breakup_chunk(chunk, validate_crc=True)
    except Exception:  # a torn or corrupt chunk: drop it whole, keep going
        state.chunks_bad += 1
        return
    state.chunks_read += 1
    for record in inner:
        if isinstance(record, Schema | Channel | Message):
            yield from _remember(record, state)


def _remember(record: Schema | Channel | Message, state: ScanState) -> Iterator[Record]:
    # The summary repeats schemas and channels; yield each id once.
    if isinstance(record, Schema):
        if record.id in state.schemas:
            return
        state.schemas[record.id] = record
    elif isinstance(record, Channel):
        if record.id in state.channels:
            return
        state.channels[record.id] = record
    yield record


def _describe_stop(exc: Exception, offset: int, size: int) -> str:
    if offset >= size:
        return f"file ends without a footer after {size} bytes (recording was not finished)"
    if isinstance(exc, EndOfFile | struct.error):
        return (
            f"file is cut off inside the record starting at byte {offset} of {size}; "
            f"the last {size - offset} bytes are an unfinished record"
        )
    return (
        f"unreadable record at byte {offset} of {size} ({type(exc).__name__}: {exc}); "
        f"the last {size - offset} bytes are corrupt"
    )


@dataclass(frozen=True)
class RecoverResult:
    """What ``recover`` kept.

    Attributes
    ----------
    messages : int
        Messages written to the new file.
    chunks_kept, chunks_dropped : int
        Whole chunks read, and chunks that failed (torn tail or bad CRC).
    input_complete : bool
        The input already had its footer (nothing was lost).
    problem : str or None
        Why reading the input stopped early.
    last_log_time_ns : int or None
        Log time of the latest message kept.
    """

    messages: int
    chunks_kept: int
    chunks_dropped: int
    input_complete: bool
    problem: str | None
    last_log_time_ns: int | None


def recover(
    in_path: str | os.PathLike[str],
    out_path: str | os.PathLike[str],
    *,
    compression: str = "zstd",
) -> RecoverResult:
    """Copy every readable record of ``in_path`` into a new, finished MCAP file.

    Schemas and channels keep their names, encodings and metadata (ids are
    renumbered in order of appearance); messages keep their bytes, log and
    publish times and sequence numbers. Raises ``NotMcapError`` when the input
    is not MCAP, ``ValueError`` when ``out_path`` is the input.
    """
    if os.path.abspath(in_path) == os.path.abspath(out_path):
        raise ValueError("out_path must differ from in_path")
    comp = {
        "zstd": CompressionType.ZSTD,
        "lz4": CompressionType.LZ4,
        "none": CompressionType.NONE,
    }.get(compression)
    if comp is None:
        raise ValueError(f"compression must be zstd, lz4 or none, got {compression!r}")
    state = ScanState(os.fspath(in_path))
    records = scan(in_path, state)
    first = next(records, None)  # opens and checks the input before creating the output
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    messages = 0
    last_log: int | None = None
    with open(out_path, "wb") as out:
        writer = Writer(out, chunk_size=8 * 1024 * 1024, compression=comp)
        writer.start(profile="", library="helipad-mcap-recover")
        pending = [first] if first is not None else []
        for record in _chain(pending, records):
            if isinstance(record, Schema):
                schema_ids[record.id] = writer.register_schema(
                    record.name, record.encoding, record.data
                )
            elif isinstance(record, Channel):
                channel_ids[record.id] = writer.register_channel(
                    record.topic,
                    record.message_encoding,
                    schema_ids.get(record.schema_id, 0),
                    dict(record.metadata),
                )
            elif isinstance(record, Message):
                channel_id = channel_ids.get(record.channel_id)
                if channel_id is None:  # its channel record was in a lost chunk
                    continue
                writer.add_message(
                    channel_id, record.log_time, record.data, record.publish_time, record.sequence
                )
                messages += 1
                last_log = record.log_time if last_log is None else max(last_log, record.log_time)
            elif isinstance(record, Metadata):
                writer.add_metadata(record.name, dict(record.metadata))
            elif isinstance(record, Attachment):
                writer.add_attachment(
                    record.create_time, record.log_time, record.name, record.media_type, record.data
                )
        writer.add_metadata(
            "helipad.recovered",
            {
                "source": os.path.basename(os.fspath(in_path)),
                "input_complete": str(state.complete).lower(),
                "problem": state.problem or "",
                "chunks_dropped": str(state.chunks_bad),
            },
        )
        writer.finish()
    return RecoverResult(
        messages, state.chunks_read, state.chunks_bad, state.complete, state.problem, last_log
    )


def _chain(first: list[Record], rest: Iterator[Record]) -> Iterator[Record]:
    yield from first
    yield from rest
