"""``helipad inspect``: counts, rates, gaps and decode errors, on good and broken files."""

from __future__ import annotations

import json
from collections import Counter

import pytest

from schemas import keys
from services.cli import main as cli
from services.mcaptools.inspect import inspect_file
from services.mcaptools.recover import NotMcapError
from services.mcaptools.synthetic import SyntheticRun, synthetic_run
from services.mcaptools.writer import RunWriter, WriterParams

CAMERA = keys.key_expr("camera/image")


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory):
    """2 s of run with frames 30..44 missing (a 0.5 s hole) and one garbage altitude."""
    items = list(synthetic_run(SyntheticRun(duration_s=2.0), seed=7))
    frames = [it for it in items if it[0] == CAMERA]
    hole = {it[2] for it in frames[30:45]}
    items = [it for it in items if not (it[0] == CAMERA and it[2] in hole)]
    items.append((keys.key_expr("altitude"), b"\x81\xa1x\x01", items[-1][2] + 1))
    path = tmp_path_factory.mktemp("insp") / "run.mcap"
    with RunWriter(path, WriterParams(chunk_duration_s=0.5)) as writer:
        for key, payload, log_ns in items:
            writer.write(key, payload, log_ns)
    return path, items, sorted(hole)


def test_counts_rates_and_gaps_match_what_was_written(run):
    path, items, hole = run
    ins = inspect_file(path)
    assert ins.complete and ins.problem is None and ins.chunks_bad == 0
    sent = Counter(key for key, _, _ in items)
    raw = {c.topic: c for c in ins.channels if c.kind == "raw"}
    assert {t: c.count for t, c in raw.items()} == dict(sent)
    camera = raw[CAMERA]
    assert camera.count == 60 - 15
    # The hole: 15 missing frames make one gap of 16 frame periods.
    assert camera.max_gap_s == pytest.approx(16 * 0.033333333, abs=1e-3)
    t0 = min(c.first_ns for c in ins.channels if c.first_ns is not None)
    assert camera.max_gap_at_s == pytest.approx((hole[0] - 33_333_333 - t0) / 1e9, abs=1e-3)
    track = raw[keys.key_expr("track")]
    assert track.rate_hz == pytest.approx(30.0, rel=0.01) and track.max_gap_s < 0.034
    assert ins.duration_s == pytest.approx(
        (max(t for *_, t in items) - min(t for *_, t in items)) / 1e9
    )


def test_payloads_that_fail_the_schema_are_reported_per_channel(run):
    path, _, _ = run
    ins = inspect_file(path)
    by_topic = {c.topic: c for c in ins.channels}
    altitude = by_topic[keys.key_expr("altitude")]
    assert altitude.decode_errors == 1 and "schema" in str(altitude.first_decode_error).lower()
    assert ins.decode_errors == 1
    assert all(c.decode_errors == 0 for c in ins.channels if c is not altitude)
    assert ins.metadata["helipad.recorder"]["decode_errors"] == "1"


def test_cli_json_is_one_parseable_line(run, capsys):
    path, items, _ = run
    assert cli(["inspect", str(path), "--json"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 1
    data = json.loads(lines[0])
    assert data["complete"] is True
    assert sum(c["count"] for c in data["channels"] if c["kind"] == "raw") == len(items)


def test_a_truncated_file_is_summarised_and_flagged(run, tmp_path, capsys):
    path, _, _ = run
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size * 2 // 3])
    ins = inspect_file(cut)
    assert not ins.complete and "cut off" in str(ins.problem)
    full = {c.topic: c.count for c in inspect_file(path).channels}
    part = {c.topic: c.count for c in ins.channels}
    assert 0 < part[CAMERA] < full[CAMERA]
    assert cli(["inspect", str(cut)]) == 1  # readable, but not whole
    out = capsys.readouterr().out
    assert "INCOMPLETE" in out and CAMERA in out


@pytest.mark.parametrize(
    ("content", "match"),
    [(b"", "empty"), (b"PK\x03\x04 a zip, not a recording", "not an MCAP file"), (None, "no such")],
)
def test_files_that_are_not_mcap_get_a_clear_error(tmp_path, capsys, content, match):
    path = tmp_path / "x.mcap"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(NotMcapError, match=match):
        inspect_file(path)
    assert cli(["inspect", str(path)]) == 2
    err = capsys.readouterr().err
    assert match in err and "Traceback" not in err


def test_garbage_after_the_magic_is_a_problem_not_a_crash(tmp_path):
    path = tmp_path / "junk.mcap"
    path.write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)) * 8)
    ins = inspect_file(path)
    assert not ins.complete and ins.problem and ins.messages == 0
