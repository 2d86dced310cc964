"""A finished MCAP file read one message at a time, and any message read again later.

``services.mcaptools.recover.scan`` decompresses a whole chunk at once (64 MB in the
recorder's files), which a replay cannot afford to keep around for every message it
will deliver. :func:`walk` reads the file front to back instead, each chunk through a
streaming decompressor, holding one message at a time, and says where each one lies
(:class:`Location`: its chunk and its record's offset in the chunk's uncompressed
records). :class:`ChunkCursor` reads a message again from there: it keeps one chunk's
decompressor open and moves forward in it, so reading in file order decompresses each
chunk once, and going back reopens the chunk.

Anything irregular (a record cut off, a chunk whose CRC or size does not match, an
unknown compression, no footer) stops :func:`walk` with :class:`StreamError`; the
caller asks ``scan`` for the wording of what is wrong.
"""

from __future__ import annotations

import io
import os
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from typing import IO, Any

from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile
from mcap.opcode import Opcode
from mcap.records import Channel, Message, Schema

from services.mcaptools.recover import open_mcap

_RECORD = struct.Struct("<BQ")  # opcode, length
_MESSAGE = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_CHUNK = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression length
#: Bytes of a message record before its data.
MESSAGE_HEAD = _RECORD.size + _MESSAGE.size
#: Largest read handed to a decompressor at once (its output, when skipping).
_BLOCK = 1 << 20


class StreamError(ValueError):
    """The file is not what a finished MCAP file is, or changed since it was walked."""


@dataclass(frozen=True, slots=True)
class Location:
    """Where a message record lies: ``chunk`` (its index in the walk's chunk list, -1
    outside any chunk), ``offset`` of the record in the chunk's uncompressed records
    (in the file when outside), ``length`` of its data."""

    chunk: int
    offset: int
    length: int


@dataclass(frozen=True, slots=True)
class ChunkInfo:
    """A chunk's compressed records: where in the file, how compressed, how big unpacked."""

    data_offset: int
    data_length: int
    compression: str
    uncompressed_size: int
    crc: int


@dataclass(frozen=True, slots=True)
class Located:
    """A message of the walk and where it lies."""

    message: Message
    at: Location


def walk(
    path: str | os.PathLike[str], chunks: list[ChunkInfo]
) -> Iterator[Schema | Channel | Located]:
    """Yield schemas and channels (each id once) and messages, in file order.

    ``chunks`` is filled in as the walk goes (the :attr:`Location.chunk` indexes).

    Raises
    ------
    NotMcapError
        The file is missing, empty or not MCAP (from ``open_mcap``).
    StreamError
        Anything else that is not a finished, intact file.
    """
    stream, size = open_mcap(path)
    try:
        with stream:
            yield from _walk(stream, size, chunks)
    except (struct.error, UnicodeDecodeError, OverflowError) as exc:  # a corrupt length
        raise StreamError(f"an unreadable record ({type(exc).__name__}: {exc})") from None


def _walk(
    stream: IO[bytes], size: int, chunks: list[ChunkInfo]
) -> Iterator[Schema | Channel | Located]:
    seen: set[tuple[type, int]] = set()
    while True:
        start = stream.tell()
        head = stream.read(_RECORD.size)
        if len(head) < _RECORD.size:
            raise StreamError(f"no footer: the file ends at byte {start + len(head)}")
        opcode, length = _RECORD.unpack(head)
        end = start + _RECORD.size + length
        if end > size:
            raise StreamError(f"the record at byte {start} ends past the end of the file")
        if opcode == Opcode.FOOTER:
            return
        if opcode == Opcode.CHUNK:
            chunks.append(_chunk_info(stream, length))
            body = _open_records(stream, chunks[-1])
            yield from _chunk_records(body, chunks[-1], len(chunks) - 1, seen)
        elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE):
            yield from _record(opcode, stream.read(length), Location(-1, start, 0), seen)
        stream.seek(end)


def _chunk_info(stream: IO[bytes], length: int) -> ChunkInfo:
    head = stream.read(_CHUNK.size)
    if len(head) < _CHUNK.size:
        raise StreamError("a chunk header is cut off")
    _, _, uncompressed, crc, name_length = _CHUNK.unpack(head)
    if name_length > length - _CHUNK.size - 8:
        raise StreamError("a chunk's compression name overruns its record")
    compression = stream.read(name_length).decode("utf-8", "replace")
    (data_length,) = struct.unpack("<Q", stream.read(8))
    if _CHUNK.size + name_length + 8 + data_length != length:
        raise StreamError("a chunk's records do not fill its record")
    return ChunkInfo(stream.tell(), data_length, compression, uncompressed, crc)


def _chunk_records(
    body: Any, info: ChunkInfo, index: int, seen: set[tuple[type, int]]
) -> Iterator[Schema | Channel | Located]:
    reader = _Counted(body)
    while reader.count < info.uncompressed_size:
        start = reader.count
        opcode, length = _RECORD.unpack(reader.exact(_RECORD.size))
        if reader.count + length > info.uncompressed_size:
            raise StreamError(f"a record of chunk {index} ends past the chunk")
        if opcode in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE):
            yield from _record(opcode, reader.exact(length), Location(index, start, 0), seen)
        else:
            reader.skip(length)
    if reader.more():
        raise StreamError(f"chunk {index} holds more than its stated size")
    if info.crc and reader.crc != info.crc:
        raise StreamError(f"chunk {index} fails its CRC")


