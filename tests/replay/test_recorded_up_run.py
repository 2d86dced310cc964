"""A real ``helipad up --record`` run, read back with the official MCAP reader.

Every key the landing publishes is there, the raw frames are exactly as many as the
bridge published (no drops at 30 fps), every msgpack payload decodes with ``schemas``,
and the viewing channels are valid against their Foxglove JSON schemas.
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
from tests.replay.test_mcap_writer import _validate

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
    checked: Counter[str] = Counter()
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if not channel.topic.startswith("view/"):
                continue
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
            _validate(json.loads(message.data), json.loads(schema.data), channel.topic)
            checked[schema.name] += 1
    assert checked["foxglove.CompressedImage"] > 100
    assert checked["foxglove.ImageAnnotations"] > 100
    assert checked["helipad.PlotSample"] > 100
