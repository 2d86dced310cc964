"""A real ``helipad up --record`` run, read back with the official MCAP reader.

Every key the landing publishes is there, the raw frames are exactly as many as the
bridge published (no drops at 30 fps), every msgpack payload decodes with ``schemas``,
the viewing channels decode from their Foxglove protobuf schemas, and the layout
kept in config/ finds every topic and path it names.
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest
from mcap.reader import make_reader

from schemas import decode_any, keys
from services.mcaptools.layout import LAYOUT_PATH, check_layout
from services.mcaptools.viewread import ViewReader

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
