"""What is in a run file: channels, counts, rates, duration, gaps, decode errors.

Works on unfinished files too (it reads through ``recover.scan``) and says
what is wrong with them instead of failing.
"""

from __future__ import annotations

import itertools
import os
from dataclasses import asdict, dataclass, field
from typing import Any

from mcap.records import Channel, Message, Schema

import schemas
from schemas import DecodeError
from schemas import keys as schema_keys
from services.mcaptools import video
from services.mcaptools.recover import ScanState, scan
from services.mcaptools.viewread import ViewFormatError, ViewReader


@dataclass
class ChannelSummary:
    """One channel of a run file. Times are log (receive) times.

    Attributes
    ----------
    topic, message_encoding, schema_name : str
    kind : str
        ``raw`` (a Zenoh key), ``unknown`` (a key the table does not know) or ``view``.
    count : int
    bytes : int
        Sum of payload sizes.
    duration_s, rate_hz : float
        First to last message, and (count - 1) / duration.
    max_gap_s : float
        Largest interval between consecutive messages.
    max_gap_at_s : float
        Where that gap starts, seconds from the start of the file.
    decode_errors : int
        Payloads that fail ``schemas.decode`` (raw) or, on a view channel, decoding
        in its format (protobuf or, in older recordings, JSON; an unknown format
        fails every payload, with the reason as the first error).
    """

    topic: str
    message_encoding: str
    schema_name: str
    kind: str
    count: int = 0
    bytes: int = 0
    first_ns: int | None = None
    last_ns: int | None = None
    duration_s: float = 0.0
    rate_hz: float = 0.0
    max_gap_s: float = 0.0
    max_gap_at_s: float = 0.0
    decode_errors: int = 0
    first_decode_error: str | None = None


@dataclass
class Inspection:
    """Summary of one file. ``problem`` is None for a complete, readable file."""

    path: str
    size_bytes: int
    complete: bool
    problem: str | None
    chunks: int
    chunks_bad: int
    messages: int
    start_ns: int | None
    end_ns: int | None
    duration_s: float
    decode_errors: int
    channels: list[ChannelSummary] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class _Accumulator:
    def __init__(
        self, summary: ChannelSummary, msg_type: type | None, view: _ViewChannel | None = None
    ) -> None:
        self.summary = summary
        self.msg_type = msg_type
        self.view = view
        self.prev_ns: int | None = None
        self.times: list[int] = []

    def add(self, message: Message) -> None:
        s = self.summary
        s.count += 1
        s.bytes += len(message.data)
        self.times.append(message.log_time)
        error = self._decode_error(message.data)
        if error is not None:
            s.decode_errors += 1
            if s.first_decode_error is None:
                s.first_decode_error = error

    def _decode_error(self, data: bytes) -> str | None:
        if self.summary.kind == video.VIDEO_KIND:
            try:
                video.decode_video(data)
            except ValueError as exc:
                return f"not a foxglove.CompressedVideo: {exc}"
            return None
        if self.view is not None:
            try:
                self.view.reader.decode(self.view.channel, self.view.schema, data)
            except ViewFormatError as exc:
                return str(exc)
            return None
        if self.msg_type is None:
            return None
        try:
            schemas.decode(data, self.msg_type)
        except DecodeError as exc:
            return str(exc)
        return None

    def finish(self, start_ns: int) -> None:
        s = self.summary
        if not self.times:
            return
        # Messages inside a file are ordered by chunk, not strictly by log time.
        times = sorted(self.times)
        s.first_ns, s.last_ns = times[0], times[-1]
        s.duration_s = (times[-1] - times[0]) / 1e9
        s.rate_hz = (len(times) - 1) / s.duration_s if s.duration_s > 0 else 0.0
        for a, b in itertools.pairwise(times):
            gap = (b - a) / 1e9
            if gap > s.max_gap_s:
                s.max_gap_s, s.max_gap_at_s = gap, (a - start_ns) / 1e9


