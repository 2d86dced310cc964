"""``helipad inspect``: counts, rates, gaps and decode errors, on good and broken files."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from typing import Any

import pytest
from mcap.writer import Writer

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


#: A recording made with the writer of JSON views (before the views went protobuf).
OLD_FORMAT = Path(__file__).parent.parent / "data" / "json-views-v1.mcap"
OLD_VIEWS = {"camera", "search", "detection", "track", "plot/ibvs_status", "plot/cmd_velocity"}


def _views(ins) -> dict[str, Any]:
    return {c.topic.removeprefix("view/bebop1/"): c for c in ins.channels if c.kind == "view"}


def test_an_old_recording_with_json_views_reads_whole_and_clean():
    ins = inspect_file(OLD_FORMAT)
    assert ins.complete and ins.problem is None and ins.decode_errors == 0
    views = _views(ins)
    assert set(views) >= OLD_VIEWS
    assert {c.message_encoding for c in views.values()} == {"json"}
    assert views["camera"].count == 45 and views["camera"].bytes > 0


def test_a_new_recording_has_protobuf_views_that_all_decode(run):
    path, _, _ = run
    ins = inspect_file(path)
    views = _views(ins)
    assert set(views) >= OLD_VIEWS | {"phase", "state", "pose", "plot/state"}
    assert {c.message_encoding for c in views.values()} == {"protobuf"}
    assert all(c.decode_errors == 0 and c.count > 0 for c in views.values())


def _with_view_channel(path: Path, schema: tuple[str, str, bytes], encoding: str, data: bytes):
    """A small file with one viewing channel of the given format and three messages."""
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start()
        schema_id = writer.register_schema(*schema)
        view = writer.register_channel("view/bebop1/odd", encoding, schema_id, {"kind": "view"})
        for i in range(3):
            writer.add_message(view, 1_000 + i, data, 1_000 + i)
        writer.finish()


def test_a_view_channel_in_a_format_it_does_not_know_is_named_not_a_crash(tmp_path, capsys):
    path = tmp_path / "odd.mcap"
    _with_view_channel(path, ("my.Image", "ros2msg", b"uint8[] data"), "cdr", b"\x00\x01")
    ins = inspect_file(path)
    (odd,) = ins.channels
    assert ins.complete and odd.count == 3 and odd.decode_errors == 3
    assert "'cdr'" in str(odd.first_decode_error) and "ros2msg" in str(odd.first_decode_error)
    assert cli(["inspect", str(path)]) == 0  # the file is whole; the channel says what is odd
    assert "first decode error on view/bebop1/odd" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("schema", "payload", "match"),
    [
        (("foxglove.Log", "protobuf", b"\x0a\x05short"), b"", "descriptor"),
        (("foxglove.Nope", "protobuf", None), b"", "not in its descriptor set"),
        (("foxglove.Log", "protobuf", None), b"\x22\x10cut", "claims 16 bytes"),
        (("foxglove.Log", "jsonschema", b"{}"), b"{not json", "not JSON"),
    ],
)
def test_broken_view_schemas_and_payloads_are_decode_errors(tmp_path, schema, payload, match):
    pytest.importorskip("foxglove", reason="the viz extra (foxglove-sdk) is part of make test")
    from services.mcaptools.foxglove import schema_of

    name, encoding, data = schema
    data = schema_of("foxglove.Log").data if data is None else data
    path = tmp_path / "broken.mcap"
    _with_view_channel(
        path, (name, encoding, data), "json" if encoding != "protobuf" else encoding, payload
    )
    (channel,) = inspect_file(path).channels
    assert channel.decode_errors == 3 and match in str(channel.first_decode_error)


def test_a_truncated_new_recording_still_decodes_the_views_it_reads(run, tmp_path):
    path, _, _ = run
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    ins = inspect_file(cut)
    assert not ins.complete
    views = _views(ins)
    assert views and all(c.decode_errors == 0 for c in views.values())