def _record(
    opcode: int, body: bytes, at: Location, seen: set[tuple[type, int]]
) -> Iterator[Schema | Channel | Located]:
    try:
        if opcode == Opcode.MESSAGE:
            message = Message.read(ReadDataStream(io.BytesIO(body)), len(body))
            yield Located(message, Location(at.chunk, at.offset, len(body) - _MESSAGE.size))
            return
        record = (Schema if opcode == Opcode.SCHEMA else Channel).read(
            ReadDataStream(io.BytesIO(body))
        )
    except (EndOfFile, struct.error, UnicodeDecodeError, ValueError) as exc:
        raise StreamError(f"an unreadable record ({type(exc).__name__}: {exc})") from None
    if (type(record), record.id) not in seen:  # the summary repeats them
        seen.add((type(record), record.id))
        yield record


class _Region:
    """``read`` over one span of a file (what a decompressor pulls from)."""

    def __init__(self, stream: IO[bytes], offset: int, length: int) -> None:
        self._stream, self._offset, self._left = stream, offset, length

    def read(self, size: int = -1) -> bytes:
        size = self._left if size < 0 else min(size, self._left)
        self._stream.seek(self._offset)
        data = self._stream.read(size)
        self._offset += len(data)
        self._left -= len(data)
        return data

    def close(self) -> None:
        """The file is the caller's."""


def _open_records(stream: IO[bytes], info: ChunkInfo) -> Any:
    """A reader of a chunk's uncompressed records, decompressing as it is read."""
    region = _Region(stream, info.data_offset, info.data_length)
    if info.compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().stream_reader(region, read_size=_BLOCK)
    if info.compression == "lz4":
        import lz4.frame

        return lz4.frame.LZ4FrameFile(region, mode="rb")
    if info.compression == "":
        return region
    raise StreamError(f"unknown chunk compression {info.compression!r}")


class _Counted:
    """Exact reads from a decompressing reader, counting bytes (and their CRC, ``crc``)."""

    def __init__(self, body: Any, crc: bool = True) -> None:
        self._body = body
        self._crc = crc
        self.count = 0
        self.crc = 0

    def exact(self, n: int) -> bytes:
        parts, need = [], n
        while need:
            try:
                part = self._body.read(need)
            except Exception as exc:  # zstandard / lz4 raise their own errors
                raise StreamError(f"a chunk does not decompress ({exc})") from None
            if not part:
                raise StreamError("a chunk ends inside a record")
            parts.append(part)
            need -= len(part)
        data = parts[0] if len(parts) == 1 else b"".join(parts)
        self.count += n
        if self._crc:
            self.crc = zlib.crc32(data, self.crc)
        return data

    def skip(self, n: int) -> None:
        while n:
            n -= len(self.exact(min(n, _BLOCK)))

    def more(self) -> bool:
        try:
            return bool(self._body.read(1))
        except Exception:
            return True


class ChunkCursor:
    """Reads messages again from their :class:`Location` (one reader's file and state).

    Reading forward within a chunk decompresses only what lies between; reading back,
    or in another chunk, reopens that chunk. Not thread-safe: one per reading thread.
    """

    def __init__(self, path: str, chunks: list[ChunkInfo]) -> None:
        self._path, self._chunks = path, chunks
        self._file: IO[bytes] | None = None
        self._chunk = -1
        self._records: _Counted | None = None

    def read(self, at: Location) -> bytes:
        """The data of the message at ``at``.

        Raises
        ------
        StreamError
            What lies there is not that message (the file changed).
        OSError
            The file cannot be read.
        """
        if self._file is None:
            self._file = open(self._path, "rb")  # noqa: SIM115 - closed in close()
        if at.chunk < 0:
            self._file.seek(at.offset)
            head, data = self._file.read(MESSAGE_HEAD), self._file.read(at.length)
        else:
            records = self._at(at)
            head, data = records.exact(MESSAGE_HEAD), records.exact(at.length)
        opcode, length = _RECORD.unpack_from(head) if len(head) == MESSAGE_HEAD else (0, 0)
        if opcode != Opcode.MESSAGE or length != _MESSAGE.size + at.length or len(data) < at.length:
            raise StreamError(f"no message record at {at}")
        return data

    def _at(self, at: Location) -> _Counted:
        assert self._file is not None
        if at.chunk != self._chunk or self._records is None or at.offset < self._records.count:
            # The walk checked the CRC; a changed file shows in the record headers.
            body = _open_records(self._file, self._chunks[at.chunk])
            self._records = _Counted(body, crc=False)
            self._chunk = at.chunk
        self._records.skip(at.offset - self._records.count)
        return self._records

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
        self._file, self._records, self._chunk = None, None, -1
