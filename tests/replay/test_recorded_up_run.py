"""A real ``helipad up --record`` run, read back with the official MCAP reader.

Every key the landing publishes is there, the raw frames are exactly as many as the
bridge published (no drops at 30 fps), every msgpack payload decodes with ``schemas``,
the viewing channels decode from their Foxglove protobuf schemas, and the layout
kept in config/ finds every topic and path it names. The same landing is then replayed
as a user replays it: in one process and through the services as processes
(``--processes``), every output identical, and with a changed tracker parameter.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest
from mcap.reader import make_reader

from schemas import decode_any, keys
from services.mcaptools.layout import LAYOUT_PATH, check_layout
from services.mcaptools.viewread import ViewReader
from services.replay.consumed import decode_recorded
from services.replay.recording import load_recording
from tests.replay.cli import replay_cli

pytestmark = pytest.mark.integration
REPO = Path(__file__).resolve().parents[2]

#: What one landing publishes (operator-only keys and cmd/land, which a touchdown
#: during the final blind descent may not need, aside).
LANDING_KEYS = {
    "camera/image",
    "camera/info",
    "altitude",
    "state",
    "bridge/status",
    "camera/search",
    "detection",
    "track",
    "ibvs/status",
    "cmd/velocity",
    "cmd/takeoff",
    "sim/truth",
}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("up")
    path = out / "run.mcap"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "services.cli",
            "up",
            "--seed",
            "2",
            "--record",
            str(path),
            "--json",
            "--timeout",
            "90",
            "--log-dir",
            str(out / "logs"),
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=150,
    )
    assert proc.returncode == 0, f"{proc.stdout}\n{proc.stderr[-3000:]}"
    return path, json.loads(proc.stdout.strip().splitlines()[-1])


def test_every_key_is_recorded_and_no_frame_is_dropped(recorded):
    path, summary = recorded
    assert summary["landed"] and summary["record"] == str(path)
    counts: Counter[str] = Counter()
    frame_seqs: list[int] = []
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            if channel.topic.startswith("helipad/"):
                _, spec = keys.spec_for_key_expr(channel.topic)
                counts[spec.name] += 1
                msg = decode_any(message.data)  # raises on any bad payload
                assert type(msg) is spec.msg_type
                if spec.name == "camera/image":
                    frame_seqs.append(msg.seq)
                if hasattr(msg, "stamp_ns"):
                    assert message.publish_time == msg.stamp_ns
    assert set(counts) >= LANDING_KEYS, f"missing: {LANDING_KEYS - set(counts)}"
    published = summary["bridge"]["frames_published"]
    missing = sorted(set(range(published)) - set(frame_seqs))
    assert not missing, f"frames not recorded (seq): {missing[:20]}"
    assert counts["camera/image"] == published
    assert counts["sim/truth"] == counts["camera/image"]


def test_viewing_channels_decode_as_their_foxglove_schemas(recorded):
    path, _ = recorded
    reader = ViewReader()
    checked: Counter[str] = Counter()
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if not channel.topic.startswith("view/"):
                continue
            assert channel.message_encoding == "protobuf" and schema.encoding == "protobuf"
            assert reader.decode(channel, schema, message.data)
            checked[schema.name] += 1
    assert checked["foxglove.CompressedImage"] > 100
    assert checked["foxglove.ImageAnnotations"] > 100
    assert checked["foxglove.JointStates"] > 100
    assert checked["foxglove.FrameTransform"] > 100
    assert checked["foxglove.Log"] > 100


def test_the_kept_layout_matches_a_real_landing(recorded):
    path, _ = recorded
    with open(LAYOUT_PATH, encoding="utf-8") as f:
        assert check_layout(json.load(f)["content"], path) == []


# -- the same landing replayed: in one process, and through the services as processes


def _all_identical(summary: dict, text: str) -> None:
    c = summary["compare"]
    assert c["all_identical"] and c["different"] == 0, text
    assert c["max_corner_diff_px"] == 0.0 and c["max_velocity_diff"] == 0.0
    for name in ("track", "ibvs/status", "cmd/velocity", "detection"):
        k = c["per_key"][name]
        assert k["recorded"] > 0 and k["identical"] == k["recorded"] == k["fresh"], name


def _ibvs_only(summary: dict) -> bool:
    per_key = summary["compare"]["per_key"]
    return all(
        k["different"] + k["missing"] + k["extra"] == 0
        for name, k in per_key.items()
        if name not in ("ibvs/status", "cmd/velocity", "cmd/land")
    )


@pytest.mark.timeout(240)
def test_unchanged_services_reproduce_every_recorded_output_in_both_modes(recorded, tmp_path):
    landing, _ = recorded
    rec = load_recording(landing)
    assert rec.by_name("ibvs/status"), "the recorded flight never reached the ibvs"
    tracks = [decode_recorded(m) for m in rec.by_name("track")]
    assert any(t.status == "tracking" for t in tracks), "the recorded flight never tracked the pad"
    code, summary, text = replay_cli(str(landing), "--compare")
    assert code == 0, text
    _all_identical(summary, text)
    assert summary["mode"] == "in-process" and summary["library_errors"] == 0
    code, summary, text = replay_cli(
        str(landing), "--processes", "--fast", "--compare", "--log-dir", str(tmp_path)
    )
    if code != 0 and _ibvs_only(summary):
        # Over a bus an altitude can still reach a process starved of CPU after the track
        # sent 20 ms later (two subscriptions' callbacks race for its GIL): once more.
        code, summary, text = replay_cli(
            str(landing), "--processes", "--fast", "--compare", "--log-dir", str(tmp_path)
        )
    assert code == 0, text
    _all_identical(summary, text)
    assert summary["timeouts"]["required"] == 0
    # Flow control: the tracker's latest-value subscription replaced no frame unread.
    frames = summary["sent"]["camera/image"]
    log = (tmp_path / "tracker.log").read_text()
    rx = re.findall(r"rx camera/image=(\d+) dropped=(\d+)", log)
    assert rx and int(rx[-1][0]) == frames and int(rx[-1][1]) == 0


@pytest.mark.timeout(240)
def test_a_changed_tracker_parameter_shows_up_in_the_tracker_only(recorded):
    landing, _ = recorded
    # Half-size search frames: every search frame the tracker sends changes. One buffered
    # frame: a detection naming an older frame can no longer start a track.
    env = {"HELIPAD_TRACKER_SEARCH_SCALE": "0.5", "HELIPAD_TRACKER_BUFFER_FRAMES": "1"}
    code, summary, text = replay_cli(str(landing), "--compare", env=env)
    c = summary["compare"]
    assert code == 1, text
    assert not c["all_identical"]
    search = c["per_key"]["camera/search"]
    assert search["recorded"] > 0 and search["different"] > 0
    assert search["identical"] == 0
    assert search["different"] + search["missing"] == search["recorded"]
    assert any(
        "camera/search seq" in line and "width_px" in line for line in c["first_differences"]
    ), c["first_differences"]
    tracks = [decode_recorded(m) for m in load_recording(landing).by_name("track")]
    applied = {t.detection_seq: t.seq for t in reversed(tracks) if t.detection_seq >= 0}
    if any(seq > det for det, seq in applied.items()):  # the live detection came a frame late
        track = c["per_key"]["track"]
        assert track["different"] + track["missing"] > 0
    # The detector and the ibvs are fed what was recorded: unchanged, they still match.
    for name in ("detection", "ibvs/status", "cmd/velocity"):
        assert c["per_key"][name]["different"] + c["per_key"][name]["missing"] == 0, name
