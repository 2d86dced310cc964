"""In-process replay: what each service is fed, the references, and the command line.

The run files are made in one process by the real services (``tests.replay.recordings``)
with scripted timing: a tracker slow enough to drop frames, a detector answering late, a
vehicle taking off and leaving the air. Replay must infer that from the outputs alone.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from services.cli import main as cli_main
from services.replay.consumed import decode_recorded, seq_of, service_feed
from services.replay.recording import load_recording
from services.replay.run import ReplayRequest, replay
from tests.replay.recordings import REFERENCE_RUNS, live_run_dropped
from tests.replay.refs import changes, outputs_of, read_reference


@pytest.fixture(scope="module")
def live(tmp_path_factory) -> dict[str, tuple[Path, dict[str, int]]]:
    tmp = tmp_path_factory.mktemp("runs")
    return {
        name: live_run_dropped(tmp / f"{name}.mcap", spec) for name, spec in REFERENCE_RUNS.items()
    }


@pytest.fixture(scope="module")
def run_files(live) -> dict[str, Path]:
    return {name: path for name, (path, _) in live.items()}


@pytest.mark.parametrize("run", list(REFERENCE_RUNS))
def test_replay_reproduces_every_recorded_output(live, run_files, run):
    summary = replay(ReplayRequest(str(run_files[run]), compare=True, env={}))
    c = summary["compare"]
    assert c["all_identical"], c["first_differences"]
    for key in ("track", "camera/search", "detection", "ibvs/status", "cmd/velocity"):
        k = c["per_key"][key]
        assert k["recorded"] > 0 and k["identical"] == k["recorded"] == k["fresh"], key
    assert summary["library_errors"] == 0
    assert summary["skipped_live"] == live[run][1].get("tracker camera/image", 0)


@pytest.mark.parametrize("run", list(REFERENCE_RUNS))
def test_outputs_match_the_kept_references(run_files, run):
    reference = read_reference(run)
    assert reference is not None, f"no reference for {run}: run python -m tests.replay.refs"
    diff = changes(reference, outputs_of(run_files[run]))
    assert not diff, (
        "outputs changed; if on purpose, regenerate with "
        "python -m tests.replay.refs\n" + "\n".join(diff)
    )


def test_frames_a_slow_tracker_dropped_are_not_fed_and_a_detection_follows_its_frame(live):
    path, dropped = live["slow_tracker"]
    rec = load_recording(path)
    feed = service_feed(rec, "tracker")
    assert dropped["tracker camera/image"] > 3
    assert feed.not_consumed["camera/image"] == dropped["tracker camera/image"]
    frames = [seq_of(m) for m in feed.messages if m.name == "camera/image"]
    tracked = {decode_recorded(m).seq for m in rec.by_name("track")}
    assert set(frames) == tracked
    tracks = [decode_recorded(m) for m in rec.by_name("track")]
    applied = {}
    for t in tracks:
        if t.detection_seq >= 0:
            applied.setdefault(t.detection_seq, t.seq)
    assert applied, "the run should start a track from a detection"
    for i, m in enumerate(feed.messages):
        if m.name == "detection" and seq_of(m) in applied:
            previous = next(p for p in reversed(feed.messages[:i]) if p.name == "camera/image")
            assert seq_of(previous) == applied[seq_of(m)]


def test_leaving_the_air_goes_right_after_the_last_track_the_ibvs_stepped(run_files):
    rec = load_recording(run_files["slow_tracker"])
    stepped = [seq_of(m) for m in rec.by_name("ibvs/status")]
    feed = service_feed(rec, "ibvs").messages
    i = next(
        i
        for i, m in enumerate(feed)
        if m.name == "state" and decode_recorded(m).flying_state == "landing"
    )
    before = [seq_of(m) for m in feed[:i] if m.name == "track"]
    assert before[-1] == stepped[-1]
    assert all(seq_of(m) not in stepped for m in feed[i:] if m.name == "track")


def test_a_changed_tracker_setting_shows_in_the_tracker_only(run_files):
    env = {"HELIPAD_TRACKER_SEARCH_SCALE": "0.5"}
    c = replay(ReplayRequest(str(run_files["slow_tracker"]), compare=True, env=env))["compare"]
    assert not c["all_identical"]
    search = c["per_key"]["camera/search"]
    assert search["different"] == search["recorded"] > 0
    assert any("camera/search seq" in d and "width_px" in d for d in c["first_differences"])
    # The detector is fed the recorded search frames, the ibvs the recorded tracks.
    for key in ("detection", "track", "ibvs/status", "cmd/velocity"):
        assert c["per_key"][key]["different"] == 0, key


def test_command_line_compares_in_process_and_refuses_bus_flags(run_files, capsys):
    path = str(run_files["descent"])
    assert cli_main(["replay", path, "--compare"]) == 0
    out = capsys.readouterr().out
    assert "in-process" in out and "0 different" in out
    assert cli_main(["replay", path, "--fast"]) == 2
    assert "--processes or --bus" in capsys.readouterr().err
    assert cli_main(["replay", path, "--keys", "camera/*"]) == 2
