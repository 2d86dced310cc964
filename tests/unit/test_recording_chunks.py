"""The run writer's chunks are zstd at its own level, and read back as any zstd chunk."""

from __future__ import annotations

from pathlib import Path

import zstandard
from mcap.reader import make_reader
from mcap.records import Chunk
from mcap.stream_reader import StreamReader

from services.mcaptools.synthetic import SyntheticRun, synthetic_run
from services.mcaptools.writer import ZSTD_LEVEL, RunWriter, WriterParams


def test_chunks_are_compressed_at_the_writers_zstd_level_and_read_back_exactly(
    tmp_path: Path,
) -> None:
    items = list(synthetic_run(SyntheticRun(duration_s=1.5)))
    path = tmp_path / "run.mcap"
    with RunWriter(path, WriterParams(view=False, chunk_duration_s=0.5)) as writer:
        for key, payload, log_ns in items:
            writer.write(key, payload, log_ns)
    with open(path, "rb") as f:
        chunks = [
            r
            for r in StreamReader(f, emit_chunks=True, validate_crcs=True).records
            if isinstance(r, Chunk)
        ]
    assert len(chunks) >= 2
    for chunk in chunks:
        data = zstandard.decompress(chunk.data, chunk.uncompressed_size)
        assert chunk.compression == "zstd"
        assert chunk.data == zstandard.compress(data, ZSTD_LEVEL)
        assert chunk.data != zstandard.compress(data, 3)  # mcap's own level would differ
    with open(path, "rb") as f:
        got = [(c.topic, m.data) for _, c, m in make_reader(f).iter_messages(log_time_order=False)]
    assert got == [(key, payload) for key, payload, _ in items]
