"""End to end: ``helipad up --backend mavlink`` lands ``helipad fake-autopilot``.

Velocity mode on one machine with the camera pushed as RTP here; target mode split,
with the camera served over RTSP, in test_mavlink_split.py (its own file, so the two
landings can run on different test workers). Each factor (mode, topology, camera
transport) is flown once: the mode logic is the bridge's and the same on one machine
and split, and ``helipad bench mavlink`` flies both modes on the same scenes.

Every part a process, as a user runs it: the fake PX4 vehicle sends MAVLink to the
bridge's port (as PX4 SITL does) and its camera as H.264/RTP to another; ``helipad up``
takes off, and either our IBVS flies it down through OFFBOARD velocity setpoints
(``velocity``) or LANDING_TARGET feeds the fake's precision landing (``target``).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from services.common.procs import free_tcp_port, free_udp_port
from tests.integration.conftest import Processes

pytestmark = pytest.mark.integration
REPO = Path(__file__).resolve().parents[2]


@pytest.mark.timeout(180)
def test_helipad_up_with_the_mavlink_backend_lands_the_fake_autopilot_in_velocity_mode(
    tmp_path: Path, processes: Processes
) -> None:
    fly_the_fake_autopilot("velocity", False, tmp_path, processes)


def fly_the_fake_autopilot(
    mode: str, split: bool, tmp_path: Path, processes: Processes, *, rtsp: bool = False
) -> None:
    """``helipad up --backend mavlink`` (``--split`` when asked) lands the fake autopilot;
    its camera pushed as RTP, or with ``rtsp`` served over RTSP (UDP) and pulled."""
    mport = free_udp_port()
    vport = free_tcp_port() if rtsp else free_udp_port()  # RTSP is served over TCP
    video = (
        ["--video-to", "", "--rtsp-port", str(vport)]
        if rtsp
        else ["--video-to", f"127.0.0.1:{vport}"]
    )
    camera = f"rtsp://127.0.0.1:{vport}/camera" if rtsp else f"rtp://127.0.0.1:{vport}"
    fake = processes.start(
        "fake-autopilot",
        [
            "-m",
            "services.fake_autopilot",
            "--connect",
            f"udpout:127.0.0.1:{mport}",
            *video,
            "--stats-file",
            str(tmp_path / "fake-stats.json"),
            "--log-level",
            "INFO",
        ],
    )
    up = subprocess.run(
        [
            sys.executable,
            "-m",
            "services.cli",
            "up",
            "--backend",
            "mavlink",
            "--mavlink-mode",
            mode,
            "--connect",
            f"udp:127.0.0.1:{mport}",
            "--camera",
            camera,
            "--json",
            "--timeout",
            "80",
            "--log-dir",
            str(tmp_path / "logs"),
            *(["--split"] if split else []),
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=160,
    )
    assert fake.popen.poll() is None, f"the fake autopilot died:\n{fake.log()[-2000:]}"
    assert fake.terminate() == 0, fake.log()[-2000:]  # it writes its stats on the way out
    truth = json.loads((tmp_path / "fake-stats.json").read_text(encoding="utf-8"))
    assert up.returncode == 0, f"exit {up.returncode}\n{up.stdout}\n{up.stderr[-3000:]}"
    summary = json.loads(up.stdout.strip().splitlines()[-1])
    print(json.dumps({k: summary[k] for k in ("landed", "time_s", "frames", "latency_ms")}))
    assert summary["landed"] is True
    # The vehicle's centre on the pad (the fake's ground truth), not its nose camera's.
    assert truth["flying_state"] == "landed" and truth["pad_error_m"] < 0.03, truth
    assert summary["bridge_status"]["backend"] == "mavlink"
    assert summary["frames"] > 20  # the camera reached the bridge (its rate depends on the load)
    bridge_log = (tmp_path / "logs" / "bebop_bridge.log").read_text(encoding="utf-8")
    assert "vehicle 1 (px4) found" in bridge_log
    if mode == "target":
        assert "precision landing asked" in bridge_log
    if split:
        assert "(mutual TLS" in up.stderr, up.stderr[-2000:]
        assert (tmp_path / "logs" / "ground-router.log").exists()
