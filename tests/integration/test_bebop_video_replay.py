"""``helipad up --backend bebop`` lands the fake Bebop, and its H.264 recording replays exactly.

``helipad up --backend bebop --ip 127.0.0.1 --discovery-port P --record FILE`` against
``python -m services.fake_bebop --discovery-port P --video-latency-ms 200
--clock-offset-s 5`` (every part a process, exactly as a user runs it: the video 200 ms
late, the drone's clock 5 s off) lands, its latency measured from the frames' capture
(the bridge synced the drone's clock over RTCP, so the 200 ms are in it); then
``helipad replay FILE --compare``: the camera is one ``foxglove.CompressedVideo``
channel and no raw frame, and the replay decodes it into the frames the live tracker
saw, so every output is identical. One landing serves both.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader

from services.mcaptools.layout import LAYOUT_PATHS, check_layout
from tests.integration.conftest import Processes, start_fake_bebop, up_bebop_args

pytestmark = pytest.mark.integration
REPO = Path(__file__).resolve().parents[2]


def _helipad(*args: str, timeout_s: float) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "services.cli", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=timeout_s,
    )


@pytest.mark.timeout(400)
def test_helipad_up_lands_the_fake_bebop_and_its_h264_recording_replays_identical(
    tmp_path: Path, processes: Processes
) -> None:
    fake, port = start_fake_bebop(processes, "--video-latency-ms", "200", "--clock-offset-s", "5")
    record = tmp_path / "bebop.mcap"
    up = _helipad(
        *up_bebop_args(port),
        "--record",
        str(record),
        "--json",
        "--timeout",
        "60",
        "--log-dir",
        str(tmp_path / "logs"),
        timeout_s=300,
    )
    assert fake.popen.poll() is None, f"the fake Bebop died:\n{fake.log()[-2000:]}"
    lines = up.stdout.strip().splitlines()
    assert up.returncode == 0, f"exit {up.returncode}\n{up.stdout}\n{up.stderr[-3000:]}"
    landing = json.loads(lines[-1])
    keys = ("landed", "time_s", "frames", "latency_ms", "latency_from")
    print(json.dumps({k: landing[k] for k in keys}))
    print(json.dumps({k: landing["bridge"][k] for k in ("frame_stamps", "clock_sync")}))
    assert landing["landed"] is True and landing["frames"] > 100
    assert landing["latency_from"] == "capture", landing["bridge"]["latency_stamps"]
    assert landing["bridge"]["clock_sync"]["synced"]
    assert "latency frame capture->command" in up.stdout
    # Capture -> command: the video link's 200 ms are in it (arrival -> command is ~20 ms).
    assert landing["latency_ms"]["p50"] is not None and landing["latency_ms"]["p50"] > 200
    assert landing["pos_err_m"] is None  # no ground truth from a (fake) real drone
    with open(record, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    counts = summary.statistics.channel_message_counts
    by_topic = {c.topic: (c, counts.get(i, 0)) for i, c in summary.channels.items()}
    video, n_units = by_topic["helipad/bebop1/camera/video"]
    assert video.message_encoding == "protobuf" and n_units > 100
    assert summary.schemas[video.schema_id].name == "foxglove.CompressedVideo"
    assert "helipad/bebop1/camera/image" not in by_topic  # no raw frame at all
    with open(LAYOUT_PATHS["video"], encoding="utf-8") as f:  # the layout kept for such runs
        assert check_layout(json.load(f)["content"], record) == []

    replay = _helipad("replay", str(record), "--compare", "--json", timeout_s=300)
    assert replay.returncode == 0, f"{replay.stdout[-3000:]}\n{replay.stderr[-2000:]}"
    result = json.loads(replay.stdout.strip().splitlines()[-1])
    video_read = result["video"]
    assert video_read["exact"] and video_read["units"] == n_units, video_read
    # Every unit decoded to a frame, or was rejected by the decoder as it was live.
    assert video_read["frames"] + video_read["decode_errors"] == n_units, video_read
    assert result["compare"]["all_identical"], result["compare"]["first_differences"]
    assert result["compare"]["per_key"]["track"]["identical"] > 100