def inspect_file(path: str | os.PathLike[str]) -> Inspection:
    """Read ``path`` through and summarise it.

    Raises ``recover.NotMcapError`` when it is not an MCAP file at all; an
    unfinished or truncated file is summarised with ``problem`` set.
    """
    state = ScanState(os.fspath(path))
    channels: dict[int, _Accumulator] = {}
    reader = ViewReader()
    orphans = 0
    for record in scan(path, state):
        if isinstance(record, Channel):
            channels[record.id] = _accumulator(record, state.schemas, reader)
        elif isinstance(record, Message):
            acc = channels.get(record.channel_id)
            if acc is None:
                orphans += 1
            else:
                acc.add(record)
    spans = [(min(a.times), max(a.times)) for a in channels.values() if a.times]
    start_ns = min(s for s, _ in spans) if spans else None
    end_ns = max(e for _, e in spans) if spans else None
    for acc in channels.values():
        acc.finish(start_ns or 0)
    summaries = sorted((a.summary for a in channels.values()), key=lambda c: (c.kind, c.topic))
    problem = state.problem
    if orphans:
        problem = (problem + "; " if problem else "") + f"{orphans} messages on unknown channels"
    return Inspection(
        path=os.fspath(path),
        size_bytes=state.size_bytes,
        complete=state.complete,
        problem=problem,
        chunks=state.chunks_read,
        chunks_bad=state.chunks_bad,
        messages=sum(c.count for c in summaries),
        start_ns=start_ns,
        end_ns=end_ns,
        duration_s=_span_s(start_ns, end_ns),
        decode_errors=sum(c.decode_errors for c in summaries),
        channels=summaries,
        metadata={m.name: dict(m.metadata) for m in state.metadata},
    )


def _span_s(start_ns: int | None, end_ns: int | None) -> float:
    return (end_ns - start_ns) / 1e9 if start_ns is not None and end_ns is not None else 0.0


@dataclass(frozen=True)
class _ViewChannel:
    reader: ViewReader
    channel: Channel
    schema: Schema | None


def _accumulator(
    channel: Channel, schemas_by_id: dict[int, Schema], reader: ViewReader
) -> _Accumulator:
    schema = schemas_by_id.get(channel.schema_id)
    schema_name = schema.name if schema is not None else ""
    msg_type = None
    view = None
    if channel.metadata.get("kind") == "view":
        kind = "view"
        view = _ViewChannel(reader, channel, schema)
    elif channel.metadata.get("kind") == video.VIDEO_KIND:
        kind = video.VIDEO_KIND  # the camera as H.264 (services/mcaptools/video.py)
    else:
        try:
            msg_type = schema_keys.spec_for_key_expr(channel.topic)[1].msg_type
            kind = "raw"
        except ValueError:
            kind = "unknown"
    summary = ChannelSummary(channel.topic, channel.message_encoding, schema_name, kind)
    return _Accumulator(summary, msg_type, view)


def format_text(ins: Inspection) -> str:
    """Human-readable table of an inspection."""
    lines = [
        f"file      {ins.path} ({ins.size_bytes / 1e6:.1f} MB)",
        f"status    {'complete' if ins.complete else 'INCOMPLETE'}"
        + (f": {ins.problem}" if ins.problem else ""),
        f"chunks    {ins.chunks} read, {ins.chunks_bad} unreadable",
        f"messages  {ins.messages} over {ins.duration_s:.2f} s, {ins.decode_errors} decode errors",
        "",
        f"{'topic':44} {'kind':7} {'format':9} {'count':>7} {'rate Hz':>8} {'max gap s':>10} "
        f"{'MB':>8} {'errors':>6}",
    ]
    for c in ins.channels:
        lines.append(
            f"{c.topic:44} {c.kind:7} {c.message_encoding:9} {c.count:7d} {c.rate_hz:8.2f} "
            f"{c.max_gap_s:10.3f} "
            f"{c.bytes / 1e6:8.2f} {c.decode_errors:6d}"
        )
    for c in ins.channels:
        if c.first_decode_error:
            lines.append(f"first decode error on {c.topic}: {c.first_decode_error}")
    rec = ins.metadata.get("helipad.recorder")
    if rec:
        lines.append(
            f"recorder  view frames dropped {rec.get('view_dropped', '?')}, "
            f"unknown-key messages {rec.get('unknown_key_messages', '?')}, "
            f"decode errors at record time {rec.get('decode_errors', '?')}"
        )
    return "\n".join(lines)
