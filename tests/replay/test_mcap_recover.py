"""Recovering unfinished MCAP files: everything but the torn chunk survives."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import pytest
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message
from mcap.stream_reader import breakup_chunk

from services.cli import main as cli
from services.mcaptools.recover import NotMcapError, recover
from services.mcaptools.synthetic import SyntheticRun, synthetic_run
from services.mcaptools.writer import RunWriter, WriterParams


@pytest.fixture(scope="module")
def finished(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("rec") / "full.mcap"
    with RunWriter(path, WriterParams(chunk_duration_s=0.5)) as writer:
        for key, payload, log_ns in synthetic_run(SyntheticRun(duration_s=3.0), seed=5):
            writer.write(key, payload, log_ns)
    return path


def _chunks(path: Path) -> list[tuple[int, int, list]]:
    """(start offset, length, records) of every chunk of a finished file, in file order."""
    data = path.read_bytes()
    summary: Any = make_reader(io.BytesIO(data)).get_summary()
    out = []
    for index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        stream = ReadDataStream(io.BytesIO(data[index.chunk_start_offset + 9 :]))
        records = breakup_chunk(Chunk.read(stream))
        out.append((index.chunk_start_offset, index.chunk_length, records))
    return out


def _messages(path: Path) -> list[tuple[str, bytes, int, int]]:
    with open(path, "rb") as f:
        return [
            (c.topic, m.data, m.log_time, m.publish_time)
            for _, c, m in make_reader(f).iter_messages(log_time_order=False)
        ]


def _topics(path: Path) -> dict[int, str]:
    with open(path, "rb") as f:
        summary: Any = make_reader(f).get_summary()
        return {c.id: c.topic for c in summary.channels.values()}


def _key(records: list, topics: dict[int, str]) -> list[tuple[str, bytes, int, int]]:
    return [
        (topics[r.channel_id], r.data, r.log_time, r.publish_time)
        for r in records
        if isinstance(r, Message)
    ]


@pytest.mark.parametrize("cut_in_chunk", [1, 3, -1])
def test_a_file_cut_inside_a_chunk_keeps_every_earlier_chunk(finished, tmp_path, cut_in_chunk):
    chunks = _chunks(finished)
    assert len(chunks) >= 6
    start, length, _ = chunks[cut_in_chunk]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(finished.read_bytes()[: start + length // 2])  # what SIGKILL leaves
    out = tmp_path / "recovered.mcap"
    result = recover(cut, out)
    assert not result.input_complete and result.problem
    kept_chunks = chunks.index(chunks[cut_in_chunk])
    assert result.chunks_kept == kept_chunks
    # Channels are declared inside the chunks; the expected set is all earlier chunks.
    expected = _key([r for _, _, recs in chunks[:kept_chunks] for r in recs], _topics(finished))
    assert sorted(_messages(out)) == sorted(expected)
    assert result.messages == len(expected)
    lost = [m for _, _, recs in chunks[kept_chunks:] for m in recs if isinstance(m, Message)]
    assert lost, "the cut must lose something"


def test_recovering_a_finished_file_loses_nothing(finished, tmp_path):
    out = tmp_path / "copy.mcap"
    result = recover(finished, out)
    assert result.input_complete and result.problem is None and result.chunks_dropped == 0
    assert sorted(_messages(out)) == sorted(_messages(finished))
    with open(out, "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert meta["helipad.recovered"]["input_complete"] == "true"
    assert "helipad.recorder" in meta  # the original metadata is carried over


def test_a_corrupt_chunk_is_dropped_and_later_chunks_kept(finished, tmp_path):
    chunks = _chunks(finished)
    data = bytearray(finished.read_bytes())
    start, length, bad_records = chunks[2]
    middle = start + length // 2
    data[middle : middle + 64] = bytes(64)  # zeroes in the compressed data: CRC or zstd fails
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    out = tmp_path / "fixed.mcap"
    result = recover(bad, out)
    assert result.chunks_dropped == 1
    # A channel is declared in the chunk of its first message; later messages on a
    # channel declared only in the corrupt chunk have no channel and cannot be kept.
    lost_channels = {r.id for r in bad_records if isinstance(r, Channel)}
    survivors = [
        r
        for i, (_, _, recs) in enumerate(chunks)
        if i != 2
        for r in recs
        if isinstance(r, Message) and r.channel_id not in lost_channels
    ]
    assert sorted(_messages(out)) == sorted(_key(survivors, _topics(finished)))
    assert result.messages == len(survivors) > 0


def test_recover_refuses_files_that_are_not_mcap(tmp_path):
    text = tmp_path / "notes.txt"
    text.write_text("hello")
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    for path, match in [
        (text, "not an MCAP file"),
        (empty, "empty"),
        (tmp_path / "missing.mcap", "no such file"),
        (tmp_path, "directory"),
    ]:
        with pytest.raises(NotMcapError, match=match):
            recover(path, tmp_path / "out.mcap")
        assert not (tmp_path / "out.mcap").exists(), "no output for an input that is not MCAP"
    with pytest.raises(ValueError, match="differ"):
        recover(text, text)


def test_cli_recover_reports_and_fails_cleanly(finished, tmp_path, capsys):
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(finished.read_bytes()[: finished.stat().st_size // 2])
    assert cli(["mcap", "recover", str(cut), str(tmp_path / "ok.mcap")]) == 0
    out = capsys.readouterr().out
    assert "unfinished" in out and "messages" in out
    junk = tmp_path / "junk.bin"
    junk.write_bytes(b"\x00" * 100)
    assert cli(["mcap", "recover", str(junk), str(tmp_path / "x.mcap")]) == 2
    err = capsys.readouterr().err
    assert "not an MCAP file" in err and "Traceback" not in err
